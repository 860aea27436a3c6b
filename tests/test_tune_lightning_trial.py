"""One real ``hilmd.tune.lightning_trial`` (the study tests use fake trial functions): a smoke-scale
fit of 2 steps in-process through ``hilmd.cli``, its objective the mean of val/bleu4 and val/miou.
The trial's value must be that mean as the run wrote it, and the trial's suggested parameters must
be the run's config."""

from __future__ import annotations

import json
import math
from pathlib import Path

import optuna
import pytest
import yaml

from hilmd.sweeps.tune import run_study

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.slow
def test_one_real_lightning_trial_at_smoke_scale(tmp_path, monkeypatch):
    monkeypatch.chdir(ROOT)
    study = run_study(
        ["configs/hilmd.yaml", "configs/data/drama.yaml", "configs/scale/smoke.yaml"],
        1,
        f"sqlite:///{tmp_path / 'study.db'}",
        "smoke",
        ROOT / "configs" / "tune" / "space.yaml",
        tmp_path / "optuna",
        extra=[f"--data.init_args.drama_root={tmp_path / 'data'}", "--trainer.max_steps=2", "--wandb.mode=disabled"],
        seed=0,
        write_report=False,
    )
    (trial,) = study.trials
    assert trial.state == optuna.trial.TrialState.COMPLETE, trial.user_attrs
    assert trial.user_attrs["global_step"] == 2
    run = Path(trial.user_attrs["run_dir"])
    val = json.loads((run / "val_metrics.json").read_text())
    assert math.isfinite(trial.value)
    assert trial.value == pytest.approx((val["bleu4"] + val["miou"]) / 2, rel=1e-6, abs=1e-9)
    # the suggested values are what the run trained with
    config = yaml.safe_load((run / "config.yaml").read_text())
    for key, value in trial.params.items():
        got = config
        for part in key.split("."):
            got = got[part]
        assert float(got) == pytest.approx(value, rel=1e-5), (key, got, value)
