"""The training objective (paper Eq. 6): L = L_cap + lambda_det * (L_act + L_box [+ w_giou L_giou]).

``giou_weight`` (not in the paper, whose L_box is L1 alone; default 0) adds DETR's generalized-IoU
term to L_det (``detector.py`` says why the tiny scale uses it).

* L_cap: cross-entropy of the LLM's next-token prediction on the answer tokens only (``labels``
  is -100 on the visual placeholders, the prompt and padding); mean over supervised tokens.
* L_act, L_box: the detector's losses (``detector.py``), over samples that have a box.

Returned as a named dict (DETR style): ``loss``, ``loss_cap`` and, when a detector head exists,
``loss_act`` and ``loss_box``, weighted by ``weights()``.

``mode: independent`` (Table joint, "independent"): the two tasks are trained in one run but
without exchanging gradients -- the detector's inputs (the hidden state H and the visual features
it attends to) are detached, so L_det trains only the detector head and the caption branch
(adapters, projection, LLM / LoRA, spatial stream) trains on L_cap alone. ``joint`` lets L_det's
gradient flow into everything that produced H and I. The detaching itself happens in
``HiLMD.forward``, which asks ``Criterion.detach_detector_inputs``.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F

from hilmd.text import IGNORE_INDEX


class Criterion:
    """Weights the named losses (DETR style): L_cap by 1, each of the detector's ``loss_terms`` by
    lambda_det (``loss_giou`` by lambda_det * giou_weight). A loss without a weight is an error."""

    def __init__(self, lambda_det: float = 2.0, mode: str = "joint", giou_weight: float = 0.0,
                 detector_terms: tuple[str, ...] | None = None):
        if mode not in ("joint", "independent"):
            raise ValueError(f"loss.mode must be joint | independent, got {mode!r}")
        if giou_weight < 0:
            raise ValueError(f"loss.giou_weight must be >= 0, got {giou_weight}")
        self.lambda_det = float(lambda_det)
        self.mode = mode
        self.giou_weight = float(giou_weight)
        # null: every term a detector of this package can return (the weights of the unused ones never count)
        self.detector_terms = tuple(detector_terms) if detector_terms is not None else (
            "loss_act", "loss_box", "loss_giou")

    @property
    def detach_detector_inputs(self) -> bool:
        return self.mode == "independent"

    def weights(self) -> dict[str, float]:
        scale = {"loss_giou": self.giou_weight}
        return {"loss_cap": 1.0} | {k: self.lambda_det * scale.get(k, 1.0) for k in self.detector_terms}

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
        total = sum(w[k] * v for k, v in losses.items())
        return {"loss": total, **losses}
