"""Per-term loss weights (``loss.weights``, DETR's weight dict): L = L_cap + lambda_det sum_k w_k L_k.

Each head's defaults come from its spec (``DetectorSpec.loss_weights``); ``loss.giou_weight`` is
the same setting as ``loss.weights.loss_giou``; L1 / GIoU are computed by one helper for every head.
"""

from __future__ import annotations

import pytest
import torch
import torch.nn.functional as F
from model_helpers import tiny_batch, tiny_model

from hilmd.model import detector as D
from hilmd.model.loss import term_weights


def test_the_paper_defaults_come_from_the_heads_spec():
    assert D.DETECTORS.get("query_aware").loss_weights == {"loss_act": 1.0, "loss_box": 1.0, "loss_giou": 0.0}
    m = tiny_model(loss={"lambda_det": 3.0})
    assert m.criterion.weights() == {"loss_cap": 1.0, "loss_act": 3.0, "loss_box": 3.0}
    assert m.detector.loss_terms == ("loss_act", "loss_box")     # a term of weight 0 is not computed


def test_loss_weights_scale_each_term_and_lambda_det_scales_them_all():
    m = tiny_model(loss={"lambda_det": 2.0, "weights": {"loss_box": 5.0, "loss_giou": 0.5}})
    assert m.criterion.weights() == {"loss_cap": 1.0, "loss_act": 2.0, "loss_box": 10.0, "loss_giou": 1.0}
    losses, _ = m(tiny_batch(m))
    want = losses["loss_cap"] + 2.0 * (losses["loss_act"] + 5.0 * losses["loss_box"] + 0.5 * losses["loss_giou"])
    assert torch.allclose(losses["loss"], want)
    off = tiny_model(loss={"weights": {"loss_act": 0.0}})
    assert "loss_act" not in off(tiny_batch(off))[0] and "loss_act" not in off.criterion.weights()


def test_giou_weight_is_loss_weights_loss_giou():
    """The rule that keeps the configs that set loss.giou_weight (the tiny scale's 2.0): the same weight."""
    old = tiny_model(loss={"giou_weight": 2.0})
    new = tiny_model(loss={"weights": {"loss_giou": 2.0}})
    assert old.criterion.weights() == new.criterion.weights() == {
        "loss_cap": 1.0, "loss_act": 2.0, "loss_box": 2.0, "loss_giou": 4.0}
    a, b = old(tiny_batch(old))[0], new(tiny_batch(new))[0]
    assert set(a) == set(b) and all(torch.equal(a[k], b[k]) for k in a)
    assert tiny_model(loss={"giou_weight": 2.0, "weights": {"loss_giou": 2.0}}).criterion.weights()["loss_giou"] == 4.0
    with pytest.raises(ValueError, match="set one of them"):
        tiny_model(loss={"giou_weight": 2.0, "weights": {"loss_giou": 1.0}})


@pytest.mark.parametrize(("weights", "detector", "match"), [
    ({"loss_corner": 1.0}, "query_aware", r"loss.weights.loss_corner: .* no such loss term \(its terms: loss_act, "
                                          r"loss_box, loss_giou\)"),
    ({"loss_act": 1.0}, "mlp", r"loss.weights.loss_act: detector.type mlp has no such loss term"),
    ({"loss_cap": 2.0}, "query_aware", r"loss.weights.loss_cap: L_cap's weight is 1"),
    ({"loss_box": -1.0}, "query_aware", r"loss.weights.loss_box must be >= 0"),
    ({"loss_box": 1.0}, "llm_numeric", r"loss.weights: detector.type llm_numeric writes its boxes as text"),
])
def test_a_weight_the_head_has_no_term_for_is_refused(weights, detector, match):
    with pytest.raises(ValueError, match=match):
        tiny_model(detector={"type": detector}, loss={"weights": weights})


def test_term_weights_rule():
    assert term_weights({"a": 1.0, "loss_giou": 0.0}, {"a": 3.0}, 0.5) == {"a": 3.0, "loss_giou": 0.5}
    with pytest.raises(ValueError, match="has no loss_giou term"):
        term_weights({"a": 1.0}, None, 0.5, "head x")


def test_every_head_computes_l1_and_giou_in_one_helper(monkeypatch):
    calls = []
    real = D.box_regression_losses
    monkeypatch.setattr(D, "box_regression_losses", lambda p, t, terms: calls.append(terms) or real(p, t, terms))
    target = torch.tensor([[0.1, 0.2, 0.5, 0.6], [0.3, 0.3, 0.9, 0.8]])
    heads = [D.QueryAwareDetector(8, [4], dim=8, num_heads=2, loss_terms=("loss_act", "loss_box", "loss_giou")),
             D.MLPDetector(8, 8, loss_terms=("loss_box", "loss_giou"))]
    for head in heads:
        out = head(torch.randn(2, 8), [torch.randn(2, 5, 4)])
        losses = head.loss(out, target)
        box = out["boxes"][:, 0]
        assert torch.allclose(losses["loss_box"], F.l1_loss(box, target))
        assert torch.allclose(losses["loss_giou"], (1 - D.generalized_iou(box, target)).mean())
    assert calls == [("loss_act", "loss_box", "loss_giou"), ("loss_box", "loss_giou")]


def test_box_regression_losses_values():
    pred = torch.tensor([[0.0, 0.0, 0.5, 0.5]])
    tgt = torch.tensor([[0.5, 0.5, 1.0, 1.0]])     # disjoint, hull = the unit square: GIoU = 0 - (1 - 0.5) / 1
    out = D.box_regression_losses(pred, tgt, ("loss_box", "loss_giou"))
    assert out["loss_box"].item() == pytest.approx(0.5)
    assert out["loss_giou"].item() == pytest.approx(1.5)
    assert set(D.box_regression_losses(pred, tgt, ("loss_box",))) == {"loss_box"}
