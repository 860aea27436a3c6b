"""Pictures of predictions (box pixels, band size) and trajectory parsing / ADE / FDE by hand."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from hilmd.evaluation import compute_metrics
from hilmd.evaluation.render import (
    PRED_COLOR,
    REF_COLOR,
    box_to_pixels,
    draw_prediction,
    save_prediction_grid,
)
from hilmd.evaluation.trajectory import parse_waypoints, trajectory_metrics

# ------------------------------------------------------------------------------------------ render


def test_draw_prediction_colours_the_box_edges_and_adds_a_band():
    img = np.full((200, 400, 3), 90, np.uint8)
    out = draw_prediction(img, [0.25, 0.25, 0.75, 0.75], "there is red truck slowing down in the ego lane. "
                          "The ego car may move straight ahead. Please need to halt.",
                          box_ref=[0.0, 0.0, 0.2, 0.5], caption_ref="there is red truck.", thickness=2)
    assert out.shape[1] == 400 and out.shape[0] > 200 and out.dtype == np.uint8
    assert img[100, 100].tolist() == [90, 90, 90]  # input untouched
    x1, y1, x2, y2 = box_to_pixels([0.25, 0.25, 0.75, 0.75], 400, 200)
    assert (x1, y1, x2, y2) == (100, 50, 299, 149)
    for x, y in ((x1, y1), (x2, y2), ((x1 + x2) // 2, y1), (x1, (y1 + y2) // 2)):
        assert out[y, x].tolist() == list(PRED_COLOR), (x, y)
    rx2, ry2 = box_to_pixels([0.0, 0.0, 0.2, 0.5], 400, 200)[2:]
    assert out[ry2, rx2 // 2].tolist() == list(REF_COLOR)
    assert out[(y1 + y2) // 2, (x1 + x2) // 2].tolist() == [90, 90, 90]  # inside: untouched
    band = out[200:]
    assert (band == 255).all(axis=2).mean() > 0.7  # white band ...
    assert (band != 255).any()  # ... with text
    # a long caption wraps into more lines: a taller band
    taller = draw_prediction(img, None, "word " * 80)
    shorter = draw_prediction(img, None, "word")
    assert taller.shape[0] > shorter.shape[0] > 200


def test_draw_prediction_accepts_float_and_gray_images():
    out = draw_prediction(np.zeros((50, 60), np.float32), [0, 0, 1, 1], "x")
    assert out.shape[1] == 60 and out.shape[2] == 3
    assert out[0, 0].tolist() == list(PRED_COLOR)


def test_save_prediction_grid(tmp_path):
    anns = [{"id": i, "caption": f"there is car {i}.", "boxes": [0.1, 0.1, 0.5, 0.5]} for i in range(5)]
    preds = [{"id": i, "caption": "there is car.", "boxes": [0.2, 0.2, 0.6, 0.6]} for i in range(5)]
    paths = save_prediction_grid(preds, anns, lambda a: np.zeros((100, 2000, 3), np.uint8), tmp_path / "p", n=3)
    assert len(paths) == 3 and all(p.is_file() for p in paths)
    import cv2

    assert cv2.imread(str(paths[0])).shape[1] == 1000  # downscaled to max_width
    assert len(json.loads((tmp_path / "p" / "index.json").read_text())) == 3


# -------------------------------------------------------------------------------------- trajectory


@pytest.mark.parametrize("text,expected", [
    ("(1.0, 2.0), (3, 4)", [(1.0, 2.0), (3.0, 4.0)]),
    ("[(0.12,-3.5),( -1 , 2.25 )]", [(0.12, -3.5), (-1.0, 2.25)]),
    ("The future trajectory is [1.5, 2], [ -0.5 ,  .75 ] and then it stops.", [(1.5, 2.0), (-0.5, 0.75)]),
    ("(1e-1, 2E1) (3., 4)", [(0.1, 20.0), (3.0, 4.0)]),
    ("no waypoints here", []),
    ("(1, 2, 3)", []),
])
def test_parse_waypoints(text, expected):
    got = parse_waypoints(text)
    assert len(got) == len(expected)
    for g, e in zip(got, expected):
        assert g == pytest.approx(e)


def _traj(points):
    return ", ".join(f"({x}, {y})" for x, y in points)


def test_ade_fde_l2_by_hand():
    gt = [(0, 1), (0, 2), (0, 3), (0, 4)]
    a = [(0, 1), (0, 2), (0, 3), (3, 8)]        # d = 0, 0, 0, 5
    b = [(1, 1), (0, 2), (0, 1), (0, 4), (9, 9)]  # d = 1, 0, 2, 0 (extra point ignored)
    c = [(0, 1), (0, 2)]                           # 2 < 4 waypoints: parse failure
    m = trajectory_metrics([_traj(a), "Sure! " + _traj(b) + " done.", _traj(c), "I cannot tell."],
                           [_traj(gt)] * 4, num_steps=4, dt=0.5)
    assert m["n_valid"] == 2 and m["n_parse_fail"] == 2 and m["parse_fail_rate"] == 0.5
    assert m["n_extra_waypoints"] == 1
    assert m["ade"] == pytest.approx(((0 + 0 + 0 + 5) / 4 + (1 + 0 + 2 + 0) / 4) / 2)
    assert m["fde"] == pytest.approx((5 + 0) / 2)
    assert m["l2_0.5s"] == pytest.approx(0.5)
    assert m["l2_1s"] == pytest.approx(0.0)
    assert m["l2_1.5s"] == pytest.approx(1.0)
    assert m["l2_2s"] == pytest.approx(2.5)
    assert m["l2_avg"] == pytest.approx((0.0 + 2.5) / 2)  # mean of l2_1s, l2_2s (no 3 s step here)


def test_trajectory_through_compute_metrics_and_failures():
    gt = [(0.0, 0.5 * k) for k in range(1, 7)]
    pred = [(0.3, 0.5 * k + 0.4) for k in range(1, 7)]  # constant offset 0.5 m
    anns = [{"id": 0, "caption": _traj(gt)}, {"id": 1, "caption": _traj(gt)}]
    m = compute_metrics(anns, [{"id": 0, "caption": _traj(pred)}], metrics=["trajectory"])
    assert m["ade"] == pytest.approx(0.5) and m["fde"] == pytest.approx(0.5)
    assert m["l2_3s"] == pytest.approx(0.5) and m["l2_avg"] == pytest.approx(0.5)
    assert m["n_parse_fail"] == 1 and m["n_missing"] == 1  # the missing prediction is a parse failure
    none = trajectory_metrics(["garbage"], [_traj(gt)])
    assert none["ade"] is None and none["n_parse_fail"] == 1
    with pytest.raises(ValueError, match="reference 0"):
        trajectory_metrics([_traj(pred)], [_traj(gt[:3])])
    assert not math.isnan(m["ade"])
