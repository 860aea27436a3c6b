"""Kendall's tau-b against hand-computed values, mean ± std, difference rows, tables from a (fake) W&B sweep."""

from __future__ import annotations

import json
import math
import os
from pathlib import Path
from types import SimpleNamespace

import pytest

from hilmd.sweeps.render import build_table, our_value
from hilmd.sweeps.spec import OF_THE_PAPER, load_sweep, make_target, sweep_kinds
from hilmd.sweeps.stats import kendall_tau_b, mean_std

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.parametrize(
    "x, y, expected",
    [
        ([1, 2, 3, 4], [10, 20, 30, 40], 1.0),
        ([1, 2, 3, 4], [4, 3, 2, 1], -1.0),
        # pairs (0,1) c, (0,2) c, (1,2) d: (2 - 1) / 3
        ([1, 2, 3], [1, 3, 2], 1 / 3),
        # 6 pairs, 4 concordant, 2 tied (one in x, one in y): n1 = n2 = 1 -> 4 / sqrt(5 * 5)
        ([1, 2, 2, 3], [1, 2, 3, 3], 0.8),
        # (0,1) tie in x, (0,2) tie in y, (1,2) discordant: -1 / sqrt((3-1)(3-1))
        ([1, 1, 2], [1, 2, 1], -0.5),
        # 55.4 55.6 56.3 56.2 (tab:numberofim B4) vs 1 2 3 4: 5 c, 1 d -> 4/6
        ([55.4, 55.6, 56.3, 56.2], [1, 2, 3, 4], 2 / 3),
    ],
)
def test_kendall_tau_b_by_hand(x, y, expected):
    assert kendall_tau_b(x, y) == pytest.approx(expected)
    assert kendall_tau_b(y, x) == pytest.approx(expected)  # symmetric


def test_kendall_tau_b_undefined_and_errors():
    assert kendall_tau_b([1], [2]) is None
    assert kendall_tau_b([1, 1, 1], [1, 2, 3]) is None  # one side constant
    with pytest.raises(ValueError):
        kendall_tau_b([1, 2], [1])


def _tau_b_by_pairs(x, y):
    """Kendall's tau-b counted pair by pair (the formula; the reference for scipy's)."""
    from collections import Counter

    n = len(x)
    sign = lambda v: (v > 0) - (v < 0)  # noqa: E731
    s = sum(sign(x[i] - x[j]) * sign(y[i] - y[j]) for i in range(n) for j in range(i + 1, n))
    n0 = n * (n - 1) / 2
    ties = lambda v: sum(t * (t - 1) / 2 for t in Counter(v).values())  # noqa: E731
    return s / math.sqrt((n0 - ties(x)) * (n0 - ties(y)))


def test_kendall_tau_b_is_scipys_and_matches_the_pair_count():
    import random

    from scipy.stats import kendalltau

    rng = random.Random(0)
    for _ in range(50):
        n = rng.randint(2, 9)
        x = [rng.choice([50.0, 51.5, 52.0, 53.3]) for _ in range(n)]   # ties on purpose
        y = [rng.randint(0, 4) * 1.0 for _ in range(n)]
        if len(set(x)) < 2 or len(set(y)) < 2:
            assert kendall_tau_b(x, y) is None
            continue
        assert kendall_tau_b(x, y) == pytest.approx(_tau_b_by_pairs(x, y), abs=1e-12)
        assert kendall_tau_b(x, y) == pytest.approx(kendalltau(x, y, variant="b").statistic, abs=1e-12)


def test_kendall_tau_b_float_noise_is_a_constant_column():
    """A column of 0.0 up to 1e-14 of noise has no ordering (not 'disagrees')."""
    paper = [10.0, 20.0, 30.0, 40.0]
    noise = [0.0, 1e-14, -2e-15, 3e-15]
    assert kendall_tau_b(paper, noise) is None
    # noise on top of real values ties the noisy pair instead of ordering it
    assert kendall_tau_b([1.0, 2.0, 3.0], [5.0, 5.0 + 1e-13, 6.0]) == pytest.approx(
        _tau_b_by_pairs([1.0, 2.0, 3.0], [5.0, 5.0, 6.0]))


def test_ordering_verdict_of_a_constant_column():
    sweep = load_sweep(ROOT / "sweeps" / "ablation-adapters.yaml")
    labels = [r.label for r in sweep.rows if r.run][:4]
    results = {lbl: [{"bleu4": 50.0 + i, "miou": [0.0, 1e-14, -1e-15, 2e-15][i]}] for i, lbl in enumerate(labels)}
    table = build_table(sweep, results, "smoke")
    verdicts = {o["key"]: o for o in table["ordering"]}
    assert verdicts["miou"]["tau_b"] is None
    assert verdicts["miou"]["verdict"] == "ours constant (no ordering)"
    assert verdicts["bleu4"]["verdict"] != "ours constant (no ordering)"


def test_mean_std_sample():
    m, s = mean_std([53.0, 53.5])
    assert m == 53.25 and s == pytest.approx(math.sqrt(0.125))
    assert mean_std([4.0]) == (4.0, None)
    assert mean_std([]) == (None, None)


def test_avg_is_derived_as_the_paper_defines_it():
    assert our_value({"bleu4": 50.0, "miou": 60.0}, "avg") == 55.0
    assert our_value({"bleu4": 50.0}, "avg") is None
    assert our_value({"avg": 1.0, "bleu4": 50.0, "miou": 60.0}, "avg") == 1.0
    assert our_value({"miou": float("nan")}, "miou") is None


def test_difference_rows_and_ordering():
    sweep = load_sweep(ROOT / "sweeps" / "versatility.yaml")
    results = {
        "BLIP-2": [{"bleu4": 40.0, "miou": 30.0}],
        "BLIP-2 + SPS": [{"bleu4": 44.0, "miou": 45.0}],
        "Video-LLaMA": [{"bleu4": 47.0, "miou": 28.0}],
        "Video-LLaMA + SPS": [{"bleu4": 48.0, "miou": 46.0}],
    }
    table = build_table(sweep, results, "tiny")
    rows = {r["label"]: r for r in table["rows"]}
    assert rows["BLIP-2 above"]["values"]["miou"]["ours"] == pytest.approx(15.0)
    assert rows["Video-LLaMA above"]["values"]["bleu4"]["ours"] == pytest.approx(1.0)
    assert rows["BLIP-2 above"]["values"]["miou"]["paper"] == 13.5
    tau = {o["key"]: o for o in table["ordering"]}
    # mIoU paper 46.3 59.8 42.8 59.3 vs ours 30 45 28 46: 5 concordant, 1 discordant (the two +SPS rows)
    assert tau["miou"]["n"] == 4 and tau["miou"]["tau_b"] == pytest.approx(4 / 6)


class _FakeApi:
    def __init__(self, runs):
        self._runs = runs
        self.asked = None

    def sweep(self, path):
        self.asked = path
        return SimpleNamespace(runs=self._runs)


def _run(n, seed, b4, miou, state="finished"):
    return SimpleNamespace(
        name=f"run-{n}-{seed}",
        state=state,
        config={
            "model.init_args.vision.st_adapter": False,
            "model.init_args.spatial.num_p_adapters": n,
            "seed_everything": seed,
        },
        summary={"test/bleu4": b4, "test/miou": miou, "train/loss": 1.0, "_step": 10},
    )


def test_table_from_a_wandb_sweep(tmp_path):
    from hilmd.sweeps.cli import main

    api = _FakeApi(
        [
            _run(1, 0, 40.0, 30.0),
            _run(1, 1, 42.0, 32.0),
            _run(3, 0, 45.0, 50.0),
            _run(4, 0, 99.0, 99.0, state="crashed"),
            SimpleNamespace(
                name="nested",
                state="finished",
                config={
                    "model": {
                        "init_args": {"spatial": {"num_p_adapters": 2}, "vision": {"st_adapter": False}}
                    }
                },
                summary={"test/bleu4": 43.0, "test/miou": 40.0},
            ),
        ]
    )
    rc = main(
        [
            "table",
            str(ROOT / "sweeps" / "ablation-adapters.yaml"),
            "--out",
            str(tmp_path),
            "--from-wandb",
            "me/hilmd/abc123",
        ],
        wandb_api=api,
    )
    assert rc == 0 and api.asked == "me/hilmd/abc123"
    md = (tmp_path / "ablation-adapters" / "table.md").read_text()
    assert "| 1 | 55.4 | 41.0 ± 1.4 | 52.6 | 31.0 ± 1.4 |" in md
    assert "| 2 | 55.6 | 43.0 | 57.1 | 40.0 |" in md  # nested config keys are found too
    assert "| 4 | 56.2 | – |" in md  # the crashed run does not count
    assert "source: wandb:me/hilmd/abc123" in md


def test_every_sweep_has_a_make_target():
    """The table targets come from the `kind` of the sweeps/*.paper.yaml files (no hand-kept list):
    a table (of the paper or our own) is in `make help` with its sweep file's description and its
    `table-<name>` runs its sweep; a figure of the paper has its own `figure-<name>` rule; `make
    tables` runs the paper's tables and figures, each once."""
    import re
    import subprocess

    import yaml

    env = {**os.environ, "MAKEFLAGS": ""}

    def make(*args):
        return subprocess.run(["make", *args], cwd=ROOT, env=env, capture_output=True, text=True, check=True).stdout

    listed = make("-s", "--no-print-directory", "help-tables")
    helped = re.sub(r"\x1b\[[0-9;]*m", "", make("-s", "--no-print-directory", "help"))   # colours out
    mk = (ROOT / "mk" / "sweeps.mk").read_text()
    kinds = sweep_kinds(ROOT / "sweeps")
    assert len(kinds) == len(list((ROOT / "sweeps").glob("*.paper.yaml"))) > 16
    for name, kind in kinds.items():
        target = make_target(name, ROOT / "sweeps")
        if kind == "paper-figure":
            assert target == f"figure-{name}" and f"\n{target}: install ## " in mk, target
        else:
            described = yaml.safe_load((ROOT / "sweeps" / f"{name}.yaml").read_text())["description"]
            described = described.removeprefix("HiLM-D ")
            assert target == f"table-{name}"
            assert f"{target}: ## {described} (SCALE=smoke|tiny|paper)\n" in listed, name
            assert re.search(rf"^  {re.escape(target)} +{re.escape(described)} \(SCALE=", helped, re.M), name
        dry = make("-n", target)
        assert f"-m hilmd.sweep run sweeps/{name}.yaml" in dry, dry[-500:]
    assert len(listed.splitlines()) == sum(k != "paper-figure" for k in kinds.values())
    looped = re.search(r"for t in ([^;]*);", make("-n", "tables")).group(1).split()
    assert sorted(looped) == sorted(n for n, k in kinds.items() if k in OF_THE_PAPER)
    for target in ("tables", "tune", "tune-workers"):
        assert f"\n{target}: install ## " in mk, target


def test_a_new_table_is_two_yaml_files(tmp_path):
    """A table added as the docs say (a sweep file and its paper file, nothing else; its description
    need not start with "HiLM-D ") gets its make target, its help line, and is found by the spec."""
    import shutil
    import subprocess

    for rel in ("Makefile", "mk", "sweeps", "pyproject.toml", "constraints.txt", "requirements-nodeps.txt"):
        (shutil.copytree if (ROOT / rel).is_dir() else shutil.copy)(ROOT / rel, tmp_path / rel)
    sweeps = tmp_path / "sweeps"
    sweep = (sweeps / "ablation-alpha.yaml").read_text().replace("name: ablation-alpha", "name: my-table")
    sweep = "\n".join('description: "alpha again, my own table"' if ln.startswith("description:") else ln
                      for ln in sweep.splitlines()) + "\n"
    (sweeps / "my-table.yaml").write_text(sweep)
    paper = (sweeps / "ablation-alpha.paper.yaml").read_text().replace("kind: paper-table", "kind: table")
    (sweeps / "my-table.paper.yaml").write_text(paper)
    env = {**os.environ, "MAKEFLAGS": ""}
    listed = subprocess.run(["make", "-s", "--no-print-directory", "help-tables"], cwd=tmp_path, env=env,
                            capture_output=True, text=True, check=True).stdout
    assert "table-my-table: ## alpha again, my own table (SCALE=smoke|tiny|paper)\n" in listed
    dry = subprocess.run(["make", "-n", "table-my-table"], cwd=tmp_path, env=env, capture_output=True,
                         text=True, check=True).stdout
    assert "-m hilmd.sweep run sweeps/my-table.yaml --scale tiny" in dry
    tables = subprocess.run(["make", "-n", "tables"], cwd=tmp_path, env=env, capture_output=True, text=True,
                            check=True).stdout
    assert "my-table" not in tables   # a table of our own is none of the paper's
    assert sweep_kinds(sweeps)["my-table"] == "table" and make_target("my-table", sweeps) == "table-my-table"
    assert load_sweep(sweeps / "my-table.yaml", root=ROOT).kind == "table"


def test_findings_gap_against_the_spread():
    sweep = load_sweep(ROOT / "sweeps" / "trends.yaml")
    runs = lambda *vals: [{"miou": v, "bleu4": 50.0 + v / 10, "iou_s": 0.1} for v in vals]  # noqa: E731
    results = {"Ours (w/o ST)": runs(10.0, 12.0, 11.0), "w/o HRES": runs(7.0, 8.0, 7.5),
               "HR frame first": runs(10.0, 11.5, 9.0), "w/o alpha": runs(12.0, 13.0, 11.0),
               "LLM numeric boxes": runs(5.0)}
    table = build_table(sweep, results, "tiny")
    got = {(f["claim"], f["metric"]): f for f in table["findings"]}
    hrs = got[("HRS encoder on > off", "miou")]
    # 11 ± 1 against 7.5 ± 0.5: gap 3.5, spread 1
    assert hrs["gap"] == pytest.approx(3.5) and hrs["spread"] == pytest.approx(1.0) and hrs["verdict"] == "shown"
    assert got[("HRS encoder on > off", "iou_s")]["verdict"] == "not shown (no gap)"   # gap 0
    first = got[("HR frame last > first", "miou")]   # 11 ± 1 against 10.17 ± 1.26
    assert first["gap"] == pytest.approx(11 - 30.5 / 3) and first["verdict"] == "the paper's direction, within the spread"
    assert got[("alpha gate on > off", "miou")]["verdict"] == "not shown (reversed)"   # 11 against 12
    assert got[("query-aware detector > boxes written as numbers", "miou")]["verdict"] == "needs 2+ seeds a side"
    assert got[("video with ST-Adapters > image only", "bleu4")]["verdict"] == "not run yet"
    from hilmd.sweeps.render import to_markdown
    md = to_markdown(table)
    assert "| HRS encoder on > off | miou | Ours (w/o ST), w/o HRES | 11.0 ± 1.0 vs 7.5 ± 0.5 | 3.5 | 1.0 | shown |" in md


def test_findings_must_name_rows_of_the_table(tmp_path):
    import shutil

    from hilmd.sweeps.spec import SweepError

    for name in ("trends.yaml", "trends.paper.yaml"):
        shutil.copy(ROOT / "sweeps" / name, tmp_path / name)
    paper = tmp_path / "trends.paper.yaml"
    paper.write_text(paper.read_text().replace('worse: "w/o HRES"', 'worse: "w/o HRS"'))
    with pytest.raises(SweepError, match=r"finding 1 .*\['w/o HRS'\] are not rows"):
        load_sweep(tmp_path / "trends.yaml", root=ROOT)


def _texts(ax) -> list[str]:
    return [t.get_text() for t in ax.texts]


def test_bar_figure_marks_zeros_and_missing_values_and_one_legend_hides_nothing():
    import matplotlib.pyplot as plt

    from hilmd.sweeps.render import make_figure

    sweep = load_sweep(ROOT / "sweeps" / "ablation-adapters.yaml")
    labels = [r.label for r in sweep.rows]
    results = {labels[0]: [{"bleu4": 0.0, "miou": 12.0}], labels[1]: [{"bleu4": 3.0, "miou": 0.004}],  # 0.004: 0.0 shown
               labels[3]: [{"bleu4": 5.0, "miou": 14.0}]}
    table = build_table(sweep, results, "smoke")
    fig = make_figure(table, sweep.paper.get("plot"))
    try:
        b4 = next(ax for ax in fig.axes if ax.get_title() == "B4")
        assert b4.get_xlabel() == "row of the table"
        assert _texts(b4).count("0") == 1 and _texts(b4).count("n/a") == 1   # row 1 is 0, row 3 not run
        assert len(b4.patches) == 4 + 3   # the paper's four bars, ours for the three rows that ran
        miou = next(ax for ax in fig.axes if ax.get_title() == "mIoU")
        assert _texts(miou).count("0") == 1   # 0.004 prints as 0.0 in the table: marked as a zero too
        assert not any(ax.get_legend() for ax in fig.axes)   # no legend over the bars
        assert [t.get_text() for t in fig.legends[0].get_texts()] == ["paper", "this reproduction (smoke scale)"]
    finally:
        plt.close(fig)


def test_resolution_figure_compute_is_ours_from_the_profile_in_the_papers_unit():
    import matplotlib.pyplot as plt

    from hilmd.sweeps.render import make_figure

    sweep = load_sweep(ROOT / "sweeps" / "resolution.yaml")
    assert sweep.paper["plot"]["xlabel"] == "input resolution (side, px)"
    # a profile in FLOPs (2 per multiply-add): ours in G MACs is half of it, over 1e9
    profile = {"counting": "flops", "rows": [{"model": "baseline", "resolution": 224, "flops": 4.0e12},
                                             {"model": "hilmd", "resolution": 1000, "flops": 6.0e12}]}
    table = build_table(sweep, {}, "smoke", profile=profile)
    rows = {r["label"]: r["values"]["flops"] for r in table["rows"]}
    assert rows["Baseline 224^2"] == {"paper": pytest.approx(1569.0), "ours": pytest.approx(2000.0), "std": None}
    assert rows["Ours 1000^2"]["ours"] == pytest.approx(3000.0)
    assert rows["Baseline 400^2"]["ours"] is None   # not in this profile
    macs = build_table(sweep, {}, "smoke", profile={**profile, "counting": "macs"})
    assert next(r for r in macs["rows"] if r["label"] == "Baseline 224^2")["values"]["flops"]["ours"] == \
        pytest.approx(4000.0)
    fig = make_figure(table, sweep.paper.get("plot"))
    try:
        ax = next(a for a in fig.axes if a.get_title() == "compute (G MACs)")
        assert ax.get_ylabel() == "multiply-adds (G MACs)" and ax.get_xlabel() == "input resolution (side, px)"
        legend = [t.get_text() for t in fig.legends[0].get_texts()]
        assert "Baseline: this reproduction (smoke scale)" in legend and "Baseline: paper" in legend
        assert not any("ours ours" in t.lower() or "Ours ours" in t for t in legend)
    finally:
        plt.close(fig)


# -- composed rows (compose: Table joint's "independent" = a caption model and a detection model) ------
def _task_runs():
    """Two seeds of each task model, the detection model's in the other order (paired by seed)."""
    cap = [{"bleu4": 50.0, "cider": 90.0, "miou": 1.0, "iou_s": 0.5, "n_no_box": 7, "_seed": 0, "_wall_time_s": 100.0},
           {"bleu4": 52.0, "cider": 92.0, "miou": 2.0, "iou_s": 0.5, "n_no_box": 7, "_seed": 1, "_wall_time_s": 110.0}]
    det = [{"bleu4": 6.0, "cider": 1.0, "miou": 62.0, "iou_s": 40.0, "n_no_box": 0, "_seed": 1, "_wall_time_s": 20.0},
           {"bleu4": 5.0, "cider": 1.0, "miou": 60.0, "iou_s": 30.0, "n_no_box": 0, "_seed": 0, "_wall_time_s": 10.0}]
    return {"caption task": cap, "detection task": det, "joint": [{"bleu4": 55.0, "miou": 58.0, "_seed": 0}]}


def test_composed_row_takes_captions_from_one_row_and_boxes_from_the_other_seed_by_seed():
    from hilmd.sweeps.render import compose_runs

    sweep = load_sweep(ROOT / "sweeps" / "ablation-joint.yaml")
    runs = _task_runs()
    merged = compose_runs(runs["caption task"], runs["detection task"])
    assert [(m["_seed"], m["bleu4"], m["cider"], m["miou"], m["iou_s"], m["n_no_box"]) for m in merged] == [
        (0, 50.0, 90.0, 60.0, 30.0, 0), (1, 52.0, 92.0, 62.0, 40.0, 0)]
    assert [m["_wall_time_s"] for m in merged] == [110.0, 130.0]   # the two trainings' cost
    table = build_table(sweep, runs, "tiny")
    rows = {r["label"]: r for r in table["rows"]}
    ind = rows["independent"]
    assert ind["values"]["bleu4"]["ours"] == pytest.approx(51.0)   # the caption task's
    assert ind["values"]["miou"]["ours"] == pytest.approx(61.0)    # the detection task's
    assert ind["values"]["avg"]["ours"] == pytest.approx((51.0 + 61.0) / 2)   # their mean, per seed
    assert ind["values"]["avg"]["std"] == pytest.approx(math.sqrt(2))   # seeds' avg 55, 57
    assert ind["seeds"] == 2 and ind["status"] == "composed: captions from caption task, boxes from detection task (2 seeds)"
    assert ind["values"]["bleu4"]["paper"] == 54.3
    # the task rows have no paper values: the ordering is over independent and joint
    assert all(o["n"] == 2 for o in table["ordering"])
    assert {o["key"]: o["verdict"] for o in table["ordering"]}["miou"] == "disagrees"   # 61 > 58, paper 52.5 < 60.5
    # each task row shows its own task only: no mIoU of the caption model's untrained head, no B4 of
    # the detection model's captions, so no AVG for either
    cap, det = rows["caption task"]["values"], rows["detection task"]["values"]
    assert cap["bleu4"]["ours"] == pytest.approx(51.0) and cap["miou"]["ours"] is None and cap["avg"]["ours"] is None
    assert det["miou"]["ours"] == pytest.approx(61.0) and det["bleu4"]["ours"] is None and det["avg"]["ours"] is None


def test_composed_row_without_seeds_pairs_by_position_and_leaves_unpaired_seeds_out():
    from hilmd.sweeps.render import compose_runs

    assert compose_runs([{"bleu4": 1.0}, {"bleu4": 2.0}], [{"miou": 3.0}]) == [{"bleu4": 1.0, "miou": 3.0}]
    assert compose_runs([{"bleu4": 1.0, "_seed": 0}], [{"miou": 3.0, "_seed": 1}]) == []


def test_composed_row_in_the_markdown_csv_figure_and_report(tmp_path):
    from hilmd.sweeps.render import render
    from hilmd.sweeps.report import sweep_section

    sweep = load_sweep(ROOT / "sweeps" / "ablation-joint.yaml")
    out = tmp_path / "results" / "ablation-joint"
    render(sweep, _task_runs(), "tiny", out)
    md = (out / "table.md").read_text()
    assert ("| independent | 54.3 | 51.0 ± 1.4 | 52.5 | 61.0 ± 1.4 | 53.4 | 56.0 ± 1.4 | 2 | composed: captions "
            "from caption task, boxes from detection task (2 seeds) |") in md
    assert "| caption task | – | 51.0 ± 1.4 | – | – | – | – | 2 |" in md   # its own task only
    csv_line = next(ln for ln in (out / "table.csv").read_text().splitlines() if ln.startswith(",independent,"))
    assert ",54.3,51.0,1.4142,52.5,61.0,1.4142,53.4,56.0,1.4142" in csv_line
    assert (out / "table.png").stat().st_size > 1000 and not (out / "table.png.error.txt").exists()
    (out / "sweep.json").write_text('{"sweep": "ablation-joint", "scale": "tiny", "seeds": [0, 1]}')
    assert "| independent | 54.3 | 51.0 ± 1.4 |" in sweep_section("ablation-joint", tmp_path / "results", tmp_path / "docs")


def test_composed_row_from_a_wandb_sweep(tmp_path):
    from hilmd.sweeps.cli import main

    def run(mode, seed, b4, miou):
        return SimpleNamespace(name=f"{mode}-{seed}", state="finished",
                               config={"model.init_args.vision.st_adapter": False,
                                       "model.init_args.loss.mode": mode, "seed_everything": seed},
                               summary={"test/bleu4": b4, "test/miou": miou})

    api = _FakeApi([run("caption_only", 0, 50.0, 1.0), run("detection_only", 0, 5.0, 60.0),
                    run("caption_only", 1, 52.0, 2.0), run("detection_only", 1, 6.0, 62.0),
                    run("joint", 0, 55.0, 58.0)])
    assert main(["table", str(ROOT / "sweeps" / "ablation-joint.yaml"), "--out", str(tmp_path),
                 "--from-wandb", "me/hilmd/joint"], wandb_api=api) == 0
    md = (tmp_path / "ablation-joint" / "table.md").read_text()
    assert "| independent | 54.3 | 51.0 ± 1.4 | 52.5 | 61.0 ± 1.4 | 53.4 | 56.0 ± 1.4 | 2 | composed:" in md
    assert "| joint | 56.3 | 55.0 | 60.5 | 58.0 | 58.4 | 56.5 | 1 |" in md


@pytest.mark.parametrize("edit, expect", [
    (("boxes: detection task", "boxes: detection tsk"), r"compose boxes: 'detection tsk' is not a row of the table"),
    (("captions: caption task", "captions: independent"), r"compose captions: row 'independent' is not run"),
    (("compose: {captions: caption task, boxes: detection task}",
      "compose: {captions: caption task, boxes: detection task}\n    cell: {model.init_args.loss.mode: joint}"),
     r"a compose row is not run itself: it has no cell"),
    (("boxes: detection task}", "detection: detection task}"), r"compose must be a mapping with exactly"),
    (("boxes: detection task}", "boxes: caption task}"), r"compose names one row for both captions and boxes"),
])
def test_compose_rows_must_name_run_rows_of_the_table(tmp_path, edit, expect):
    import re as _re
    import shutil

    from hilmd.sweeps.spec import SweepError

    for name in ("ablation-joint.yaml", "ablation-joint.paper.yaml"):
        shutil.copy(ROOT / "sweeps" / name, tmp_path / name)
    paper = tmp_path / "ablation-joint.paper.yaml"
    text = paper.read_text()
    assert edit[0] in text
    paper.write_text(text.replace(edit[0], edit[1]))
    with pytest.raises(SweepError, match=_re.escape(f"{paper}: row 'independent': ") + expect):
        load_sweep(tmp_path / "ablation-joint.yaml", root=ROOT)


# -- the ordering against the seed spread (issue 27) ----------------------------------------------------
def _adapters(miou, bleu4=(50.0, 51.0, 52.0, 53.0), seeds=1, machine=None):
    """ablation-adapters' four rows: one run per seed, seed k adding k * 0.1 (a small spread)."""
    runs = {}
    for i, lbl in enumerate(["1", "2", "3", "4"]):
        runs[lbl] = [{"bleu4": bleu4[i] + 0.1 * k, "miou": miou[i] + (0.1 * k if seeds > 1 else 0), "_seed": k,
                      **({"_machine": machine} if machine else {})} for k in range(seeds)]
    return runs


def test_pairs_against_spread_by_hand():
    from hilmd.sweeps.stats import pairs_against_spread

    # the main job's mIoU on the AVX-512 machine (issue 27) against the paper's, spread 1.35:
    # (1,2) 1.2 inside; (3,4) concordant; the other four discordant -> the sign of tau is settled
    got = pairs_against_spread([52.6, 57.1, 60.5, 60.4], [11.3, 10.1, 8.2, 6.3], [1.35] * 4)
    assert (got["concordant"], got["discordant"], got["inside"], got["settled"]) == (1, 4, 1, "disagrees")
    # the recorded table's mIoU: one concordant, one discordant pair apart, four inside -> not settled
    got = pairs_against_spread([52.6, 57.1, 60.5, 60.4], [10.3, 8.7, 10.0, 10.4], [1.35] * 4)
    assert (got["concordant"], got["discordant"], got["inside"], got["settled"]) == (1, 1, 4, None)
    # per-row spreads: a pair takes the larger of its two; a pair tied in the paper is not counted
    got = pairs_against_spread([1, 2, 2], [0.0, 1.0, 3.0], [0.5, 2.5, 0.1])
    assert got == {"pairs": 2, "apart": 1, "concordant": 1, "discordant": 0, "inside": 1, "settled": None}
    with pytest.raises(ValueError):
        pairs_against_spread([1, 2], [1, 2], [1.0])


def test_one_seed_table_reads_within_the_seed_spread_of_trends():
    """One seed: the spread is the one trends measured at the scale (recorded when results/trends is
    absent), named as such; tau = 0 inside it reads "within the seed spread", a settled tau keeps its word."""
    from hilmd.sweeps.render import RECORDED_SPREAD, to_markdown

    sweep = load_sweep(ROOT / "sweeps" / "ablation-adapters.yaml")
    table = build_table(sweep, _adapters([10.3, 8.7, 10.0, 10.4]), "tiny")
    o = {x["key"]: x for x in table["ordering"]}
    assert o["miou"]["tau_b"] == pytest.approx(0.0) and o["miou"]["verdict"] == "within the seed spread"
    assert o["miou"]["spread"] == RECORDED_SPREAD["tiny"]["values"]["miou"] and o["miou"]["spread_kind"] == "recorded"
    assert (o["miou"]["apart"], o["miou"]["pairs"]) == (3, 6)   # 1.6, 1.3, 1.7 apart of 1.12
    # B4 50 51 52 53 against the paper's 55.4 55.6 56.3 56.2: every pair 1+ apart > 0.47 -> tau's own verdict
    assert o["bleu4"]["verdict"] == "mostly agrees" and o["bleu4"]["inside"] == 0
    # AVG (the mean of B4 and mIoU): at most the mean of their spreads, (0.47 + 1.12) / 2
    assert o["avg"]["spread"] == pytest.approx(0.795) and "an upper bound" in o["avg"]["spread_source"]
    assert o["avg"]["spread_from"] == RECORDED_SPREAD["tiny"]["source"]
    md = to_markdown(table)
    assert "| mIoU | 4 | +0.00 | 1.12¹ | 3 of 6 | within the seed spread |" in md
    assert "| AVG | 4 |" in md and "0.80²" in md
    # the AVG line names its basis by its mark instead of repeating it
    assert md.count(RECORDED_SPREAD["tiny"]["source"]) == 1
    assert "²for avg, the mean of bleu4 and miou's (an upper bound of its own), from ¹" in md
    assert "as recorded in docs/results.md" in md
    no_cider = build_table(load_sweep(ROOT / "sweeps" / "trends.yaml"), {}, "tiny", spread={"values": {"miou": 1.0}})
    assert all(o["spread_kind"] is None for o in no_cider["ordering"])   # no rows: nothing judged
    far = build_table(sweep, _adapters([11.3, 10.1, 8.2, 6.3]), "tiny")
    assert {x["key"]: x["verdict"] for x in far["ordering"]}["miou"] == "disagrees"
    # smoke has no recorded spread: nothing is judged
    smoke = build_table(sweep, _adapters([10.3, 8.7, 10.0, 10.4]), "smoke")
    assert {x["key"]: x["verdict"] for x in smoke["ordering"]}["miou"] == "no agreement"
    assert "| mIoU | 4 | +0.00 | unknown | – | no agreement |" in to_markdown(smoke)


def test_seeded_table_uses_its_own_seeds():
    sweep = load_sweep(ROOT / "sweeps" / "ablation-adapters.yaml")
    # seeds' std ~0.07 per row: 10.3 8.7 10.0 10.4 are all apart -> tau 0 is "no agreement", not the spread's
    table = build_table(sweep, _adapters([10.3, 8.7, 10.0, 10.4], seeds=2), "tiny")
    o = {x["key"]: x for x in table["ordering"]}
    assert o["miou"]["spread_kind"] == "seeds" and o["miou"]["spread"] == pytest.approx(math.sqrt(0.005))
    assert o["miou"]["inside"] == 0 and o["miou"]["verdict"] == "no agreement"


def test_reference_spread_from_the_trends_records(tmp_path):
    """results/trends' finished cells (the current grid's): per metric, the median of the rows' stds."""
    from hilmd.sweeps.render import RECORDED_SPREAD, reference_spread

    trends = load_sweep(ROOT / "sweeps" / "trends.yaml")
    assert reference_spread(tmp_path, "tiny", ROOT) == RECORDED_SPREAD["tiny"]   # nothing there: the recorded one
    for cell in trends.cells("tiny", [0, 1]):
        d = tmp_path / "trends" / cell.dirname
        d.mkdir(parents=True)
        row = [c.label for c in trends.cells("tiny", [0])].index(cell.label)
        miou = 10.0 + (row + 1) * (0.5 if cell.seed else -0.5)   # row r: 10 -/+ (r+1)/2, std (r+1)/sqrt(2)
        (d / "cell.json").write_text(json.dumps({"status": "done", "scale": "tiny", "key": cell.key, "seed": cell.seed,
                                                 "label": cell.label, "metrics": {"miou": miou, "bleu4": 50.0}}))
        (d / "test_metrics.json").write_text("{}")
    got = reference_spread(tmp_path, "tiny", ROOT)
    rows = len(trends.cells("tiny", [0]))
    assert got["kind"] == "trends" and str(tmp_path / "trends") in got["source"] and f"{rows} rows" in got["source"]
    import statistics

    assert got["values"]["miou"] == pytest.approx(statistics.median([(r + 1) / math.sqrt(2) for r in range(rows)]))
    assert got["values"]["bleu4"] == 0.0
    assert reference_spread(tmp_path, "smoke", ROOT) is None   # another scale's cells are not it


def test_the_header_names_the_machine_class():
    from hilmd.machine import PINNED_CLASS
    from hilmd.sweeps.render import to_markdown

    sweep = load_sweep(ROOT / "sweeps" / "ablation-adapters.yaml")
    md = to_markdown(build_table(sweep, _adapters([1, 2, 3, 4], machine=PINNED_CLASS), "tiny"))
    assert f"Machine: {PINNED_CLASS}\n" in md
    runs = _adapters([1, 2, 3, 4], machine=PINNED_CLASS)
    runs["4"][0]["_machine"] = "AMD EPYC (x86_64), AVX512 kernels, 2 threads, not pinned"
    assert "Machine: mixed: " in to_markdown(build_table(sweep, runs, "tiny"))
    assert "Machine: not recorded" in to_markdown(build_table(sweep, _adapters([1, 2, 3, 4]), "tiny"))
