"""hilmd.evaluation.probe (linear probes, clip labels) and diagnostics/readout_probe.py on a smoke run."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import torch
from run_helpers import benchmark, fit_smoke

from hilmd.evaluation.parts import caption_part
from hilmd.evaluation.probe import clip_labels, linear_probe


def test_a_linear_probe_reads_linearly_separable_classes_and_not_noise():
    g = torch.Generator().manual_seed(0)
    x = torch.randn(600, 20, generator=g)
    w = torch.randn(20, 4, generator=g)
    y = (x @ w).argmax(1)
    r = linear_probe((x[:400], y[:400]), (x[400:], y[400:]), steps=300)
    assert r["accuracy"] >= 90.0                        # 20 features, 400 samples: near-perfect
    assert r["majority"] == pytest.approx(100 * torch.bincount(y[400:]).max().item() / 200)
    noise = linear_probe((x[:400], torch.randint(4, (400,), generator=g)), (x[400:], y[400:]), steps=300)
    assert noise["accuracy"] < 45.0                       # 4 classes: chance is ~25-35 %


def test_a_given_head_is_the_one_trained():
    x, y = torch.randn(50, 3), torch.randint(2, (50,))
    head = torch.nn.Linear(3, 2)
    before = head.weight.detach().clone()
    linear_probe((x, y), (x, y), steps=5, head=head)
    assert not torch.equal(before, head.weight)


def _benchmark(root: Path) -> None:
    captions = ["there is blue van cutting into the ego lane. The ego car may move straight ahead. Please need to halt.",
                "there is row of traffic cones in front of the ego car. The ego car may move to the left. "
                "Please with care, navigate around the important object."]
    (root / "rolisp").mkdir(parents=True)
    for k, split in enumerate(("train", "val", "test")):
        anns = [{"id": 0, "image_id": f"/{split}/a.png", "caption": captions[k % 2], "boxes": [0, 0, 1, 1]}]
        (root / "rolisp" / f"{split}.json").write_text(json.dumps({"annotations": anns}))
    lines = [{"image_id": f"/{s}/a.png", "scenario": f"scenario_{s}"} for s in ("train", "val", "test")]
    (root / "synthetic_scenes.jsonl").write_text("\n".join(map(json.dumps, lines)) + "\n")


def test_clip_labels_are_the_scenario_or_the_scored_part_of_the_reference(tmp_path):
    _benchmark(tmp_path)
    assert clip_labels(tmp_path, "scenario")["/val/a.png"] == "scenario_val"
    sugg = clip_labels(tmp_path, "suggestion")
    assert sugg["/train/a.png"] == sugg["/test/a.png"] == "please need to halt."
    assert sugg["/val/a.png"] == caption_part(
        json.loads((tmp_path / "rolisp" / "val.json").read_text())["annotations"][0]["caption"], "suggestion")
    assert clip_labels(tmp_path, "object")["/train/a.png"] == "there is blue van"
    with pytest.raises(ValueError, match="label must be one of"):
        clip_labels(tmp_path, "colour")
    (tmp_path / "synthetic_scenes.jsonl").unlink()
    with pytest.raises(FileNotFoundError, match="synthetic_scenes.jsonl"):
        clip_labels(tmp_path, "scenario")


@pytest.mark.slow
def test_readout_probe_on_a_trained_smoke_run(tmp_path, monkeypatch, capsys):
    data, run = fit_smoke(tmp_path, monkeypatch, steps=2)
    mod = benchmark("readout_probe")
    r = mod.readings(run, "suggestion", steps=10, seed=0, captions=True)
    assert set(r) == {"tokens", "state", "captions", "majority"}
    val = json.loads(next((data / "rolisp").glob("val.json")).read_text())["annotations"]
    counts = {}
    for a in val:
        counts[caption_part(a["caption"], "suggestion")] = counts.get(caption_part(a["caption"], "suggestion"), 0) + 1
    assert r["majority"] == pytest.approx(100 * max(counts.values()) / len(val))
    assert all(0.0 <= r[k] <= 100.0 for k in r)
    # the captions are the run's own: scored against the references one by one
    assert r["captions"] * len(val) / 100 == pytest.approx(round(r["captions"] * len(val) / 100))
    # the command line: one line per run, then the row table
    capsys.readouterr()
    assert mod.main([str(run), "--steps", "10", "--by-row"]) == 0
    out = capsys.readouterr().out
    assert f"{run.name}: tokens" in out and "| row (suggestion, val) | seeds | tokens | state | captions |" in out
    assert f"| {run.name} | 1 | {r['tokens']:.1f} ± 0.0 |" in out       # the same probe, rerun: same numbers


@pytest.mark.slow
def test_load_run_gives_the_trained_weights_and_leaves_no_run_directory_behind(tmp_path, monkeypatch):
    import os

    from hilmd.cli import RUN_DIR_ENV, load_run

    _, run = fit_smoke(tmp_path, monkeypatch, steps=1)
    monkeypatch.delenv(RUN_DIR_ENV, raising=False)
    model, dm = load_run(run)
    saved = torch.load(run / "checkpoints" / "final.ckpt", map_location="cpu", weights_only=True)["state_dict"]
    state = model.state_dict()
    assert saved and all(torch.equal(state[k], v) for k, v in saved.items())
    assert not model.training and dm.text_processor is model.text_processor
    assert RUN_DIR_ENV not in os.environ            # the scratch run directory is not exported to later runs
