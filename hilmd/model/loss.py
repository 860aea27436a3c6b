"""The training objective (paper Eq. 6): L = L_cap + lambda_det * (L_act + L_box [+ w_giou L_giou]).

``giou_weight`` (not in the paper, whose L_box is L1 alone; default 0) adds DETR's generalized-IoU
term to L_det (``detector.py`` says why the tiny scale uses it).

* L_cap: cross-entropy of the LLM's next-token prediction on the answer tokens only (``labels``
  is -100 on the visual placeholders, the prompt and padding); mean over supervised tokens.
* L_act, L_box: the detector's losses (``detector.py``), over samples that have a box.

Returned as a named dict (DETR style): ``loss``, ``loss_cap`` and, when a detector head exists,
``loss_act`` and ``loss_box``, weighted by ``weights()``; a term of weight 0 is not in ``loss``.

``mode`` (Table joint): ``joint`` trains both tasks in one model, L_det's gradient flowing into
everything that produced H and I. The paper's "independent" row is two separately trained models,
one per task: ``caption_only`` trains on L_cap alone (the detector's weights are 0 and ``HiLMD``
does not run its detector in training: the head stays at its initialisation and is frozen),
``detection_only`` on lambda_det * L_det alone (L_cap's weight is 0: it is computed detached, for
the log only; the LLM still runs teacher-forced to give H). ``HiLMD`` freezes what its mode's
objective cannot reach (``HiLMD._objective_reaches``), so every trainable parameter gets a gradient.
The sweep's "independent" row takes the captions of the first and the boxes of the second
(``hilmd.sweeps``: a ``compose`` row).
"""

from __future__ import annotations

import torch
import torch.nn.functional as F

from hilmd.text import IGNORE_INDEX

MODES = ("joint", "caption_only", "detection_only")


class Criterion:
    """Weights the named losses (DETR style): L_cap by 1, each of the detector's ``loss_terms`` by
    lambda_det (``loss_giou`` by lambda_det * giou_weight); ``mode`` zeroes one task's weights. A
    loss without a weight is an error."""

    def __init__(self, lambda_det: float = 2.0, mode: str = "joint", giou_weight: float = 0.0,
                 detector_terms: tuple[str, ...] | None = None):
        if mode not in MODES:
            raise ValueError(f"loss.mode must be {' | '.join(MODES)}, got {mode!r}")
        if giou_weight < 0:
            raise ValueError(f"loss.giou_weight must be >= 0, got {giou_weight}")
        self.lambda_det = float(lambda_det)
        self.mode = mode
        self.giou_weight = float(giou_weight)
        # null: every term a detector of this package can return (the weights of the unused ones never count)
        self.detector_terms = tuple(detector_terms) if detector_terms is not None else (
            "loss_act", "loss_box", "loss_giou")

    @property
    def trains_caption(self) -> bool:
        """Whether L_cap is in the objective (false: ``detection_only``)."""
        return self.mode != "detection_only"

    @property
    def trains_detector(self) -> bool:
        """Whether L_det is in the objective (false: ``caption_only``, whose model skips its detector)."""
        return self.mode != "caption_only"

    def weights(self) -> dict[str, float]:
        scale = {"loss_giou": self.giou_weight}
        det = self.lambda_det if self.trains_detector else 0.0
        return ({"loss_cap": 1.0 if self.trains_caption else 0.0}
                | {k: det * scale.get(k, 1.0) for k in self.detector_terms})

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
