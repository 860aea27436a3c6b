"""Risk-object IoU as a ``torchmetrics.Metric``: mIoU and IoU_S/M/L, synced across processes.

The state is per sample: its id, its IoU and its ground-truth box's area (``dist_reduce_fx="cat"``),
so that ``compute`` can drop the repeats ``DistributedSampler`` pads the last ranks with (the first
occurrence of an id, in rank order, is kept: the same as the prediction files keep). IoU and area
are ``hilmd.evaluation.detection``'s (boxes validated by its ``parse_box``), so the numbers equal
``compute_metrics``'s ``miou`` / ``iou_s`` / ``iou_m`` / ``iou_l`` (x100; an empty size bin is NaN here,
``None`` there).
"""

from __future__ import annotations

import hashlib
from collections.abc import Sequence

import torch
from torchmetrics import Metric
from torchmetrics.utilities import dim_zero_cat

from .detection import DEFAULT_SIZE_BINS, box_area, box_iou, check_size_bins, parse_box

IOU_KEYS = ("miou", "iou_s", "iou_m", "iou_l")


def id_key(sample_id) -> int:
    """An int64 key for a sample id (ints as they are; strings by a stable 63-bit hash)."""
    if hasattr(sample_id, "item"):
        sample_id = sample_id.item()
    if isinstance(sample_id, bool):
        raise ValueError(f"sample ids must be int or str, got {sample_id!r}")
    if isinstance(sample_id, int):
        return sample_id
    if isinstance(sample_id, str):
        return int.from_bytes(hashlib.blake2b(sample_id.encode(), digest_size=8).digest(), "big") >> 1
    raise ValueError(f"sample ids must be int or str, got {sample_id!r} ({type(sample_id).__name__})")


class BoxIoU(Metric):
    """``update(ids, pred_boxes, gt_boxes)``; ``compute() -> {"miou", "iou_s", "iou_m", "iou_l", "n"}``.

    A predicted box ``None`` counts as IoU 0 (``compute_metrics``'s ``n_no_box``)."""

    is_differentiable = False
    higher_is_better = True
    full_state_update = False

    def __init__(self, size_bins: Sequence[float] = DEFAULT_SIZE_BINS, **kwargs):
        super().__init__(**kwargs)
        self.size_bins = check_size_bins(size_bins)
        self.add_state("ids", default=[], dist_reduce_fx="cat")
        self.add_state("iou", default=[], dist_reduce_fx="cat")
        self.add_state("area", default=[], dist_reduce_fx="cat")

    def update(self, ids: Sequence, pred_boxes: Sequence, gt_boxes: Sequence) -> None:
        if not len(ids) == len(pred_boxes) == len(gt_boxes):
            raise ValueError(f"{len(ids)} ids, {len(pred_boxes)} predicted and {len(gt_boxes)} ground-truth boxes")
        if not len(ids):
            return
        ious, areas = [], []
        for i, p, g in zip(ids, pred_boxes, gt_boxes):
            gt = parse_box(g, i, "annotation box")
            ious.append(0.0 if p is None else box_iou(gt, parse_box(p, i, "predicted box")))
            areas.append(box_area(gt))
        self.ids.append(torch.tensor([id_key(i) for i in ids], dtype=torch.int64, device=self.device))
        self.iou.append(torch.tensor(ious, dtype=torch.float64, device=self.device))
        self.area.append(torch.tensor(areas, dtype=torch.float64, device=self.device))

    def compute(self) -> dict[str, torch.Tensor]:
        ids, iou, area = (dim_zero_cat(s) if (not isinstance(s, list) or s) else torch.zeros(0)
                          for s in (self.ids, self.iou, self.area))
        keep, seen = [], set()
        for k, key in enumerate(ids.tolist()):
            if key not in seen:
                seen.add(key)
                keep.append(k)
        keep_t = torch.tensor(keep, dtype=torch.long, device=iou.device)
        iou, area = iou.double()[keep_t], area.double()[keep_t]
        small, medium = self.size_bins
        nan = torch.tensor(float("nan"), dtype=torch.float64, device=iou.device)
        bins = {"s": area < small, "m": (area >= small) & (area < medium), "l": area >= medium}
        out = {"miou": 100.0 * iou.mean() if len(iou) else nan}
        for b, sel in bins.items():
            out[f"iou_{b}"] = 100.0 * iou[sel].mean() if bool(sel.any()) else nan
        out["n"] = torch.tensor(len(iou), device=iou.device)
        return out
