"""ROLISP evaluation: caption metrics (pycocoevalcap, ``captions``), each caption sentence right or
wrong (``parts``), risk-object IoU (``detection``; during training the torchmetrics ``iou_metric``),
LLM judge (``judge``), semantic similarity (``semantic``), trajectory ADE/FDE (``trajectory``),
pictures of predictions (``render``), the evaluation files of a run (``callback``) and
``python -m hilmd.evaluate`` (``cli``).

``compute_metrics`` (``metrics``) scores a whole split at once and returns DESIGN §6's keys on the
paper's scale.
"""

from .captions import CaptionScorer, SpiceConfig
from .detection import DEFAULT_SIZE_BINS, box_iou
from .metrics import (
    DEFAULT_METRICS,
    METRIC_GROUPS,
    compute_metrics,
    match_predictions,
    normalize_annotations,
    resolve_metrics,
)

__all__ = [
    "compute_metrics", "normalize_annotations", "match_predictions", "CaptionScorer", "SpiceConfig",
    "DEFAULT_SIZE_BINS", "DEFAULT_METRICS", "METRIC_GROUPS", "box_iou", "resolve_metrics",
]
