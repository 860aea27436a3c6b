"""Golden curve: the smoke configuration's training loss, step by step, on a fixed seed.

Any change to the model, the data pipeline, the tokenizer, the initialisation or the optimizer that
moves these numbers shows up here. The band is +-0.1 % (relative): float reductions may differ across
CPUs in the last bits; a real regression moves the loss by far more. The tiny scale needs stage 0's
artifacts (minutes), so CI checks the smoke scale, which runs the same code path with random tiny
weights. If a change is intended, rerun and update GOLDEN, saying why in the commit message.
"""

from __future__ import annotations

import csv
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
# seed 0, configs/hilmd.yaml + configs/data/drama.yaml + configs/scale/smoke.yaml, 8 steps
GOLDEN = [9.509326934814453, 9.553762435913086, 9.502525329589844, 9.370304107666016,
          9.390162467956543, 9.424240112304688, 9.54344654083252, 9.464999198913574]
BAND = 1e-3


@pytest.mark.slow
def test_smoke_loss_curve_stays_in_its_band(tmp_path, monkeypatch):
    from hilmd.cli import build_cli

    monkeypatch.chdir(ROOT)
    run = tmp_path / "run"
    build_cli(["fit", "--config", "configs/hilmd.yaml", "--config", "configs/data/drama.yaml",
               "--config", "configs/scale/smoke.yaml", f"--run_dir={run}",
               f"--data.init_args.drama_root={tmp_path / 'data'}", f"--trainer.max_steps={len(GOLDEN)}",
               "--wandb.mode=disabled"])
    rows = [r for r in csv.DictReader(open(run / "csv" / "metrics.csv")) if r.get("train/loss")]
    losses = [float(r["train/loss"]) for r in rows]
    assert len(losses) == len(GOLDEN)
    for step, (got, want) in enumerate(zip(losses, GOLDEN)):
        assert abs(got - want) <= BAND * want, f"step {step}: loss {got:.6f}, golden {want:.6f} (band {BAND:.1%})"
