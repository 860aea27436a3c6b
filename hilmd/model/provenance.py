"""Where a model's frozen weights came from, recorded in each checkpoint and checked when it loads.

A HiLM-D checkpoint holds the trainable weights only; the frozen ones (the ViT, the LLM, a frozen
Q-Former, random rows of added tokens) are rebuilt from the config when it is loaded. If they are
rebuilt from another file, or (random, at the smoke scale) with another seed, the trained weights
sit on top of other frozen weights and every number is silently different. So each checkpoint
records, per frozen part: for a pretrained part, its local path and the sha256 of its weight files
(``*.safetensors``, ``*.bin``, ``*.pt``, ``*.pth``; hashed once per process and file); for a randomly
initialised part, the run's seed and the sha256 of the tensors themselves. Loading a checkpoint into a
model whose frozen weights have another origin raises :class:`FrozenWeightsMismatch` naming them.
"""

from __future__ import annotations

import hashlib
import os
from pathlib import Path

import torch

KEY = "hilmd_frozen_origin"
WEIGHT_SUFFIXES = (".safetensors", ".bin", ".pt", ".pth")
_FILE_CACHE: dict[tuple[str, int, int], str] = {}


class FrozenWeightsMismatch(ValueError):
    """A checkpoint's frozen weights came from another file or seed than this model's."""


def file_sha256(path: Path) -> str:
    st = path.stat()
    key = (str(path.resolve()), st.st_size, st.st_mtime_ns)
    if key not in _FILE_CACHE:
        h = hashlib.sha256()
        with open(path, "rb") as f:
            for chunk in iter(lambda: f.read(1 << 23), b""):
                h.update(chunk)
        _FILE_CACHE[key] = h.hexdigest()
    return _FILE_CACHE[key]


def weights_sha256(path: str) -> tuple[str, list[str]]:
    """(one sha256 over the weight files of ``path``, their names); ``path`` is a folder or a file."""
    p = Path(path)
    files = [p] if p.is_file() else sorted(f for f in p.rglob("*") if f.is_file() and f.suffix in WEIGHT_SUFFIXES)
    if not files:
        raise FrozenWeightsMismatch(f"{path}: no weight files ({', '.join(WEIGHT_SUFFIXES)}) to identify")
    names = [f.name if p.is_file() else str(f.relative_to(p)) for f in files]
    h = hashlib.sha256()
    for name, f in zip(names, files):
        h.update(f"{name}:{file_sha256(f)}\n".encode())
    return h.hexdigest(), names


def tensors_sha256(tensors: list[tuple[str, torch.Tensor]]) -> str:
    h = hashlib.sha256()
    for name, t in sorted(tensors, key=lambda x: x[0]):
        t = t.detach().cpu().contiguous()
        h.update(f"{name}:{t.dtype}:{tuple(t.shape)}\n".encode())
        h.update(t.reshape(-1).view(torch.uint8).numpy().tobytes())
    return h.hexdigest()


def frozen_origins(model, pretrained: dict[str, str | None]) -> dict[str, dict]:
    """{part: origin} of every part with frozen tensors (what a checkpoint of ``model`` leaves out).

    ``pretrained``: the local weights path of each part that has one (``vision``, ``llm``, ...)."""
    trainable = model._trainable_keys()
    parts: dict[str, list[tuple[str, torch.Tensor]]] = {}
    for name, t in torch.nn.Module.state_dict(model).items():   # all weights, not HiLMD's trainable ones
        if name not in trainable:
            parts.setdefault(model._part(name), []).append((name, t))
    out = {}
    for part, tensors in sorted(parts.items()):
        path = pretrained.get(part)
        if path:
            digest, files = weights_sha256(path)
            out[part] = {"pretrained": str(path), "sha256": digest, "files": files}
        else:
            out[part] = {"seed": os.environ.get("PL_GLOBAL_SEED"), "tensors_sha256": tensors_sha256(tensors)}
    return out


def _describe(origin: dict) -> str:
    if "sha256" in origin:
        return f"{origin['pretrained']} (sha256 {origin['sha256'][:12]})"
    return f"random, seed {origin.get('seed')} (tensors sha256 {origin['tensors_sha256'][:12]})"


def check_origins(saved: dict, current: dict, where: str = "the checkpoint") -> None:
    """Raise naming each frozen part whose weights differ in origin; paths alone may differ."""
    differ = []
    for part in sorted(set(saved) | set(current)):
        a, b = saved.get(part), current.get(part)
        if a is None or b is None:
            differ.append(f"{part}: frozen in {'this model' if a is None else where} only")
        elif a.get("sha256", a.get("tensors_sha256")) != b.get("sha256", b.get("tensors_sha256")):
            differ.append(f"{part}: {where} was trained on {_describe(a)}, this model has {_describe(b)}")
    if differ:
        raise FrozenWeightsMismatch(
            f"{where} was trained on other frozen weights than this model was built with: " + "; ".join(differ)
            + ". Build the model as the run did (same weights paths, same --seed_everything for random parts).")
