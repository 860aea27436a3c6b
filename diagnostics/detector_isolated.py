"""The detector taken apart: the HRS encoder + query-aware detector alone, on the tiny benchmark.

``python -m diagnostics.detector_isolated [--steps 300] [--hr 192] [--query text|llm_mean|llm_eos|detr]
[--reference] [--giou 2] [--encoder hrs_resnet|none] [--hr-frame last|first|middle] [--lr 2e-3] [--seed 0]``

No LLM generation, no caption loss: the query is the reference caption (``text``: a bag of learned
word embeddings; ``llm_mean`` / ``llm_eos``: the frozen stage-0 LLM's last hidden states over the
caption, mean or eos, through a trainable linear map; ``detr``: one learned query, no text). The
HR frames of the training split are decoded once and kept in memory. Prints the training losses
and, at the end, the validation mIoU and the spread of the predicted boxes (a detector that
collapsed to a constant box has a spread near 0; the ground truth's is ~0.15).

What it answers (docs/results.md; the measurements: docs/log.md, "tiny-v2 → tiny-v3"): whether
the detector head can learn boxes in a few hundred CPU steps when the identity of the risk object
is given, and which of its design choices (reference point, GIoU, the query's source, HR size,
learning rate) decides that.
"""

from __future__ import annotations

import argparse
import math
import re
import time

import numpy as np
import torch

from hilmd.data.testing import split_loaders
from hilmd.model.detector import QueryAwareDetector, box_iou
from hilmd.model.hrs_encoder import HRSEncoder, build_backbone


def load_split(root: str, hr: int, hr_frame: str = "last") -> dict:
    out = {}
    for split, dl in split_loaders(root, video_size=32, hr_size=hr, hr_frame=hr_frame).items():
        frames, boxes, captions = [], [], []
        for b in dl:
            frames.append((b["hr"] * 255).round().to(torch.uint8))
            boxes.append(b["box"])
            captions += b["caption"]
        out[split] = (torch.cat(frames), torch.cat(boxes), captions)
    return out


class TextQuery(torch.nn.Module):
    """Mean of learned word embeddings of the caption (the words that name the risk object)."""

    def __init__(self, captions: list[str], dim: int = 64):
        super().__init__()
        words = sorted({w for c in captions for w in re.findall(r"[a-z]+", c.lower())})
        self.vocab = {w: i + 1 for i, w in enumerate(words)}
        self.emb = torch.nn.EmbeddingBag(len(words) + 1, dim, mode="mean", padding_idx=0)
        self.dim = dim

    def forward(self, captions: list[str]) -> torch.Tensor:
        ids = [[self.vocab.get(w, 0) for w in re.findall(r"[a-z]+", c.lower())] or [0] for c in captions]
        t = torch.zeros(len(ids), max(map(len, ids)), dtype=torch.long)
        for i, x in enumerate(ids):
            t[i, : len(x)] = torch.tensor(x)
        return self.emb(t)


class LLMQuery(torch.nn.Module):
    """The frozen stage-0 LLM's last-layer states over ``bos caption eos`` (mean or eos), then a linear map."""

    def __init__(self, path: str, mode: str, dim: int = 64):
        super().__init__()
        from transformers import AutoModelForCausalLM, AutoTokenizer

        self.tok = AutoTokenizer.from_pretrained(path)
        self.lm = AutoModelForCausalLM.from_pretrained(path).eval().requires_grad_(False)
        self.proj = torch.nn.Linear(self.lm.config.hidden_size, dim)
        self.mode, self.dim, self.cache = mode, dim, {}

    def _state(self, caption: str) -> torch.Tensor:
        if caption not in self.cache:
            ids = self.tok(caption, return_tensors="pt")["input_ids"]
            ids = torch.cat([ids, torch.tensor([[self.tok.eos_token_id]])], dim=1)
            with torch.no_grad():
                hs = self.lm(input_ids=ids, output_hidden_states=True).hidden_states[-1][0]
            self.cache[caption] = hs.mean(0) if self.mode == "llm_mean" else hs[-1]
        return self.cache[caption]

    def forward(self, captions: list[str]) -> torch.Tensor:
        return self.proj(torch.stack([self._state(c) for c in captions]))


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--data", default="data/synthetic_tiny")
    ap.add_argument("--llm", default="artifacts/tiny-v3/llm")
    ap.add_argument("--steps", type=int, default=300)
    ap.add_argument("--batch", type=int, default=16)
    ap.add_argument("--hr", type=int, default=192)
    ap.add_argument("--lr", type=float, default=2e-3)
    ap.add_argument("--giou", type=float, default=0.0, help="weight of the GIoU term (0: the paper's L1 only)")
    ap.add_argument("--reference", action="store_true", help="box centre relative to the attention's reference point")
    ap.add_argument("--query", default="text", choices=["text", "llm_mean", "llm_eos", "detr"])
    ap.add_argument("--encoder", default="hrs_resnet", choices=["hrs_resnet", "none"])
    ap.add_argument("--hr-frame", default="last", choices=["last", "first", "middle"],
                    help="which frame of the clip is the HR frame (the boxes are the last frame's)")
    ap.add_argument("--seed", type=int, default=0)
    a = ap.parse_args(argv)
    torch.manual_seed(a.seed)
    data = load_split(a.data, a.hr, a.hr_frame)
    frames, boxes, captions = data["train"]
    query = TextQuery(captions) if a.query in ("text", "detr") else LLMQuery(a.llm, a.query)
    cfg = {"widths": [32, 64, 128, 256], "depths": [1, 1, 1, 1]} if a.encoder == "hrs_resnet" else {}
    enc = HRSEncoder(build_backbone(a.encoder, cfg), 3, 128)
    det = QueryAwareDetector(query.dim, [128] * 3, 128, 4, "per_scale", learned_query=a.query == "detr",
                             giou=a.giou > 0, reference=a.reference)
    params = [p for m in (enc, det, query) for p in m.parameters() if p.requires_grad]
    opt = torch.optim.AdamW(params, lr=a.lr, weight_decay=0.05)
    sched = torch.optim.lr_scheduler.LambdaLR(
        opt, lambda s: min(1.0, (s + 1) / 20) * 0.5 * (1 + math.cos(math.pi * s / a.steps)))
    g = torch.Generator().manual_seed(a.seed)
    order, pos, t0 = torch.randperm(len(boxes), generator=g), 0, time.time()
    for step in range(a.steps):
        if pos + a.batch > len(boxes):
            order, pos = torch.randperm(len(boxes), generator=g), 0
        idx = order[pos: pos + a.batch]
        pos += a.batch
        feats = enc(frames[idx].float() / 255)
        out = det(query([captions[i] for i in idx]), feats, enc.token_positions())
        losses = det.loss(out, boxes[idx])
        if "loss_giou" in losses:
            losses["loss_giou"] = a.giou * losses["loss_giou"]
        loss = sum(losses.values())
        opt.zero_grad()
        loss.backward()
        opt.step()
        sched.step()
        if step % 100 == 0 or step == a.steps - 1:
            print(f"step {step:4d} {time.time() - t0:5.0f}s " + " ".join(f"{k} {float(v):.3f}" for k, v in losses.items()),
                  flush=True)
    enc.eval()
    det.eval()
    frames, boxes, captions = data["val"]
    ious, preds = [], []
    with torch.no_grad():
        for i in range(0, len(boxes), 64):
            feats = enc(frames[i: i + 64].float() / 255)
            p = det.predict(det(query(captions[i: i + 64]), feats, enc.token_positions()))
            ious += box_iou(p, boxes[i: i + 64]).tolist()
            preds.append(p)
    spread = torch.cat(preds).std(0).mean()
    print(f"val mIoU {100 * np.mean(ious):.1f}  predicted-box spread {spread:.3f} (ground truth "
          f"{boxes.std(0).mean():.3f})  {time.time() - t0:.0f} s  {vars(a)}")


if __name__ == "__main__":
    main()
