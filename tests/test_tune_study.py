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

from hilmd.sweeps.tune import load_space, make_storage, objective_value, pruning_callback, run_study

ROOT = Path(__file__).resolve().parents[1]

FAKE_TRIALS = textwrap.dedent(
    """
    import math, os
    def trial(trial, params, ctx):
        trial.set_user_attr("pid", os.getpid())
        lam = params["model.init_args.loss.lambda_det"]
        return 60.0 - math.log(lam / 2.0) ** 2 - math.log(params["model.init_args.optim.lr_mllm"] / 1e-4) ** 2
    def slow_once(trial, params, ctx):
        # trial 1 of the first run writes a marker and hangs (the test SIGKILLs its worker)
        import time
        from pathlib import Path
        trial.set_user_attr("pid", os.getpid())
        marker = Path(os.environ["FAKE_MARKER"])
        if trial.number == 1 and not marker.exists():
            marker.write_text(str(os.getpid()))
            time.sleep(120)
        return 50.0 + params["model.init_args.loss.lambda_det"]
    def always_nan(trial, params, ctx):
        return float("nan")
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


class _State:
    def __init__(self, fn):
        self.fn = fn


def test_the_validation_after_fit_and_the_last_one_never_prune():
    study = optuna.create_study(direction="maximize", pruner=optuna.pruners.ThresholdPruner(lower=1e9))
    trial = study.ask()
    cb = pruning_callback(trial, ["val/bleu4", "val/miou"])
    last = _Trainer(12, {"val/bleu4": 1.0, "val/miou": 1.0})
    last.max_steps, last.state = 12, _State("fit")
    cb.on_validation_end(last, None)   # at max_steps: reported, not pruned
    after = _Trainer(12, {"val/bleu4": 1.0, "val/miou": 1.0})
    after.max_steps, after.state = 12, _State("validate")
    cb.on_validation_end(after, None)   # trainer.validate after fit: not even reported
    mid = _Trainer(6, {"val/bleu4": 1.0, "val/miou": 1.0})
    mid.max_steps, mid.state = 12, _State("fit")
    with pytest.raises(optuna.TrialPruned, match="step 6 of 12"):
        cb.on_validation_end(mid, None)
    assert trial.user_attrs["pruned_at_step"] == 6
    study.tell(trial, state=optuna.trial.TrialState.PRUNED)
    assert study.trials[0].intermediate_values == {12: 1.0, 6: 1.0}


@pytest.mark.slow
def test_a_smoke_study_prunes_mid_training_and_keeps_each_checkpoint(tmp_path, monkeypatch):
    """Real Lightning trials at the smoke scale with the tuning overlay (a validation every 2 steps):
    a pruner that prunes at the first report stops each trial at step 2 of 4."""
    import yaml

    from hilmd.sweeps import tune

    monkeypatch.chdir(ROOT)
    space = yaml.safe_load((ROOT / "configs/tune/space.yaml").read_text())
    space["pruner"] = {"kind": "threshold", "lower": 1.0e9}
    (tmp_path / "space.yaml").write_text(yaml.safe_dump(space))
    rc = tune.main(["--scale", "smoke", "--n-trials", "2", "--seed", "0", "--study-name", "p",
                    "--storage", f"sqlite:///{tmp_path / 'p.db'}", "--space", str(tmp_path / "space.yaml"),
                    "--out", str(tmp_path / "optuna"), "--", f"--data.init_args.drama_root={tmp_path / 'data'}",
                    "--trainer.max_steps=4", "--wandb.mode=disabled"])
    assert rc == 1   # nothing completed: every trial was pruned
    study = optuna.load_study(study_name="p", storage=f"sqlite:///{tmp_path / 'p.db'}")
    assert [t.state.name for t in study.trials] == ["PRUNED", "PRUNED"]
    for t in study.trials:
        assert t.user_attrs["pruned_at_step"] == 2 and t.user_attrs["max_steps"] == 4
        assert list(t.intermediate_values) == [2]
        assert Path(t.user_attrs["checkpoint"]).is_file()
    best = json.loads((tmp_path / "optuna" / "p" / "best_params.json").read_text())
    assert best["pruning"]["steps_saved"] == 4 and best["pruning"]["steps_planned"] == 8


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


@pytest.mark.parametrize("kind", ["journal", "rdb"])
def test_two_worker_processes_share_one_journal_study(tmp_path, fake_module, kind):
    """The README's command for N workers (one --storage URL for all), with 2 local workers: a journal
    file, or an RDB URL (SQLite here; postgresql:// across machines)."""
    journal = tmp_path / "study.journal"
    url = f"journal:{journal}" if kind == "journal" else f"sqlite:///{tmp_path / 'study.db'}"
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
        "8",   # the study's total, shared by the two workers
        "--storage",
        url,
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
        study_name="shared", storage=make_storage(url, tmp_path, "shared")
    )
    trials = study.get_trials(states=[optuna.trial.TrialState.COMPLETE])
    # 8 wanted in all; a worker may start one more while the other finishes the 8th
    assert len(trials) in (8, 9), len(trials)
    assert len({t.user_attrs["pid"] for t in trials}) == 2  # both processes ran trials of the one study
    assert len({t.number for t in trials}) == len(trials)


def _tune_cmd(tmp_path, storage: str, trial_fn: str, n: int, *extra) -> list[str]:
    return [sys.executable, "-m", "hilmd.tune", "--config", "unused.yaml", "--scale", "none", "--n-trials", str(n),
            "--storage", storage, "--study-name", "k", "--out", str(tmp_path / "optuna"), "--seed", "0",
            "--trial-fn", trial_fn, *extra]


def _tune_env(tmp_path) -> dict:
    return {**os.environ, "PYTHONPATH": os.pathsep.join([str(tmp_path), str(ROOT)]), "WANDB_MODE": "disabled",
            "HILMD_HOME": str(tmp_path), "FAKE_MARKER": str(tmp_path / "marker")}


@pytest.mark.parametrize("storage", ["sqlite", "journal"])
def test_a_study_survives_sigkill_mid_trial(tmp_path, fake_module, storage):
    """SIGKILL of the worker mid-trial, then the same command: the killed trial is FAIL (with its
    reason) and retried once, the restart samples new points, and --n-trials 3 is the study's total."""
    import signal
    import time

    url = f"sqlite:///{tmp_path / 'k.db'}" if storage == "sqlite" else f"journal:{tmp_path / 'k.journal'}"
    cmd = _tune_cmd(tmp_path, url, "fake_tune_trials:slow_once", 3)
    env = _tune_env(tmp_path)
    proc = subprocess.Popen(cmd, cwd=ROOT, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.time() + 60
    while not (tmp_path / "marker").exists() and time.time() < deadline and proc.poll() is None:
        time.sleep(0.1)
    assert (tmp_path / "marker").exists(), proc.communicate(timeout=5)
    proc.send_signal(signal.SIGKILL)
    proc.wait(timeout=10)
    study = optuna.load_study(study_name="k", storage=make_storage(url, tmp_path, "k"))
    assert [t.state.name for t in study.trials] == ["COMPLETE", "RUNNING"]   # what the kill leaves

    again = subprocess.run(cmd, cwd=ROOT, env=env, capture_output=True, text=True, timeout=120)
    assert again.returncode == 0, again.stdout + again.stderr
    trials = optuna.load_study(study_name="k", storage=make_storage(url, tmp_path, "k")).trials
    assert [t.state.name for t in trials] == ["COMPLETE", "FAIL", "COMPLETE", "COMPLETE"]
    assert "died mid-trial" in trials[1].user_attrs["fail_reason"]
    assert trials[2].params == trials[1].params and trials[2].user_attrs["retry_of"] == 1   # retried once
    assert "fail_reason" not in trials[2].user_attrs
    assert trials[3].params != trials[0].params   # --seed 0 again, yet a new point
    # the same command on a finished study runs nothing more
    third = subprocess.run(cmd, cwd=ROOT, env=env, capture_output=True, text=True, timeout=120)
    assert third.returncode == 0 and "3 of 3 trials finished" in third.stdout, third.stdout + third.stderr
    assert len(optuna.load_study(study_name="k", storage=make_storage(url, tmp_path, "k")).trials) == 4


def test_no_completed_trial_exits_non_zero_and_says_why(tmp_path, fake_module):
    res = subprocess.run(_tune_cmd(tmp_path, f"sqlite:///{tmp_path / 'n.db'}", "fake_tune_trials:always_nan", 2),
                         cwd=ROOT, env=_tune_env(tmp_path), capture_output=True, text=True, timeout=120)
    assert res.returncode == 1 and "no trial completed" in res.stderr, res.stdout + res.stderr
    study = optuna.load_study(study_name="k", storage=make_storage(f"sqlite:///{tmp_path / 'n.db'}", tmp_path, "k"))
    assert all(t.state.name == "FAIL" and t.user_attrs["fail_reason"].startswith("objective is NaN")
               for t in study.trials)


def test_a_raising_trial_has_its_fail_reason(tmp_path, fake_module):
    study = run_study(["unused.yaml"], 3, f"sqlite:///{tmp_path / 'r.db'}", "r", ROOT / "configs/tune/space.yaml",
                      tmp_path / "optuna", trial_fn=fake_module.nan_first, seed=0, write_report=False)
    assert study.trials[1].state.name == "FAIL"
    assert study.trials[1].user_attrs["fail_reason"] == "RuntimeError: diverged"
