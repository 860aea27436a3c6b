"""Every sweep file: a valid W&B sweep config, its rows and the paper's numbers, its config keys."""

from __future__ import annotations

import copy
import re
from pathlib import Path

import pytest
import yaml
from conftest import shared_path

from hilmd.sweeps.spec import (
    KINDS,
    OF_THE_PAPER,
    ROW_PARAM,
    SweepError,
    is_row_file,
    load_row_file,
    load_sweep,
    paper_file,
    structural_violations,
    sweep_files,
    sweep_kinds,
    wandb_violations,
)

ROOT = Path(__file__).resolve().parents[1]
SWEEPS = sweep_files(ROOT / "sweeps")
IDS = [p.stem for p in SWEEPS]
PAPER = shared_path("paper", "000_f528695d2cb81440.txt")

KINDS_OF = sweep_kinds(ROOT / "sweeps")  # each table marks itself: `kind:` in its paper file
# the paper's tables and figures (a table of the project's own, e.g. trends, has no LaTeX to check)
PAPER_SWEEPS = [p for p in SWEEPS if KINDS_OF.get(p.stem) in OF_THE_PAPER]


def _raw(path: Path) -> dict:
    return yaml.safe_load(path.read_text())


def test_every_sweep_file_is_a_table_marked_with_its_kind():
    """Each sweep file has a paper file whose ``kind`` says what it shows, and a description (what
    `make help` prints beside its target)."""
    assert set(KINDS_OF) == {p.stem for p in SWEEPS} and set(KINDS_OF.values()) <= set(KINDS)
    assert sum(k == "paper-table" for k in KINDS_OF.values()) >= 16 and "paper-figure" in KINDS_OF.values()
    for p in SWEEPS:
        assert isinstance(_raw(p).get("description"), str) and _raw(p)["description"].strip(), p.name


@pytest.mark.parametrize("kind", [None, "paper_table", "figure"])
def test_a_paper_file_without_a_known_kind_is_refused_naming_it(tmp_path, kind):
    for name in ("ablation-alpha.yaml", "ablation-alpha.paper.yaml"):
        (tmp_path / name).write_text((ROOT / "sweeps" / name).read_text())
    paper = tmp_path / "ablation-alpha.paper.yaml"
    body = paper.read_text().replace("kind: paper-table\n", "" if kind is None else f"kind: {kind}\n")
    assert body != paper.read_text()
    paper.write_text(body)
    with pytest.raises(SweepError, match=rf"ablation-alpha.paper.yaml: kind must be one of paper-table, "
                                         rf"paper-figure, table .*got {kind!r}"):
        load_sweep(tmp_path / "ablation-alpha.yaml", root=ROOT)
    with pytest.raises(SweepError, match="ablation-alpha.paper.yaml: kind must be"):
        sweep_kinds(tmp_path)


@pytest.mark.shared
def test_every_table_of_the_papers_experiments_has_a_paper_file():
    """The paper's tables (the `tab:` labels of its Experiments section) against the paper files of
    kind paper-table, both ways."""
    if not PAPER.is_file():
        pytest.skip(f"{PAPER} not present")
    text = PAPER.read_text()
    section = text[text.index("\\section{Experiments}"): text.index("\\section{Conclusion")]
    printed = set(re.findall(r"\\label\{(tab:[^}]+)\}", section))
    ours = {load_sweep(p).paper["table"] for p in SWEEPS if KINDS_OF[p.stem] == "paper-table"}
    assert len(printed) >= 16 and printed == ours


@pytest.mark.parametrize("path", SWEEPS, ids=IDS)
def test_sweep_file_is_a_wandb_grid_sweep(path):
    cfg = _raw(path)
    assert structural_violations(cfg) == []
    assert cfg["name"] == path.stem
    for name in cfg["parameters"]:
        assert name == ROW_PARAM or name.startswith(("model.init_args.", "data.init_args.", "trainer.")), name


@pytest.mark.parametrize("path", SWEEPS, ids=IDS)
def test_sweep_file_passes_wandbs_own_validation(path):
    violations = wandb_violations(_raw(path))
    if violations is None:
        pytest.skip(
            "wandb's sweep-config validation needs the wandb[sweeps] extra (packages `sweeps`, `jsonschema`), not installed"
        )
    assert violations == []


@pytest.mark.parametrize(
    "mutate, expect",
    [
        (lambda c: c.update(paper={"rows": []}), "additional top-level"),
        (lambda c: c.update(method="random"), "method must be grid"),
        (lambda c: c.pop("parameters"), "'parameters' is a required property"),
        (lambda c: c["parameters"].update({"bad key!": {"values": [1]}}), "does not match"),
        (lambda c: c["parameters"].update({"model.init_args.x": {"values": []}}), "non-empty list"),
        (
            lambda c: c["parameters"].update({"model.init_args.x": {"min": 0, "max": 1}}),
            "exactly 'value' or 'values'",
        ),
        (lambda c: c.update(command=c["command"][:-1]), "${args}"),
        (lambda c: c.update(metric={"goal": "maximize"}), "metric must be"),
    ],
)
def test_structural_validation_rejects_broken_configs(mutate, expect):
    cfg = copy.deepcopy(_raw(ROOT / "sweeps" / "ablation-adapters.yaml"))
    mutate(cfg)
    problems = structural_violations(cfg)
    assert any(expect in p for p in problems), problems


@pytest.mark.parametrize("path", SWEEPS, ids=IDS)
def test_rows_and_grid_match_one_to_one(path):
    sweep = load_sweep(path)
    assert paper_file(path).is_file()
    labels = [r.label for r in sweep.rows]
    assert len(labels) == len(set(labels)), "duplicate row labels"
    grid = sweep.grid()
    hit = {r.label: 0 for r in sweep.rows}
    for point in grid:
        row = sweep.row_for(point)  # raises when a point matches several rows
        assert row is not None, f"grid point {point} is no row of the paper"
        hit[row.label] += 1
    for r in sweep.rows:
        if r.run:
            assert hit[r.label] == 1, f"row {r.label!r} matches {hit[r.label]} grid points"
        else:
            assert hit[r.label] == 0 and r.cell is None
        if r.delta:
            assert all(lbl in labels for lbl in r.delta)
        if r.compose:   # two run rows' metrics, merged (load_sweep refuses anything else)
            assert not r.run and r.cell is None
            assert all(hit[r.compose[part]] == 1 for part in ("captions", "boxes"))
    cols = [c["key"] for c in sweep.columns]
    assert cols and len(cols) == len(set(cols))
    for r in sweep.rows:
        assert set(r.paper) - {"oom"} <= set(cols), f"{r.label}: paper values outside the columns"


def _documented_keys() -> set[str]:
    """Config keys named in docs/architecture.md's tables (model.init_args.* and data.init_args.*)."""
    text = (ROOT / "docs" / "architecture.md").read_text()
    keys: set[str] = set()
    section = None
    for line in text.splitlines():
        if "under `model.init_args.`" in line:
            section = "model.init_args."
        elif "under `data.init_args.`" in line:
            section = "data.init_args."
        elif section and line.startswith("|") and "---" not in line:
            first = line.split("|")[1]
            keys.update(section + k for k in re.findall(r"`([a-z_.]+)`", first))
        elif section and not line.strip():
            section = None if keys else section
    return keys


@pytest.mark.parametrize("path", SWEEPS, ids=IDS)
def test_every_override_key_is_a_documented_axis(path):
    documented = _documented_keys()
    assert "model.init_args.spatial.num_p_adapters" in documented and "data.init_args.hr_frame" in documented
    sweep = load_sweep(path)
    for cell in sweep.cells("paper", [0]):
        for key in cell.overrides:
            assert key in documented, f"{path.name}: {key} is not in docs/architecture.md"


@pytest.mark.parametrize("path", SWEEPS, ids=IDS)
def test_row_files_are_flat_dotted_and_exist(path):
    for value in _raw(path)["parameters"].get(ROW_PARAM, {}).get("values", []):
        if is_row_file(value):
            data = load_row_file(ROOT / value)
            assert data, f"{value} is empty"
        else:
            assert value.startswith("configs/base/"), value


@pytest.mark.parametrize("path", SWEEPS, ids=IDS)
def test_referenced_configs_exist(path):
    sweep = load_sweep(path)
    files = set(sweep.base_configs) | {"configs/hilmd.yaml"} | {f"configs/scale/{s}.yaml" for s in ("smoke", "tiny", "paper")}
    files |= {v for v in _raw(path)["parameters"].get(ROW_PARAM, {}).get("values", [])}
    missing = sorted(f for f in files if not (ROOT / f).is_file())
    assert not missing, f"missing config files: {missing}"


@pytest.mark.parametrize("path", SWEEPS, ids=IDS)
def test_paper_numbers_are_self_consistent(path):
    """AVG = (B4 + mIoU) / 2 and printed differences = row A - row B, except at the known misprints."""
    sweep = load_sweep(path)
    by_label = {r.label: r for r in sweep.rows}
    for r in sweep.rows:
        p = r.paper
        if r.delta:
            a, b = (by_label[lbl].paper for lbl in r.delta)
            for k, v in p.items():
                assert v == pytest.approx(a[k] - b[k], abs=0.051), (r.label, k)
        elif {"avg", "bleu4", "miou"} <= set(p):
            consistent = abs(p["avg"] - (p["bleu4"] + p["miou"]) / 2) <= 0.051
            marked = "avg" in r.inconsistent
            assert consistent != marked, (
                f"{r.label}: AVG {p['avg']} vs B4/mIoU {p['bleu4']}/{p['miou']} (marked inconsistent: {marked})"
            )


def _latex_block(text: str, label: str) -> str:
    """The LaTeX of the table (or figure) holding ``\\label{label}``."""
    i = text.index(f"\\label{{{label}}}")
    start = max(text.rfind("\\begin{table", 0, i), text.rfind("\\begin{figure", 0, i))
    return text[start:i]


@pytest.mark.shared
@pytest.mark.parametrize("path", PAPER_SWEEPS, ids=[p.stem for p in PAPER_SWEEPS])
def test_paper_numbers_match_the_papers_source(path):
    if not PAPER.is_file():
        pytest.skip(f"{PAPER} not present")
    text = PAPER.read_text()
    sweep = load_sweep(path)
    label = sweep.paper["table"]
    block = _latex_block(text, label)
    if label == "fig:compare":  # a figure: its numbers are in the text
        start = text.index("Performance comparison of the baseline and ours across different resolution")
        block = text[start : start + 3000]
    # a column shown in another unit than the paper's (paper_scale) keeps the paper's own decimals
    decimals = {c["key"]: int(c.get("paper_decimals", c.get("decimals", 1))) for c in sweep.columns}
    checked = 0
    for r in sweep.rows:
        for key, value in r.paper.items():
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                continue
            printed = f"{value:.{decimals[key]}f}"
            assert re.search(rf"(?<![\d.]){re.escape(printed)}(?![\d])", block), (
                f"{label} {r.label} {key}: {printed} not in the paper's table"
            )
            checked += 1
    assert checked > 0


@pytest.mark.parametrize("path", SWEEPS, ids=IDS)
def test_rendered_table_holds_the_papers_columns_and_numbers(path, tmp_path):
    from hilmd.sweeps.render import render

    sweep = load_sweep(path)
    table = render(sweep, {}, "tiny", tmp_path)
    md = (tmp_path / "table.md").read_text()
    csv_text = (tmp_path / "table.csv").read_text()
    assert (tmp_path / "table.png").stat().st_size > 1000
    paper_column = sweep.paper.get("paper_column", True)   # false: not a table of the paper (modern-bases)
    for c in sweep.columns:
        header = c.get("header", c["key"])
        if paper_column:
            assert f"{header} paper" in md and f"{c['key']}_paper" in csv_text.splitlines()[0]
        else:
            head_row = next(ln for ln in md.splitlines() if ln.startswith("| "))   # the table's header row
            assert f"{header} paper" not in md and f" {header} |" in head_row
    if not paper_column:
        assert "no paper column" in md and "Ordering of the rows" not in md
    lines = {
        row["label"]: next(ln for ln in md.splitlines() if ln.startswith("| ") and f" {row['label']} |" in ln)
        for row in table["rows"]
    }
    for r in sweep.rows:
        for key, value in r.paper.items():
            if key == "oom":
                continue
            col = next(c for c in sweep.columns if c["key"] == key)
            d = int(col.get("decimals", 1))
            value = value * col.get("paper_scale", 1) if isinstance(value, (int, float)) else value  # column's unit
            shown = f"{value:.{d}f}" if isinstance(value, (int, float)) else str(value)
            assert f" {shown} |" in lines[r.label], (r.label, key, shown)
        if r.compose:
            assert "composed: captions from" in lines[r.label]
        elif not r.run and not r.delta:
            assert "not run" in lines[r.label]


@pytest.fixture(scope="module")
def cli_parser():
    """The real LightningCLI parser of ``hilmd.cli`` (built once; nothing is instantiated). An import
    error of hilmd.model / hilmd.data / hilmd.cli fails every test that uses it (it used to skip them)."""
    import hilmd.data  # noqa: F401
    import hilmd.model  # noqa: F401
    from hilmd.cli import HiLMDCLI

    class _Stop(Exception):
        pass

    holder = {}

    class _Capture(HiLMDCLI):
        def parse_arguments(self, parser, args):
            holder["parser"] = parser
            raise _Stop

    with pytest.raises(_Stop):
        _Capture(args=["fit"], run=True)
    return holder["parser"]


@pytest.mark.parametrize("path", SWEEPS, ids=IDS)
def test_every_cell_resolves_against_the_config_schema(path, cli_parser, tmp_path, monkeypatch):
    """Each cell's arguments parse with the real LightningCLI parser at smoke scale: every key exists
    in the model / data / trainer schema and every value has its type. (Building each cell's model
    and running one cell per file for a few steps is the lead's end-to-end check.)"""
    import contextlib
    import io

    monkeypatch.setenv("WANDB_MODE", "disabled")
    monkeypatch.chdir(ROOT)
    sweep = load_sweep(path)
    for cell in sweep.cells("smoke", [0]):
        args = cell.cli_args("configs/scale/smoke.yaml") + [
            f"--run_dir={tmp_path / cell.dirname}",
            "--seed_everything=0",
        ]
        err = io.StringIO()
        try:
            with contextlib.redirect_stderr(err):
                cfg = cli_parser.parse_args(args)
        except SystemExit:
            tail = "\n".join(err.getvalue().strip().splitlines()[-3:])
            pytest.fail(f"{path.name} {cell.label}: {tail}\nargs: {args}")
        for key, value in cell.overrides.items():
            got = cfg["fit"]
            for part in key.split("."):
                got = got[part]
            assert got == value or str(got) == str(value), (path.name, cell.label, key, got, value)


@pytest.mark.parametrize("name", ["shikra-rd", "open-loop"])
def test_cells_keep_their_sweeps_data_module(name, cli_parser, monkeypatch):
    monkeypatch.chdir(ROOT)
    sweep = load_sweep(ROOT / "sweeps" / f"{name}.yaml")
    wanted = next(
        yaml.safe_load((ROOT / c).read_text())["data"]["class_path"]
        for c in sweep.base_configs
        if c.startswith("configs/data/")
    )
    for scale in ("smoke", "tiny"):
        cell = sweep.cells(scale, [0])[0]
        cfg = cli_parser.parse_args(cell.cli_args(sweep.scale_config(scale)))
        assert cfg["fit"]["data"]["class_path"] == wanted, (scale, cfg["fit"]["data"]["class_path"])


def _resolved(parser, args: list[str]) -> dict:
    """The config a command line resolves to, without the record of which files composed it."""
    cfg = parser.parse_args(args).as_dict()["fit"]
    for key in ("config", "__path__", "run_dir"):
        cfg.pop(key, None)
    return _none_strings_as_null(cfg)


def _none_strings_as_null(x):
    """jsonargparse reads ``--key=null`` for a ``str | None`` setting as the string "None" (a config
    file's ``null`` as None); HiLMD takes both as null (``hilmd.model.hilmd._as``)."""
    if isinstance(x, dict):
        return {k: _none_strings_as_null(v) for k, v in x.items()}
    if isinstance(x, list):
        return [_none_strings_as_null(v) for v in x]
    return None if x == "None" else x


@pytest.mark.parametrize("path", SWEEPS, ids=IDS)
def test_local_cells_compose_as_the_wandb_agent_does(path, cli_parser, monkeypatch):
    """One composition order: each cell's local command resolves to the config that the W&B agent's
    command (the sweep's ``command``, ``${args}`` = the grid point) resolves to, at every scale
    (the agent's grid point given the scale's values, as a sweep file at that scale would list)."""
    monkeypatch.chdir(ROOT)
    sweep = load_sweep(path)
    for scale in ("tiny", "paper"):   # smoke differs from tiny in sizes only, not in what it sets
        if scale == "paper" and sweep.scale_suffix:
            continue   # the paper overlays of other data families point at data that is not here
        for params in sweep.grid():
            label = (sweep.row_for(params).label if sweep.row_for(params) else "?")
            cell = sweep.make_cell(params, label, scale, 0)
            if any(is_row_file(str(v)) for k, v in params.items() if k == ROW_PARAM) and \
                    cell.overrides != sweep.make_cell(params, label, "paper", 0).overrides:
                continue   # the scale's value map rewrote a row file's key: the agent has no such map
            agent = sweep.agent_args(sweep.scale_values(params, scale), scale)
            local = cell.cli_args(sweep.scale_config(scale))
            assert _resolved(cli_parser, local) == _resolved(cli_parser, agent), (path.name, scale, label)


def test_a_base_wins_over_the_tiny_scale_and_the_scale_still_shrinks_it(cli_parser, monkeypatch):
    """The BLIP-2 / InstructBLIP rows at the tiny scale keep their Q-Former (the tiny overlay's
    linear projection used to win: BLIP-2 silently became a linear projection, and InstructBLIP an
    error), while the tiny overlay still sets the sizes the base leaves open."""
    monkeypatch.chdir(ROOT)
    sweep = load_sweep(ROOT / "sweeps" / "sota.yaml")
    for base, aware in (("configs/base/blip2.yaml", False), ("configs/base/instructblip.yaml", True)):
        cell = sweep.make_cell({"config": base}, base, "tiny", 0)
        args = cell.cli_args(sweep.scale_config("tiny"))
        assert args.index(base) > args.index("configs/scale/tiny.yaml")
        m = _resolved(cli_parser, args)["model"]["init_args"]
        assert m["projection"]["type"] == "qformer" and m["projection"]["instruction_aware"] is aware
        assert m["vision"]["pretrained"] == "artifacts/tiny-v3/clip_vision"   # the scale's, not the paper's
        assert m["spatial"]["enabled"] is False
