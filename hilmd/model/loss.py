"""The training objective (paper Eq. 6): L = L_cap + lambda_det * sum_k w_k L_k.

The L_k are the detector head's loss terms, w_k their weights (DETR's weight dict): the head's
defaults (its ``DetectorSpec.loss_weights``; the paper's head: L_act and L_box by 1) updated by
``loss.weights`` (``term_weights``). lambda_det stays the paper's one knob of L_det's share. A term
of weight 0 is not computed. ``loss.giou_weight`` (kept for the configs that set it, e.g. the tiny
scale's 2.0) is ``loss.weights: {loss_giou: w}`` under another name: DETR's generalized-IoU term
beside the L1 (not in the paper, whose L_box is L1 alone; ``detector.py`` says why the tiny scale
uses it).

* L_cap: cross-entropy of the LLM's next-token prediction on the answer tokens only (``labels``
  is -100 on the visual placeholders, the prompt and padding); mean over supervised tokens.
* L_act, L_box: the detector's losses (``detector.py``), over samples that have a box.

Returned as a named dict (DETR style): ``loss``, ``loss_cap`` and, when a detector head exists,
its terms (``loss_act``, ``loss_box``, ...), weighted by ``weights()``; a term the mode turns off
is not in ``loss``.

``mode`` (Table joint): ``joint`` trains both tasks in one model, L_det's gradient flowing into
everything that produced H and I. The paper's "independent" row is two separately trained models,
one per task: ``caption_only`` trains on L_cap alone (the detector's weights are 0 and ``HiLMD``
does not run its detector in training: the head stays at its initialisation and is frozen),
``detection_only`` on lambda_det * L_det alone (L_cap's weight is 0: it is computed detached, for
the log only; the LLM still runs teacher-forced to give H). ``HiLMD`` freezes what its mode's
objective cannot reach (``hilmd.model.policy``), so every trainable parameter gets a gradient.
The sweep's "independent" row takes the captions of the first and the boxes of the second
(``hilmd.sweeps``: a ``compose`` row).
"""

from __future__ import annotations

from collections.abc import Mapping

import torch
import torch.nn.functional as F

from hilmd.text import IGNORE_INDEX

MODES = ("joint", "caption_only", "detection_only")


def term_weights(defaults: Mapping[str, float], weights: Mapping[str, float] | None = None,
                 giou_weight: float = 0.0, who: str = "the detector") -> dict[str, float]:
    """The weights w_k of a head's loss terms: its ``defaults`` (``DetectorSpec.loss_weights``),
    ``loss.giou_weight`` > 0 as the weight of ``loss_giou`` (the same setting under its old name: one
    of the two), then ``loss.weights``. A key the head has no term for is an error naming its terms;
    so is a weight below 0."""
    if giou_weight < 0:
        raise ValueError(f"loss.giou_weight must be >= 0, got {giou_weight}")
    out = dict(defaults)
    given = dict(weights or {})
    if giou_weight > 0:
        if "loss_giou" not in out:
            raise ValueError(f"loss.giou_weight: {who} has no loss_giou term (its terms: {', '.join(out)})")
        if "loss_giou" in given and float(given["loss_giou"]) != float(giou_weight):
            raise ValueError(f"loss.giou_weight ({giou_weight}) and loss.weights.loss_giou ({given['loss_giou']}) "
                             "are the same weight: set one of them")
        out["loss_giou"] = float(giou_weight)
    for k, w in given.items():
        if k == "loss_cap":
            raise ValueError("loss.weights.loss_cap: L_cap's weight is 1 (Eq. 6); lambda_det scales L_det against it")
        if k not in out:
            raise ValueError(f"loss.weights.{k}: {who} has no such loss term (its terms: {', '.join(out) or 'none'})")
        if not float(w) >= 0:
            raise ValueError(f"loss.weights.{k} must be >= 0, got {w}")
        out[k] = float(w)
    return out


class Criterion:
    """Weights the named losses (DETR style): L_cap by 1, each detector term k by lambda_det * w_k;
    ``mode`` zeroes one task's weights. A loss without a weight is an error.

    ``term_weights``: {term: w_k} of the head's computed terms (``term_weights()``). Without it the
    terms are ``detector_terms`` (null: every term a head of this package can return), each weighted
    1 and ``loss_giou`` by ``giou_weight``."""

    def __init__(self, lambda_det: float = 2.0, mode: str = "joint", giou_weight: float = 0.0,
                 detector_terms: tuple[str, ...] | None = None, term_weights: Mapping[str, float] | None = None):
        if mode not in MODES:
            raise ValueError(f"loss.mode must be {' | '.join(MODES)}, got {mode!r}")
        if giou_weight < 0:
            raise ValueError(f"loss.giou_weight must be >= 0, got {giou_weight}")
        self.lambda_det = float(lambda_det)
        self.mode = mode
        if term_weights is None:
            terms = tuple(detector_terms) if detector_terms is not None else ("loss_act", "loss_box", "loss_giou")
            term_weights = {k: float(giou_weight) if k == "loss_giou" else 1.0 for k in terms}
        self.term_weights = dict(term_weights)
        self.detector_terms = tuple(self.term_weights)

    @property
    def trains_caption(self) -> bool:
        """Whether L_cap is in the objective (false: ``detection_only``)."""
        return self.mode != "detection_only"

    @property
    def trains_detector(self) -> bool:
        """Whether L_det is in the objective (false: ``caption_only``, whose model skips its detector)."""
        return self.mode != "caption_only"

    def weights(self) -> dict[str, float]:
        det = self.lambda_det if self.trains_detector else 0.0
        return ({"loss_cap": 1.0 if self.trains_caption else 0.0}
                | {k: det * w for k, w in self.term_weights.items()})

    def off_terms(self) -> set[str]:
        """The losses ``mode`` leaves out of the objective (weight 0, never summed into ``loss``)."""
        return ({"loss_cap"} if not self.trains_caption else set()) | (
            set(self.detector_terms) if not self.trains_detector else set())

    @staticmethod
    def caption_loss(logits: torch.Tensor, labels: torch.Tensor) -> torch.Tensor:
        """Shifted CE: position t predicts token t+1; only answer tokens count."""
        assert logits.shape[:2] == labels.shape, (logits.shape, labels.shape)
        return F.cross_entropy(
            logits[:, :-1].flatten(0, 1).float(), labels[:, 1:].flatten(), ignore_index=IGNORE_INDEX
        )

    def __call__(self, losses: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
        w = self.weights()
        unknown = sorted(set(losses) - set(w))
        if unknown:
            raise KeyError(f"losses {unknown} have no weight (weighted: {sorted(w)}); declare them in the "
                           "detector's loss_terms")
        # the task the mode turns off stays out of the sum (0 * a NaN caption loss would still be NaN)
        off = self.off_terms()
        total = sum(w[k] * v for k, v in losses.items() if k not in off)
        return {"loss": total, **losses}
