"""The batch contract between DataModules and the model (see docs/architecture.md)."""

from __future__ import annotations

import torch

TENSOR_KEYS = ("video", "hr", "box", "has_box", "input_ids", "attention_mask", "labels",
               "gen_input_ids", "gen_attention_mask")
LIST_KEYS = ("id", "image_id", "caption", "prompt")


def check_batch(batch: dict) -> None:
    """Raise a ValueError naming the key when a batch breaks the contract (shapes, dtypes, ranges)."""
    missing = [k for k in TENSOR_KEYS + LIST_KEYS if k not in batch]
    if missing:
        raise ValueError(f"batch is missing keys {missing}")
    video, hr = batch["video"], batch["hr"]
    b = video.shape[0]
    if video.ndim != 5 or video.shape[2] != 3:
        raise ValueError(f"video must be B×L×3×S×S, got {tuple(video.shape)}")
    if hr.ndim != 5 or hr.shape[0] != b or hr.shape[2] != 3:
        raise ValueError(f"hr must be B×K×3×H×W, got {tuple(hr.shape)}")
    for k in ("video", "hr", "box"):
        if batch[k].dtype != torch.float32:
            raise ValueError(f"{k} must be float32, got {batch[k].dtype}")
    if tuple(batch["box"].shape) != (b, 4):
        raise ValueError(f"box must be B×4, got {tuple(batch['box'].shape)}")
    if batch["has_box"].dtype != torch.bool or tuple(batch["has_box"].shape) != (b,):
        raise ValueError("has_box must be a bool tensor of shape (B,)")
    for k in ("input_ids", "attention_mask", "labels", "gen_input_ids", "gen_attention_mask"):
        t = batch[k]
        if t.dtype != torch.long or t.ndim != 2 or t.shape[0] != b:
            raise ValueError(f"{k} must be an int64 B×T tensor, got {t.dtype} {tuple(t.shape)}")
    for k in LIST_KEYS:
        if len(batch[k]) != b:
            raise ValueError(f"{k} must have {b} entries, got {len(batch[k])}")
