"""IoU, size bins, missing / unknown / duplicate / malformed predictions, the CLI, SPICE's error. No Java
for captions here (only ``-version`` for the SPICE check)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from hilmd.evaluation import SpiceConfig, box_iou, compute_metrics
from hilmd.evaluation.detection import DEFAULT_SIZE_BINS

FIXTURE = Path(__file__).parent / "fixtures" / "eval_captions.json"


def _ann(i, box):
    return {"id": i, "image_id": f"/seq/{i:06d}/frame_{i:06d}.png", "caption": "there is car.", "boxes": box,
            "width": 1920, "height": 1208}


def test_box_iou_by_hand():
    assert box_iou([0, 0, 0.5, 0.5], [0.25, 0.25, 0.75, 0.75]) == pytest.approx(0.0625 / 0.4375)
    assert box_iou([0, 0, 0.5, 0.5], [0, 0, 0.5, 0.5]) == pytest.approx(1.0)
    assert box_iou([0, 0, 0.2, 0.2], [0.5, 0.5, 0.6, 0.6]) == 0.0
    assert box_iou([0.1, 0.1, 0.3, 0.5], [0.2, 0.0, 0.4, 0.3]) == pytest.approx(0.02 / (0.08 + 0.06 - 0.02))
    assert box_iou([0.3, 0.3, 0.3, 0.3], [0.3, 0.3, 0.3, 0.3]) == 0.0  # empty union


def test_miou_and_size_bins_by_hand():
    # default bins: area < 0.001024 small, < 0.009216 medium, else large
    anns = [_ann(0, [0.50, 0.50, 0.52, 0.52]),   # area 0.0004 -> S
            _ann(1, [0.10, 0.10, 0.12, 0.14]),   # area 0.0008 -> S
            _ann(2, [0.20, 0.20, 0.25, 0.25]),   # area 0.0025 -> M
            _ann(3, [0.00, 0.00, 0.50, 0.50]),   # area 0.25   -> L
            _ann(4, [0.40, 0.40, 0.60, 0.80])]   # area 0.08   -> L
    preds = [{"id": 0, "caption": "x", "boxes": [0.51, 0.50, 0.53, 0.52]},   # IoU 0.0002/0.0006 = 1/3
             {"id": 1, "caption": "x", "boxes": [0.10, 0.10, 0.12, 0.14]},   # IoU 1
             {"id": 2, "caption": "x", "boxes": [0.20, 0.20, 0.25, 0.30]},   # IoU 0.0025/0.005 = 0.5
             {"id": 3, "caption": "x", "boxes": [0.25, 0.25, 0.75, 0.75]}]   # IoU 1/7; id 4 missing -> 0
    m = compute_metrics(anns, preds, metrics=["iou"])
    ious = [1 / 3, 1.0, 0.5, 0.0625 / 0.4375, 0.0]
    assert m["miou"] == pytest.approx(100 * sum(ious) / 5)
    assert m["iou_s"] == pytest.approx(100 * (1 / 3 + 1) / 2)
    assert m["iou_m"] == pytest.approx(50.0)
    assert m["iou_l"] == pytest.approx(100 * (0.0625 / 0.4375 + 0) / 2)
    assert m["n"] == 5 and m["n_missing"] == 1 and m["n_no_box"] == 0
    b = m["size_bins"]
    assert (b["small_max_area"], b["medium_max_area"]) == pytest.approx((0.001024, 0.009216))
    assert (b["n_small"], b["n_medium"], b["n_large"]) == (2, 1, 2)
    assert "bleu4" not in m


def test_custom_bins_threshold_is_exclusive():
    anns = [_ann(0, [0, 0, 0.25, 0.25]), _ann(1, [0, 0, 0.5, 0.5]), _ann(2, [0, 0, 0.125, 0.125])]
    preds = [{"id": i, "caption": "x", "boxes": a["boxes"]} for i, a in enumerate(anns)]
    m = compute_metrics(anns, preds, metrics=["miou"], size_bins=(0.0625, 0.25))
    # area 0.0625 is not < 0.0625 -> medium; 0.25 is not < 0.25 -> large; 0.015625 -> small
    assert (m["size_bins"]["n_small"], m["size_bins"]["n_medium"], m["size_bins"]["n_large"]) == (1, 1, 1)
    assert m["miou"] == pytest.approx(100.0)
    with pytest.raises(ValueError, match="size_bins"):
        compute_metrics(anns, preds, metrics=["iou"], size_bins=(0.1, 0.01))


def test_empty_bin_is_none_and_no_box_is_zero():
    anns = [_ann(0, [0, 0, 0.5, 0.5]), _ann(1, [0, 0, 1, 1])]
    preds = [{"id": 0, "caption": "x", "boxes": [0, 0, 0.5, 0.5]}, {"id": 1, "caption": "x", "boxes": None}]
    m = compute_metrics(anns, preds, metrics=["iou"])
    assert m["iou_s"] is None and m["iou_m"] is None
    assert m["iou_l"] == pytest.approx(50.0) and m["miou"] == pytest.approx(50.0)
    assert m["n_no_box"] == 1 and m["n_missing"] == 0


def test_unknown_duplicate_and_malformed_predictions_are_errors():
    anns = [_ann(0, [0, 0, 0.5, 0.5]), _ann(1, [0, 0, 1, 1])]
    with pytest.raises(ValueError, match="unknown annotation id 7"):
        compute_metrics(anns, [{"id": 7, "caption": "x", "boxes": [0, 0, 1, 1]}], metrics=["iou"])
    with pytest.raises(ValueError, match="duplicate prediction .* 0"):
        compute_metrics(anns, [{"id": 0, "caption": "x", "boxes": [0, 0, 1, 1]}] * 2, metrics=["iou"])
    for bad in ([0, 0, 1], [0.5, 0, 0.4, 1], [0, 0, 900, 600], [0, 0, float("nan"), 1], ["a", 0, 1, 1]):
        with pytest.raises(ValueError, match="id 1"):
            compute_metrics(anns, [{"id": 1, "caption": "x", "boxes": bad}], metrics=["iou"])
    with pytest.raises(ValueError, match="duplicate annotation id 0"):
        compute_metrics([anns[0], anns[0]], [], metrics=["iou"])
    with pytest.raises(ValueError, match="unknown metric"):
        compute_metrics(anns, [], metrics=["bleu5"])


def test_official_file_dict_and_nested_box_accepted():
    data = {"annotations": [_ann(0, [0.1, 0.1, 0.30000000000000004, 0.5])], "images": [], "type": "captions"}
    m = compute_metrics(data, [{"id": 0, "image_id": "x", "caption": "x", "boxes": [[0.1, 0.1, 0.3, 0.5]]}],
                        metrics=["iou"])
    assert m["miou"] == pytest.approx(100.0)


def test_spice_without_setup_says_what_is_missing(monkeypatch, tmp_path):
    monkeypatch.delenv(SpiceConfig.ENV_JAVA, raising=False)
    monkeypatch.delenv(SpiceConfig.ENV_CORENLP, raising=False)
    anns = [_ann(0, [0, 0, 1, 1])]
    with pytest.raises(RuntimeError, match="Java 8.*stanford-corenlp-3.6.0.jar"):
        compute_metrics(anns, [], metrics=["spice"])
    with pytest.raises(RuntimeError) as e:
        compute_metrics(anns, [], metrics=["spice"], spice=SpiceConfig(java="java", corenlp_dir=str(tmp_path)))
    msg = str(e.value)
    assert "needs Java 8" in msg and "stanford-corenlp-3.6.0-models.jar not found" in msg
    assert "spice" not in compute_metrics(anns, [], metrics=["iou"])


def test_cli_writes_and_prints_metrics(tmp_path, capsys):
    from hilmd.evaluation.cli import main

    data = json.loads(FIXTURE.read_text())
    ann_path, pred_path = tmp_path / "val.json", tmp_path / "preds.json"
    ann_path.write_text(json.dumps({"annotations": data["annotations"], "images": []}))
    pred_path.write_text(json.dumps(data["predictions"]))
    out = tmp_path / "m" / "metrics.json"
    rc = main(["--annotations", str(ann_path), "--predictions", str(pred_path), "--out", str(out),
               "--metrics", "bleu", "rouge_l", "cider", "iou", "--size-bins", "0.001", "0.01"])
    assert rc == 0
    cap = capsys.readouterr()
    written = json.loads(out.read_text())
    assert json.loads(cap.out) == written
    assert "small < 0.001" in cap.err and "medium < 0.01" in cap.err
    ref = compute_metrics(data["annotations"], data["predictions"], metrics=["bleu", "rouge_l", "cider", "iou"],
                          size_bins=(0.001, 0.01))
    for k in ("bleu4", "rouge_l", "cider", "miou", "iou_s", "iou_m", "iou_l", "n", "n_missing", "n_no_box"):
        assert written[k] == ref[k], k
    assert written["n_missing"] == 1 and written["n_no_box"] == 1 and "meteor" not in written
    pred_path.write_text(json.dumps(data["predictions"] + [{"id": 9999, "caption": "x", "boxes": [0, 0, 1, 1]}]))
    assert main(["--annotations", str(ann_path), "--predictions", str(pred_path), "--metrics", "iou"]) == 2
    assert "unknown annotation id 9999" in capsys.readouterr().err


def test_default_bins_are_coco_on_1000px():
    assert DEFAULT_SIZE_BINS == pytest.approx((0.001024, 0.009216))
