"""hilmd.evaluation.parts: per-sentence exact-match accuracy of ROLISP captions, with its prior."""

from pathlib import Path

import pytest

from hilmd.evaluation.parts import caption_part, part_accuracy, sentences, summarize, sweep_row

REFS = {
    "a": "there is blue van cutting into the ego lane. The ego car may move straight ahead. Please need to halt.",
    "b": "there is red sedan slowing down in the ego lane. The ego car may move straight ahead. Please need to halt.",
    "c": "there is pedestrian wearing gray shirt crossing the road in front of the ego car. The ego car may "
         "move straight ahead. Please kindly give way.",
    "d": "there is row of traffic cones in front of the ego car. The ego car may move to the left. "
         "Please with care, navigate around the important object.",
}


def test_sentences_split_on_full_stops_only():
    s = sentences("There is X.  The ego car may turn.\nPlease with care, navigate around it.")
    assert s == ["there is x.", "the ego car may turn.", "please with care, navigate around it."]


def test_caption_part_is_what_part_accuracy_compares():
    c = REFS["c"]
    assert caption_part(c, "object") == "there is pedestrian wearing"
    assert caption_part(c, "suggestion") == "please kindly give way."
    assert caption_part(c, "intention") == "the ego car may move straight ahead."
    assert caption_part("there is a cone.", "suggestion") == ""           # a missing sentence is ''
    assert caption_part(c, "all") == tuple(sentences(c))
    with pytest.raises(ValueError, match="caption part must be one of"):
        caption_part(c, "colour")


def test_sweep_row_drops_the_seed_and_key_of_a_cell():
    assert sweep_row(Path("results/trends/ours-w-o-st-seed0-6fd841ccd5")) == "ours-w-o-st"
    assert sweep_row(Path("results/trends/w-o-alpha-seed12-27b9a7180a/")) == "w-o-alpha"
    assert sweep_row("/tmp/my-run") == "my-run"                                  # not a cell: its own row


def test_perfect_predictions_score_100_and_the_prior_is_the_most_frequent_sentence():
    acc = part_accuracy(dict(REFS), REFS)
    for key in ("risk", "intention", "suggestion", "object", "all"):
        assert acc[key] == 100.0
    assert acc["intention_prior"] == 75.0          # "move straight ahead" in 3 of 4
    assert acc["suggestion_prior"] == 50.0         # "need to halt" in 2 of 4
    assert acc["risk_prior"] == 25.0 and acc["object_prior"] == 25.0
    assert acc["distinct"] == 4 and acc["mode_share"] == 25.0 and acc["missing"] == 0


def test_a_collapsed_model_scores_its_caption_s_share_and_missing_clips_count_as_wrong():
    one = REFS["c"]
    preds = {k: one for k in ("a", "b", "c")}                       # "d" has no prediction
    acc = part_accuracy(preds, REFS)
    assert acc["risk"] == 25.0 and acc["suggestion"] == 25.0        # right for "c" only
    assert acc["intention"] == 75.0                                 # a, b, c all move straight ahead
    assert acc["object"] == 25.0 and acc["all"] == 25.0
    assert acc["distinct"] == 1 and acc["mode_share"] == 75.0 and acc["missing"] == 1


def test_object_is_colour_and_kind_not_the_action():
    preds = dict(REFS, a="there is blue van driving away from the ego car in the ego lane. "
                         "The ego car may move straight ahead. Please track the vehicle in front.")
    acc = part_accuracy(preds, REFS)
    assert acc["object"] == 100.0 and acc["risk"] == 75.0 and acc["suggestion"] == 75.0


def test_summarize_and_empty_references():
    s = summarize([{"risk": 10.0}, {"risk": 30.0}])
    assert s["risk"] == pytest.approx((20.0, 10.0))
    with pytest.raises(ValueError, match="no reference"):
        part_accuracy({}, {})


def test_benchmark_reads_a_run_s_own_test_split_and_groups_seeds(tmp_path, capsys):
    import json

    from run_helpers import benchmark

    bench = benchmark("caption_accuracy")
    rolisp = tmp_path / "data" / "rolisp"
    rolisp.mkdir(parents=True)
    (rolisp / "test.json").write_text(json.dumps({"annotations": [
        {"id": k, "image_id": k, "caption": v} for k, v in REFS.items()]}))
    for seed, caption in ((0, REFS["c"]), (1, REFS["a"])):
        run = tmp_path / f"ours-seed{seed}-0123abcd{seed}"
        run.mkdir()
        (run / "config.yaml").write_text(f"data:\n  init_args:\n    drama_root: {tmp_path / 'data'}\n")
        (run / "test_predictions.json").write_text(json.dumps([{"id": k, "image_id": k, "caption": caption} for k in REFS]))
    assert bench.main([str(p) for p in sorted(tmp_path.glob("ours-*"))] + ["--by-row"]) == 0
    out = capsys.readouterr().out.splitlines()
    row = next(line for line in out if line.startswith("ours "))
    # suggestion: seed 0 writes c's for all (25 %), seed 1 a's "halt" (50 %): 37.5 ± 12.5
    assert "37.5 ± 12.5" in row and " 1 " in row
    bad = tmp_path / "bad-seed0-00"
    bad.mkdir()
    (bad / "test_predictions.json").write_text(json.dumps([{"caption": "x"}]))
    with pytest.raises(ValueError, match=r"bad-seed0-00/test_predictions.json: prediction #0 has no 'id'"):
        bench.main([str(bad), "--references", str(rolisp / "test.json")])


def test_compute_metrics_reports_the_parts_by_default():
    from hilmd.evaluation import DEFAULT_METRICS, compute_metrics

    anns = [{"id": i, "caption": REFS[k]} for i, k in enumerate(REFS)]
    preds = [{"id": 0, "caption": REFS["a"]}, {"id": 1, "caption": REFS["a"]}, {"id": 2, "caption": REFS["c"]}]
    m = compute_metrics(anns, preds, metrics=["caption_parts"])
    # a right, b gets a's caption (intention and suggestion right), c right, d missing
    assert m["cap_risk"] == 50.0 and m["cap_object"] == 50.0
    assert m["cap_intention"] == 75.0 and m["cap_suggestion"] == 75.0 and m["cap_distinct"] == 2
    assert m["n_missing"] == 1 and "bleu4" not in m and m["metrics"] == ["parts"]
    assert "parts" in DEFAULT_METRICS
