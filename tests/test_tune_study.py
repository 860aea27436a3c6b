"""hilmd.tune: the search space, the objective, pruning by global step, failed trials, two workers."""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import optuna
import pytest

from hilmd.tune import load_space, make_storage, objective_value, pruning_callback, run_study

ROOT = Path(__file__).resolve().parents[1]

FAKE_TRIALS = textwrap.dedent(
    """
    import math, os
    def trial(trial, params, ctx):
        trial.set_user_attr("pid", os.getpid())
        lam = params["model.init_args.loss.lambda_det"]
        return 60.0 - math.log(lam / 2.0) ** 2 - math.log(params["model.init_args.optim.lr_mllm"] / 1e-4) ** 2
    def nan_first(trial, params, ctx):
        if trial.number == 0:
            return float("nan")
        if trial.number == 1:
            raise RuntimeError("diverged")
        return 50.0 + trial.number
    """
)


@pytest.fixture
def fake_module(tmp_path, monkeypatch):
    (tmp_path / "fake_tune_trials.py").write_text(FAKE_TRIALS)
    monkeypatch.syspath_prepend(str(tmp_path))
    import importlib

    import fake_tune_trials

    return importlib.reload(fake_tune_trials)


def test_committed_space_covers_the_papers_values():
    space = load_space(ROOT / "configs" / "tune" / "space.yaml")
    params = space["params"]
    assert set(params) == {
        "model.init_args.loss.lambda_det",
        "model.init_args.optim.lr_mllm",
        "model.init_args.optim.lr_spatial",
    }
    assert all(p["log"] for p in params.values())
    for key, paper in (
        ("model.init_args.loss.lambda_det", 2.0),
        ("model.init_args.optim.lr_mllm", 1e-4),
        ("model.init_args.optim.lr_spatial", 4e-4),
    ):
        assert params[key]["low"] < paper < params[key]["high"], key
    assert (
        space["objective"]["metrics"] == ["val/bleu4", "val/miou"]
        and space["objective"]["direction"] == "maximize"
    )


def test_objective_is_the_mean_of_b4_and_miou():
    assert objective_value({"val/bleu4": 50.0, "val/miou": 60.0}, ["val/bleu4", "val/miou"]) == 55.0
    assert math.isnan(objective_value({"val/bleu4": 50.0}, ["val/bleu4", "val/miou"]))


class _Trainer:
    sanity_checking = False

    def __init__(self, step, metrics):
        self.global_step, self.callback_metrics = step, metrics


def test_pruning_callback_reports_by_global_step_and_prunes():
    study = optuna.create_study(direction="maximize", pruner=optuna.pruners.ThresholdPruner(lower=40.0))
    trial = study.ask()
    cb = pruning_callback(trial, ["val/bleu4", "val/miou"])
    cb.on_validation_end(_Trainer(7, {"val/bleu4": 50.0, "val/miou": 40.0}), None)
    cb.on_validation_end(_Trainer(14, {"val/bleu4": 52.0, "val/miou": 44.0}), None)
    with pytest.raises(optuna.TrialPruned):
        cb.on_validation_end(_Trainer(21, {"val/bleu4": 30.0, "val/miou": 20.0}), None)
    with pytest.raises(FloatingPointError):
        cb.on_validation_end(_Trainer(28, {"val/bleu4": float("nan"), "val/miou": 20.0}), None)
    study.tell(trial, state=optuna.trial.TrialState.PRUNED)
    assert study.trials[0].intermediate_values == {7: 45.0, 14: 48.0, 21: 25.0}


def test_nan_and_failing_trials_are_recorded_failed_and_the_study_goes_on(tmp_path, fake_module):
    study = run_study(
        ["unused.yaml"],
        5,
        f"sqlite:///{tmp_path / 's.db'}",
        "nan-test",
        ROOT / "configs/tune/space.yaml",
        tmp_path / "optuna",
        trial_fn=fake_module.nan_first,
        seed=0,
    )
    states = [t.state for t in study.trials]
    assert states[0] == optuna.trial.TrialState.FAIL and states[1] == optuna.trial.TrialState.FAIL
    assert all(s == optuna.trial.TrialState.COMPLETE for s in states[2:]) and len(states) == 5
    assert study.trials[0].user_attrs["fail_reason"].startswith("objective is NaN")
    out = tmp_path / "optuna" / "nan-test"
    best = json.loads((out / "best_params.json").read_text())
    assert (
        best["best_trial"] == 4
        and best["states"]["FAIL"] == 2
        and set(best["best_params"]) == set(study.best_params)
    )
    assert "FAIL" in (out / "trials.csv").read_text()
    for name in ("history.png", "importances.png"):
        assert (out / name).stat().st_size > 1000, name


def test_two_worker_processes_share_one_journal_study(tmp_path, fake_module):
    journal = tmp_path / "study.journal"
    env = {
        **os.environ,
        "PYTHONPATH": os.pathsep.join([str(tmp_path), str(ROOT)]),
        "WANDB_MODE": "disabled",
        "HILMD_HOME": str(tmp_path),
    }
    cmd = [
        sys.executable,
        "-m",
        "hilmd.tune",
        "--config",
        "unused.yaml",
        "--scale",
        "none",
        "--n-trials",
        "4",
        "--storage",
        f"journal:{journal}",
        "--study-name",
        "shared",
        "--out",
        str(tmp_path / "optuna"),
        "--trial-fn",
        "fake_tune_trials:trial",
    ]
    workers = [
        subprocess.Popen(cmd, cwd=ROOT, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        for _ in range(2)
    ]
    outs = [w.communicate(timeout=120) for w in workers]
    assert all(w.returncode == 0 for w in workers), outs
    study = optuna.load_study(
        study_name="shared", storage=make_storage(f"journal:{journal}", tmp_path, "shared")
    )
    trials = study.get_trials(states=[optuna.trial.TrialState.COMPLETE])
    assert len(trials) == 8
    assert len({t.user_attrs["pid"] for t in trials}) == 2  # both processes ran trials of the one study
    assert len({t.number for t in trials}) == 8
