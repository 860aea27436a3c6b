"""Linear probes: how much of a class a fixed set of features carries.

Used by the diagnostics in ``diagnostics/`` (``scene_identification.py``, ``readout_probe.py``) to
ask what a stream of the model *could* say about a clip, beside what its captions do say.

* ``clip_labels(root, label)``: image_id -> the class of a benchmark clip, either its scenario
  (the synthetic benchmark's ``synthetic_scenes.jsonl``) or one part of its reference caption,
  exactly as :func:`hilmd.evaluation.parts.part_accuracy` scores it;
* ``linear_probe(train, val)``: a linear head on standardised features, trained full-batch with
  AdamW; returns its validation accuracy beside the majority class's.
"""

from __future__ import annotations

import json
from pathlib import Path

import torch
import torch.nn.functional as F

from hilmd.evaluation.parts import caption_part

LABELS = ("scenario", "risk", "object", "suggestion")


def clip_labels(root: str | Path, label: str, rolisp_dir: str | Path | None = None) -> dict[str, str]:
    """image_id -> the class to predict for every clip of a DRAMA-layout benchmark at ``root``
    (captions from ``rolisp_dir``, default ``root/rolisp``)."""
    root = Path(root)
    if label not in LABELS:
        raise ValueError(f"label must be one of {', '.join(LABELS)}, got {label!r}")
    if label == "scenario":
        path = root / "synthetic_scenes.jsonl"
        if not path.is_file():
            raise FileNotFoundError(f"{path}: scenarios are recorded by the synthetic benchmark only")
        return {s["image_id"]: s["scenario"] for s in map(json.loads, path.read_text().splitlines())}
    out = {}
    for split in ("train", "val", "test"):
        path = Path(rolisp_dir or root / "rolisp") / f"{split}.json"
        for a in json.loads(path.read_text())["annotations"]:
            out[a["image_id"]] = caption_part(a["caption"], label)
    return out


def linear_probe(train: tuple[torch.Tensor, torch.Tensor], val: tuple[torch.Tensor, torch.Tensor],
                 steps: int = 400, lr: float = 1e-2, weight_decay: float = 1e-2, seed: int = 0,
                 head: torch.nn.Linear | None = None) -> dict[str, float]:
    """Validation accuracy (%) of a linear classifier of fixed features, and the majority class's.

    ``train`` / ``val``: (features N x F, labels N). Features are standardised with the training
    split's statistics; the head (a fresh one drawn with ``seed`` unless given) is trained
    full-batch for ``steps`` AdamW steps.
    """
    (f_tr, y_tr), (f_va, y_va) = train, val
    f_tr, f_va = f_tr.flatten(1).float(), f_va.flatten(1).float()
    mu, sd = f_tr.mean(0), f_tr.std(0) + 1e-6
    f_tr, f_va = (f_tr - mu) / sd, (f_va - mu) / sd
    if head is None:
        torch.manual_seed(seed)
        head = torch.nn.Linear(f_tr.shape[1], int(max(y_tr.max(), y_va.max())) + 1)
    opt = torch.optim.AdamW(head.parameters(), lr=lr, weight_decay=weight_decay)
    for _ in range(steps):
        opt.zero_grad()
        F.cross_entropy(head(f_tr), y_tr).backward()
        opt.step()
    with torch.no_grad():
        acc = 100 * float((head(f_va).argmax(1) == y_va).float().mean())
    majority = 100 * torch.bincount(y_va).max().item() / len(y_va)
    return {"accuracy": acc, "majority": majority}
