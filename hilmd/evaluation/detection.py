"""Risk-object detection: IoU per annotation, mIoU and IoU by object size.

Boxes are normalized ``[x1, y1, x2, y2]``. IoU is computed in normalized coordinates (IoU is
invariant to scaling x and y, so this equals IoU in pixels). The size of a sample is the normalized
area ``(x2 - x1) * (y2 - y1)`` of its GROUND-TRUTH box: ``area < small`` → S, ``small <= area <
medium`` → M, else L. The default thresholds ``(32/1000)**2, (96/1000)**2`` are COCO's 32² / 96²
on the 1000×1000 HR input (``shared/data/README.md``); the paper does not define them.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

DEFAULT_SIZE_BINS = ((32 / 1000) ** 2, (96 / 1000) ** 2)  # (0.001024, 0.009216)

# Coordinates may exceed [0, 1] by this much (float noise, e.g. 1.0000000000000002); anything
# further out is an error (pixel coordinates passed by mistake). In-tolerance values are clipped.
BOX_TOLERANCE = 1e-3


def parse_box(box, sample_id, what: str = "box") -> tuple[float, float, float, float]:
    """Validate one normalized box; accepts ``[x1,y1,x2,y2]`` or a list holding exactly one such box."""
    if isinstance(box, (list, tuple)) and len(box) == 1 and isinstance(box[0], (list, tuple)):
        box = box[0]
    if hasattr(box, "tolist"):
        box = box.tolist()
    if not isinstance(box, (list, tuple)) or len(box) != 4:
        raise ValueError(f"id {sample_id!r}: {what} must be [x1, y1, x2, y2], got {box!r}")
    try:
        vals = [float(v) for v in box]
    except (TypeError, ValueError):
        raise ValueError(f"id {sample_id!r}: {what} has non-numeric coordinates {box!r}") from None
    if isinstance(box[0], bool) or not all(math.isfinite(v) for v in vals):
        raise ValueError(f"id {sample_id!r}: {what} has non-finite coordinates {box!r}")
    if any(v < -BOX_TOLERANCE or v > 1 + BOX_TOLERANCE for v in vals):
        raise ValueError(f"id {sample_id!r}: {what} {box!r} is not normalized to [0, 1]")
    x1, y1, x2, y2 = (min(max(v, 0.0), 1.0) for v in vals)
    if x2 < x1 or y2 < y1:
        raise ValueError(f"id {sample_id!r}: {what} {box!r} has x2 < x1 or y2 < y1")
    return x1, y1, x2, y2


def box_area(b: Sequence[float]) -> float:
    return max(0.0, b[2] - b[0]) * max(0.0, b[3] - b[1])


def box_iou(a: Sequence[float], b: Sequence[float]) -> float:
    """IoU of two xyxy boxes; 0 when the union is empty."""
    iw = max(0.0, min(a[2], b[2]) - max(a[0], b[0]))
    ih = max(0.0, min(a[3], b[3]) - max(a[1], b[1]))
    inter = iw * ih
    union = box_area(a) + box_area(b) - inter
    return inter / union if union > 0 else 0.0


def check_size_bins(size_bins) -> tuple[float, float]:
    try:
        small, medium = (float(v) for v in size_bins)
    except (TypeError, ValueError):
        raise ValueError(f"size_bins must be two area thresholds (small, medium), got {size_bins!r}") from None
    if not (0 < small < medium <= 1):
        raise ValueError(f"size_bins must satisfy 0 < small < medium <= 1, got {size_bins!r}")
    return small, medium


def size_bin(area: float, size_bins: tuple[float, float]) -> str:
    small, medium = size_bins
    return "s" if area < small else ("m" if area < medium else "l")


def detection_metrics(gt_boxes: Sequence[Sequence[float]], pred_boxes: Sequence[Sequence[float] | None],
                      size_bins: tuple[float, float] = DEFAULT_SIZE_BINS) -> dict:
    """mIoU and IoU_S/M/L (×100); a ``None`` prediction is IoU 0. Empty bins give ``None``."""
    small, medium = check_size_bins(size_bins)
    if len(gt_boxes) != len(pred_boxes):
        raise ValueError(f"{len(gt_boxes)} ground-truth boxes but {len(pred_boxes)} predictions")
    if not gt_boxes:
        raise ValueError("no boxes to score")
    ious = [0.0 if p is None else box_iou(g, p) for g, p in zip(gt_boxes, pred_boxes)]
    bins = [size_bin(box_area(g), (small, medium)) for g in gt_boxes]
    out: dict = {"miou": 100.0 * sum(ious) / len(ious)}
    counts = {}
    for b in ("s", "m", "l"):
        sel = [i for i, k in zip(ious, bins) if k == b]
        counts[b] = len(sel)
        out[f"iou_{b}"] = 100.0 * sum(sel) / len(sel) if sel else None
    out["size_bins"] = {
        "definition": "normalized ground-truth box area (x2-x1)*(y2-y1): small < s_max <= medium < m_max <= large",
        "small_max_area": small,
        "medium_max_area": medium,
        "n_small": counts["s"],
        "n_medium": counts["m"],
        "n_large": counts["l"],
    }
    return out
