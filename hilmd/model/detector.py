"""Detectors of the risk object's box (paper §3.4, Eq. 4-5, Tables qdh, position, eachmodule).

Query-aware detector (Eq. 4-5). H is the LLM's last-layer hidden state at one token (see
``HiLMD``: by default the answer's last token, the eos, so H has read the whole description).
For each scale i:

    H_i' = Cross-Attn(H, I_i)                         (Eq. 4)
    B_i  = MLP(H_i'),   c = Softmax_i(MLP(H_i'))      (Eq. 5)

The cross-attention head is a multi-head attention block (+ residual and LayerNorm), the box MLP
has three layers with ReLU and ends in a sigmoid over (cx, cy, w, h), converted to a valid
normalized xyxy box. The score MLP gives one logit per scale; the softmax runs over scales.

Decisions where the paper is silent:

* L_act target: the scale whose box has the highest IoU with the ground truth (computed without
  gradient). The score thus learns to pick the scale that localises best; cross-entropy on the
  scale logits.
* L_box: L1 between each scale's box and the ground truth, averaged over scales
  (``box_loss: per_scale``, default) -- every scale learns to localise, the score picks one. With
  ``box_loss: weighted`` the L1 is taken on the score-weighted box sum_i c_i B_i instead.
* Inference box: the box of the highest-scoring scale (``per_scale``) or the weighted box
  (``weighted``), so that the box predicted is the one trained.
* Boxes are regressed in (cx, cy, w, h) through a sigmoid, so every output is inside [0, 1].

Two options beyond the paper, both off by default (the paper's detector), both measured on the
tiny scale where the paper's recipe does not learn boxes in a few hundred steps (docs/results.md):

* ``loss_giou`` (``loss.weights: {loss_giou: w}``, or ``loss.giou_weight``): a generalized-IoU
  term beside the L1 (DETR's box loss; ``box_regression_losses`` computes both for every head). L1 on
  normalized coordinates gives a near-zero, size-blind gradient once a box sits at the mean box;
  GIoU keeps pulling a box that does not overlap its target.
* ``reference`` (``detector.reference``): the box centre is predicted relative to a reference
  point, the cross-attention's weighted mean of the key tokens' centres (Conditional / DAB-DETR's
  idea): ``(cx, cy) = sigmoid(logit(sum_j a_j p_j) + MLP(H_i')[:2])``. With the paper's head the
  attention weights receive a useful gradient only after the box MLP has learned to read the
  position out of the attended features (slow, DETR's slow convergence); with a reference point,
  moving attention toward the target lowers the loss from the first step. Needs the tokens'
  positions (the HRS encoder's grids); with other sources the paper's head is used.

Variants: ``detr`` replaces H by one learned query (DETR's decoder query, no instruction); ``mlp``
regresses the box from H alone ("w/o QDA": no cross-attention to the visual features, L_act = 0).
With a single scale (``num_scales: 1``, or the visual tokens Z_v as the source for bases without an
HRS encoder) L_act is identically 0.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Protocol

import torch
import torch.nn.functional as F
from torch import nn

from hilmd.text import BinBoxText, BoxText

from .registry import Registry


def cxcywh_to_xyxy(b: torch.Tensor) -> torch.Tensor:
    cx, cy, w, h = b.unbind(-1)
    return torch.stack([cx - w / 2, cy - h / 2, cx + w / 2, cy + h / 2], dim=-1).clamp(0, 1)


def _area(x: torch.Tensor) -> torch.Tensor:
    return (x[..., 2:] - x[..., :2]).clamp(min=0).prod(-1)


def _inter_union(a: torch.Tensor, b: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    lt = torch.maximum(a[..., :2], b[..., :2])
    rb = torch.minimum(a[..., 2:], b[..., 2:])
    inter = (rb - lt).clamp(min=0).prod(-1)
    return inter, _area(a) + _area(b) - inter


def box_iou(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """IoU of matching xyxy boxes, a and b broadcastable ... x 4."""
    inter, union = _inter_union(a, b)
    return inter / union.clamp(min=1e-9)


def generalized_iou(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """GIoU = IoU - |C minus (A u B)| / |C| of matching xyxy boxes (C: the smallest enclosing box), in [-1, 1]."""
    inter, union = _inter_union(a, b)
    hull = _area(torch.cat([torch.minimum(a[..., :2], b[..., :2]), torch.maximum(a[..., 2:], b[..., 2:])], -1))
    return inter / union.clamp(min=1e-9) - (hull - union) / hull.clamp(min=1e-9)


def giou_loss(pred: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    return (1 - generalized_iou(pred, target)).mean()


BOX_TERMS = ("loss_box", "loss_giou")
"""The box-regression terms ``box_regression_losses`` computes: L1 and GIoU (DETR's pair)."""


def box_regression_losses(pred: torch.Tensor, target: torch.Tensor, terms: tuple[str, ...]) -> dict[str, torch.Tensor]:
    """The box-regression terms of ``terms`` (``loss_box``: L1, ``loss_giou``: 1 - GIoU) between matching
    xyxy boxes ``pred`` and ``target`` (... x 4, means over all of them): the one place every head's
    L1 / GIoU is computed."""
    out = {}
    if "loss_box" in terms:
        out["loss_box"] = F.l1_loss(pred, target)
    if "loss_giou" in terms:
        out["loss_giou"] = giou_loss(pred, target)
    return out


def _terms(loss_terms, giou: bool, own: tuple[str, ...], who: str) -> tuple[str, ...]:
    """The terms a head computes: ``loss_terms`` (those its weights turn on) or, unset, its own + GIoU."""
    terms = tuple(loss_terms) if loss_terms is not None else own + (("loss_giou",) if giou else ())
    bad = sorted(set(terms) - set(own) - set(BOX_TERMS))
    if bad:
        raise ValueError(f"{who} has no loss terms {bad} (it has {', '.join(own + ('loss_giou',))})")
    return terms


class MLP(nn.Module):
    def __init__(self, din: int, dhidden: int, dout: int, layers: int = 3, last_bias: bool = True):
        super().__init__()
        dims = [din] + [dhidden] * (layers - 1) + [dout]
        n = len(dims) - 1
        self.layers = nn.ModuleList(
            nn.Linear(a, b, bias=last_bias or i < n - 1) for i, (a, b) in enumerate(zip(dims[:-1], dims[1:]))
        )

    def forward(self, x):
        for i, layer in enumerate(self.layers):
            x = layer(x)
            if i < len(self.layers) - 1:
                x = F.relu(x)
        return x


class QueryAwareDetector(nn.Module):
    """Eq. 4-5. ``learned_query=True`` is the DETR-like variant (a learned query in place of H)."""

    def __init__(self, query_dim: int, feature_dims: list[int], dim: int = 256, num_heads: int = 8,
                 box_loss: str = "per_scale", learned_query: bool = False, giou: bool = False,
                 reference: bool = False, loss_terms: tuple[str, ...] | None = None):
        super().__init__()
        if box_loss not in ("per_scale", "weighted"):
            raise ValueError(f"detector.box_loss must be per_scale | weighted, got {box_loss!r}")
        self.num_scales = len(feature_dims)
        self.box_loss = box_loss
        self.loss_terms = _terms(loss_terms, giou, ("loss_act", "loss_box"), "QueryAwareDetector")
        self.giou, self.reference = "loss_giou" in self.loss_terms, bool(reference)
        self.query = nn.Parameter(torch.randn(1, dim) * 0.02) if learned_query else None
        self.query_proj = None if learned_query else nn.Linear(query_dim, dim)
        self.feature_proj = nn.ModuleList(nn.Linear(d, dim) for d in feature_dims)
        self.attn = nn.MultiheadAttention(dim, num_heads, batch_first=True)
        self.norm = nn.LayerNorm(dim)
        self.box_head = MLP(dim, dim, 4, 3)
        # the score's last layer has no bias: a bias shared by all scales cancels in the softmax
        self.score_head = MLP(dim, dim, 1, 3, last_bias=False)
        self.uses_query = not learned_query

    def forward(self, h: torch.Tensor, features: list[torch.Tensor],
                positions: list[torch.Tensor] | None = None) -> dict[str, torch.Tensor]:
        """h: B x D_t hidden state; features: per scale B x N_i x D_i; positions: per scale N_i x 2
        token centres (x, y) in [0, 1] (used by ``reference``) -> boxes B x S x 4, logits B x S."""
        assert len(features) == self.num_scales, (len(features), self.num_scales)
        b = h.shape[0]
        q = self.query.expand(b, -1) if self.query is not None else self.query_proj(h)
        q = q[:, None]                                                        # B x 1 x dim
        use_ref = self.reference and positions is not None
        per_scale, refs = [], []
        for i, (f, proj) in enumerate(zip(features, self.feature_proj)):
            assert f.shape[0] == b, (f.shape, b)
            kv = proj(f)
            out, w = self.attn(q, kv, kv, need_weights=use_ref, average_attn_weights=True)  # Eq. 4
            per_scale.append(self.norm(q + out)[:, 0])
            if use_ref:
                assert positions[i].shape == (f.shape[1], 2), (positions[i].shape, f.shape)
                refs.append(w[:, 0] @ positions[i].to(w.dtype))              # B x 2
        hs = torch.stack(per_scale, dim=1)                                    # B x S x dim
        raw = self.box_head(hs)                                               # Eq. 5, B x S x 4
        if use_ref:
            ref = torch.stack(refs, dim=1).clamp(1e-4, 1 - 1e-4)
            raw = torch.cat([raw[..., :2] + torch.logit(ref), raw[..., 2:]], dim=-1)
        boxes = cxcywh_to_xyxy(torch.sigmoid(raw))
        logits = self.score_head(hs)[..., 0]                                  # B x S
        return {"boxes": boxes, "logits": logits}

    def predict(self, out: dict[str, torch.Tensor]) -> torch.Tensor:
        if self.box_loss == "weighted":
            return (out["logits"].softmax(-1)[..., None] * out["boxes"]).sum(1)
        idx = out["logits"].argmax(-1)
        return out["boxes"][torch.arange(len(idx)), idx]

    def loss(self, out: dict[str, torch.Tensor], target: torch.Tensor) -> dict[str, torch.Tensor]:
        boxes, logits = out["boxes"], out["logits"]
        losses = {}
        if "loss_act" in self.loss_terms:
            with torch.no_grad():
                act_target = box_iou(boxes, target[:, None]).argmax(-1)       # best-IoU scale
            losses["loss_act"] = F.cross_entropy(logits, act_target)
        if self.box_loss == "weighted":
            pred, tgt = self.predict(out), target
        else:
            pred, tgt = boxes, target[:, None].expand_as(boxes)
        return losses | box_regression_losses(pred, tgt, self.loss_terms)


class MLPDetector(nn.Module):
    """"w/o QDA": the box regressed from H alone by the same 3-layer MLP, no cross-attention."""

    def __init__(self, query_dim: int, dim: int = 256, giou: bool = False, loss_terms: tuple[str, ...] | None = None):
        super().__init__()
        self.loss_terms = _terms(loss_terms, giou, ("loss_box",), "MLPDetector")
        self.giou = "loss_giou" in self.loss_terms
        self.box_head = MLP(query_dim, dim, 4, 3)
        self.num_scales = 0
        self.uses_query = True

    def forward(self, h: torch.Tensor, features=None, positions=None) -> dict[str, torch.Tensor]:
        return {"boxes": cxcywh_to_xyxy(torch.sigmoid(self.box_head(h)))[:, None]}

    def predict(self, out):
        return out["boxes"][:, 0]

    def loss(self, out, target):
        return box_regression_losses(out["boxes"][:, 0], target, self.loss_terms)


# =============================================================================================
# the registry of ``detector.type``
# =============================================================================================
class Detector(Protocol):
    """What ``HiLMD`` may call on a detector head (whether it attends features is its spec's
    ``uses_features``, declared there once).

    The output contract: ``forward`` returns a dict whose every value is batch-first (``HiLMD``
    keeps the rows that have a box with ``v[has_box]``): ``boxes`` B x S x 4, S >= 1 candidate
    boxes (one per scale, or 1), normalized xyxy in [0, 1] (x0 <= x1, y0 <= y1), always present;
    other keys are the head's own (``query_aware``: ``logits`` B x S, the scale scores). ``loss``
    returns exactly ``loss_terms``, each a scalar; ``predict`` one box per sample."""

    uses_query: bool                 # reads H, the LLM's hidden state (else a learned query or nothing)
    loss_terms: tuple[str, ...]      # the terms ``loss`` returns (its spec's ``loss_weights`` turned on)

    def __call__(self, h: torch.Tensor, features: list[torch.Tensor] | None,
                 positions: list[torch.Tensor] | None) -> dict[str, torch.Tensor]: ...

    def predict(self, out: dict[str, torch.Tensor]) -> torch.Tensor: ...        # B x 4 xyxy in [0, 1]

    def loss(self, out: dict[str, torch.Tensor], target: torch.Tensor) -> dict[str, torch.Tensor]: ...


@dataclass(frozen=True)
class DetectorSpec:
    """One ``detector.type``: a head (``build``), or boxes the LLM writes as text (``box_text``).

    ``build(settings, query_dim, feature_dims, loss_terms)`` gets the DetectorSettings, the LLM width,
    the widths of the features it attends (``None`` unless ``uses_features``) and the loss terms to
    compute (those of ``loss_weights`` whose resolved weight is > 0, in its order).
    ``loss_weights``: a head's loss terms with their default weights w_k (DETR's weight dict; 0:
    a term off unless ``loss.weights`` turns it on); L = L_cap + lambda_det sum_k w_k L_k.
    ``uses_features``: the head cross-attends visual features (I_i, or Z_v; ``detector.source``).
    ``trains_added_tokens``: the embedding rows of the tokens added to the LLM's vocabulary train
    (VisionLLM's ``<bin_k>``)."""

    build: Callable[..., nn.Module] | None = None
    box_text: Callable[[object], BoxText] | None = None
    uses_features: bool = False
    trains_added_tokens: bool = False
    loss_weights: Mapping[str, float] = field(default_factory=dict)

    def __post_init__(self):
        if (self.build is None) == (self.box_text is None):
            raise ValueError("a DetectorSpec has a head (build) or boxes as text (box_text), one of them")
        if self.build is not None and not self.loss_weights:
            raise ValueError("a detector head declares its loss terms with their default weights (loss_weights)")
        if self.build is None and self.loss_weights:
            raise ValueError("boxes as text are trained by L_cap: a box_text detector has no loss_weights")


DETECTORS: Registry[DetectorSpec] = Registry("detector.type", DetectorSpec)

_QUERY_AWARE_WEIGHTS = {"loss_act": 1.0, "loss_box": 1.0, "loss_giou": 0.0}   # the paper's L_act + L_box
DETECTORS.register("query_aware", DetectorSpec(   # the paper's (Eq. 4-5)
    build=lambda s, query_dim, dims, terms: QueryAwareDetector(
        query_dim, dims, s.dim, s.num_heads, s.box_loss, learned_query=False, reference=s.reference,
        loss_terms=terms),
    uses_features=True, loss_weights=_QUERY_AWARE_WEIGHTS))
DETECTORS.register("detr", DetectorSpec(          # a learned query in place of H
    build=lambda s, query_dim, dims, terms: QueryAwareDetector(
        query_dim, dims, s.dim, s.num_heads, s.box_loss, learned_query=True, reference=s.reference,
        loss_terms=terms),
    uses_features=True, loss_weights=_QUERY_AWARE_WEIGHTS))
DETECTORS.register("mlp", DetectorSpec(           # "w/o QDA": the box from H alone
    build=lambda s, query_dim, dims, terms: MLPDetector(query_dim, s.dim, loss_terms=terms),
    loss_weights={"loss_box": 1.0, "loss_giou": 0.0}))
DETECTORS.register("llm_numeric", DetectorSpec(box_text=lambda s: BoxText()))          # Shikra
DETECTORS.register("llm_vocab", DetectorSpec(box_text=lambda s: BinBoxText(s.num_bins),  # VisionLLM
                                             trains_added_tokens=True))


def detector_source(source: str, has_hrs: bool) -> str:
    """What a feature-attending head attends: the HRS scales I_i (``hrs``) or Z_v (``visual_tokens``);
    ``auto`` takes I when the HRS encoder exists (the bases without one use Z_v, paper §4.2)."""
    if source == "auto":
        return "hrs" if has_hrs else "visual_tokens"
    if source == "hrs" and not has_hrs:
        raise ValueError("detector.source: hrs needs spatial.enabled: true")
    if source not in ("hrs", "visual_tokens"):
        raise ValueError(f"detector.source must be auto | hrs | visual_tokens, got {source!r}")
    return source
