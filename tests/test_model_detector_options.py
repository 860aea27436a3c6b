"""The detector options beyond the paper: the GIoU term and the attention's reference point."""

from __future__ import annotations

import pytest
import torch
from model_helpers import tiny_batch, tiny_model

from hilmd.model.detector import QueryAwareDetector, generalized_iou
from hilmd.model.hrs_encoder import grid_centres
from hilmd.model.loss import Criterion


def test_generalized_iou_by_hand():
    a = torch.tensor([0.0, 0.0, 0.5, 0.5])
    assert float(generalized_iou(a, a)) == pytest.approx(1.0)
    # half-overlapping: inter 0.125, union 0.375, hull 0.5 x 0.75 = 0.375 = union -> GIoU = IoU
    b = torch.tensor([0.0, 0.25, 0.5, 0.75])
    assert float(generalized_iou(a, b)) == pytest.approx(0.125 / 0.375)
    # disjoint: IoU 0, hull 1 x 1, union 0.5 -> GIoU = -0.5; the farther apart, the lower
    c = torch.tensor([0.5, 0.5, 1.0, 1.0])
    assert float(generalized_iou(a, c)) == pytest.approx(-0.5)
    near, far = torch.tensor([0.55, 0.0, 1.0, 0.5]), torch.tensor([0.8, 0.0, 1.0, 0.5])
    assert float(generalized_iou(a, near)) > float(generalized_iou(a, far))


def test_grid_centres_follow_the_flattening_order():
    # a 2 x 3 map flattened row-major: token k is row k // 3, column k % 3
    c = grid_centres(2, 3)
    assert c.shape == (6, 2)
    assert torch.allclose(c[4], torch.tensor([1.5 / 3, 1.5 / 2]))    # row 1, column 1 -> (x, y)
    assert torch.allclose(c[2], torch.tensor([2.5 / 3, 0.5 / 2]))


def test_reference_point_is_the_attention_weighted_token_centre():
    torch.manual_seed(0)
    det = QueryAwareDetector(8, [4], dim=8, num_heads=2, reference=True)
    last = det.box_head.layers[-1]
    torch.nn.init.zeros_(last.weight)
    torch.nn.init.zeros_(last.bias)                                    # offsets 0, w = h = 0.5
    feats, pos = torch.randn(3, 6, 4), grid_centres(2, 3)
    h = torch.randn(3, 8)
    out = det(h, [feats], [pos])
    q = det.query_proj(h)[:, None]
    kv = det.feature_proj[0](feats)
    _, w = det.attn(q, kv, kv, need_weights=True, average_attn_weights=True)
    ref = w[:, 0] @ pos                                                  # B x 2
    centre = (out["boxes"][:, 0, :2] + out["boxes"][:, 0, 2:]) / 2
    assert torch.allclose(centre, ref, atol=1e-5)
    # without positions (e.g. Z_v as the source) the paper's head is used: the centre is sigmoid(0)
    plain = det(h, [feats])
    assert torch.allclose((plain["boxes"][:, 0, :2] + plain["boxes"][:, 0, 2:]) / 2, torch.full((3, 2), 0.5))


def test_reference_point_gives_the_attention_a_gradient_from_the_first_step():
    torch.manual_seed(0)
    feats, pos, h = torch.randn(4, 6, 4), grid_centres(2, 3), torch.randn(4, 8)
    target = torch.tensor([[0.0, 0.0, 0.3, 0.4]]).expand(4, 4)
    grads = {}
    for ref in (False, True):
        torch.manual_seed(1)
        det = QueryAwareDetector(8, [4], dim=8, num_heads=2, reference=ref, giou=True)
        loss = sum(det.loss(det(h, [feats], [pos]), target).values())
        loss.backward()
        grads[ref] = det.query_proj.weight.grad.norm().item()
    assert grads[True] > grads[False]


def test_criterion_weights_the_giou_term_and_the_model_trains_with_both_options():
    assert Criterion(2.0, "joint", 0.5).weights()["loss_giou"] == pytest.approx(1.0)
    with pytest.raises(ValueError, match="giou_weight"):
        Criterion(2.0, "joint", -1.0)
    m = tiny_model(detector={"reference": True}, loss={"giou_weight": 1.0})
    assert m.detector.reference and m.detector.giou
    m.train()
    losses, det_out = m(tiny_batch(m))
    assert {"loss_cap", "loss_act", "loss_box", "loss_giou"} <= set(losses)
    parts = losses["loss_cap"] + 2.0 * (losses["loss_act"] + losses["loss_box"] + losses["loss_giou"])
    assert torch.allclose(losses["loss"], parts)
    losses["loss"].backward()
    assert m.detector.query_proj.weight.grad is not None
    # the reference point uses the HRS grids: positions exist for every scale after a forward
    pos = m.spatial_encoder.token_positions()
    assert [p.shape[0] for p in pos] == [h * w for h, w in m.spatial_encoder.grid_shapes]
