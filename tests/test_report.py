"""hilmd.report: docs/results.md assembled from the sweep runner's records, never typed by hand."""

import json

from hilmd.report import build_report

REFS = {
    "a": "there is blue van cutting into the ego lane. The ego car may move straight ahead. Please need to halt.",
    "b": "there is red sedan slowing down in the ego lane. The ego car may move straight ahead. Please need to halt.",
}
WRONG = "there is pedestrian crossing the road. The ego car may move straight ahead. Please kindly give way."
TABLE = """| Row | B4 ours | seeds |
|---|---|---|
| Second row | 2.0 | 1 |
| First row | 1.0 | 1 |
"""


def _sweep(tmp_path):
    data = tmp_path / "data"
    (data / "rolisp").mkdir(parents=True)
    (data / "rolisp" / "test.json").write_text(json.dumps(
        {"annotations": [{"id": k, "image_id": k, "caption": v} for k, v in REFS.items()]}))
    sweep = tmp_path / "results" / "demo"
    sweep.mkdir(parents=True)
    (sweep / "table.md").write_text(TABLE)
    (sweep / "sweep.json").write_text(json.dumps({"sweep": "demo", "scale": "tiny", "seeds": [0]}))
    for i, (label, caption) in enumerate((("First row", REFS["a"]), ("Second row", WRONG.upper()))):
        cell = sweep / f"cell{i}-seed0-abc{i}"
        cell.mkdir()
        (cell / "cell.json").write_text(json.dumps({"status": "done", "scale": "tiny", "label": label,
                                                    "wall_time_s": 100.0 + i, "git": {"commit": "f" * 40}}))
        (cell / "config.yaml").write_text(f"data:\n  init_args:\n    drama_root: {data}\n")
        (cell / "test_predictions.json").write_text(json.dumps([{"id": k, "image_id": k, "caption": caption} for k in REFS]))
    return tmp_path / "results"


def test_report_has_the_command_times_table_and_captions_part_by_part(tmp_path):
    results = _sweep(tmp_path)
    intro = tmp_path / "notes.md"
    intro.write_text("## Reading\n\nhand-written analysis")
    text = build_report(["demo", "missing"], results, tmp_path / "docs" / "results.md", str(intro))
    assert (tmp_path / "docs" / "results.md").read_text() == text
    assert "hand-written analysis" in text
    assert "`make table-demo SCALE=tiny SEEDS=1`" in text
    assert "2 cells finished (0 failed), 3.4 min of cell wall time (per cell 100–101 s)" in text
    assert TABLE.strip() in text
    assert "## missing\n\nNot run yet: `make table-missing`." in text
    lines = text.splitlines()
    prior = lines.index(next(x for x in lines if x.startswith("| *always the most frequent sentence*")))
    # columns: object, risk, intention, suggestion; the prior: the most frequent sentence of 2 clips
    assert lines[prior] == "| *always the most frequent sentence* | 50.0 | 50.0 | 100.0 | 100.0 | 1 | 100 % |"
    # rows in the table's order; "Second row" writes one wrong caption (upper case: normalised) for both
    assert lines[prior + 1] == "| Second row | 0.0 ± 0.0 | 0.0 ± 0.0 | 100.0 ± 0.0 | 0.0 ± 0.0 | 1 | 100 % |"
    assert lines[prior + 2] == "| First row | 50.0 ± 0.0 | 50.0 ± 0.0 | 100.0 ± 0.0 | 100.0 ± 0.0 | 1 | 100 % |"


def test_report_skips_the_captions_when_the_test_split_is_not_here(tmp_path):
    results = _sweep(tmp_path)
    (tmp_path / "data" / "rolisp" / "test.json").unlink()
    text = build_report(["demo"], results, tmp_path / "out.md")
    assert "part by part" not in text and TABLE.strip() in text
