"""At least one cell of every sweep file runs fit, then test, at smoke scale.

In-process through ``hilmd.cli.build_cli`` (the very arguments the runner would pass to a child
process), so that the 18 runs share one interpreter start: process start-up is the cost to watch.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from hilmd.sweeps.spec import load_sweep, sweep_files

ROOT = Path(__file__).resolve().parents[1]
SWEEPS = sweep_files(ROOT / "sweeps")


def _first_runnable_cell(sweep):
    cells = sweep.cells("smoke", [0])
    assert cells, f"{sweep.name}: no cell at smoke scale"
    # the paper's own row (HiLM-D) when the sweep has one, so that the full model runs everywhere
    for c in cells:
        if "ours" in c.label.lower() or "hilm" in c.label.lower():
            return c
    return cells[0]


@pytest.mark.slow
@pytest.mark.parametrize("path", SWEEPS, ids=[p.stem for p in SWEEPS])
def test_one_cell_of_every_sweep_fits_then_tests_at_smoke_scale(path, tmp_path, smoke_data, monkeypatch):
    from hilmd.cli import build_cli

    monkeypatch.chdir(ROOT)  # the sweep files' paths are relative to the repository root
    sweep = load_sweep(path)
    cell = _first_runnable_cell(sweep)
    run_dir = tmp_path / "run"
    args = cell.cli_args(sweep.scale_config("smoke"))
    # smoke data and artifacts go to the test's folder, not the checkout's data/
    args += [f"--run_dir={run_dir}", "--wandb.mode=disabled"]
    args += _data_dirs(args, smoke_data)
    build_cli(args)
    metrics = json.loads((run_dir / "test_metrics.json").read_text())
    assert metrics["n"] > 0
    assert (run_dir / "config.yaml").is_file() and (run_dir / "run_info.json").is_file()
    for key in ("bleu4",):
        assert key in metrics, (sweep.name, sorted(metrics))


@pytest.fixture(scope="module")
def smoke_data(tmp_path_factory) -> Path:
    """One folder for the smoke data of all cells (generated once, shared under a file lock)."""
    return tmp_path_factory.mktemp("smoke_data")


def _data_dirs(args: list[str], tmp_path: Path) -> list[str]:
    """Point the smoke overlays' data folders into tmp_path (they default to the checkout's data/)."""
    import yaml

    paths: dict[str, str] = {}
    overlays = [args[i + 1] for i, a in enumerate(args[:-1]) if a == "--config" and "configs/scale/" in args[i + 1]]
    for o in overlays:
        data = (yaml.safe_load((ROOT / o).read_text()) or {}).get("data") or {}
        if "class_path" in data:  # a later overlay that switches the DataModule starts afresh
            paths = {}
        init = data.get("init_args") or {}
        for key in ("drama_root", "data_file"):
            if init.get(key):
                paths[key] = str(tmp_path / "data" / Path(init[key]).relative_to("data"))
    return [f"--data.init_args.{k}={v}" for k, v in paths.items()]
