"""``python -m hilmd.tune``: Optuna search over lambda_det and the two learning rates.

    python -m hilmd.tune --config configs/hilmd.yaml --config configs/data/synthetic_tiny.yaml \\
        [--scale tiny] --n-trials 20 [--storage URL] [--study-name S] [--space configs/tune/space.yaml] \\
        [--out results/optuna] [--timeout S] [--seed N] [--no-prune] [-- --key=value ...]

Space (``configs/tune/space.yaml``): ``model.init_args.loss.lambda_det``,
``model.init_args.optim.lr_mllm``, ``model.init_args.optim.lr_spatial``, each log-uniform.

Objective: the mean of ``val/bleu4`` and ``val/miou`` after fit, maximised: the paper's AVG column.
lambda_det trades the caption loss against the detection loss (Eq. 6), so a single-task metric
would drive it to an end of its range; the average is what the paper ranks its rows by, and the
validation split keeps the test split out of the search.

Pruning: optuna-integration's ``PyTorchLightningPruningCallback``, reporting the same objective at
every validation by *global step* (the stock callback reports by epoch, which collides when a run
validates several times per epoch, as the tiny scale does).

Storage: ``sqlite:///results/optuna/<study>.db`` by default; any RDB URL (``postgresql://...``) or
``journal:PATH`` (a JournalFileBackend file) lets several worker processes share one study: start
the same command in each. A trial that raises, or whose objective is NaN, is recorded FAIL and the
study goes on.

Trials run in-process: ``hilmd.cli.build_cli(args, run=False)`` builds the model, data and trainer
from the same configs as ``python -m hilmd.cli fit``, the pruning callback is added to the trainer,
and ``trainer.fit`` runs. In-process because the pruning callback needs the live ``Trial`` (a
subprocess would have to reopen the storage and could not be pruned through an in-memory study),
and start-up (torch, transformers) is paid once per worker rather than per trial. One trial's crash
of the interpreter (OOM) ends that worker only; the study is in the storage, and a rerun goes on.

Writes into ``<out>/<study>/``: ``best_params.json``, ``trials.csv``, ``history.png``,
``importances.png`` (and ``intermediate.png`` when pruning reported values).
"""

from __future__ import annotations

import argparse
import csv
import gc
import importlib
import json
import math
import os
import sys
import warnings
from collections.abc import Callable
from pathlib import Path
from typing import Any

import yaml

DEFAULT_SPACE = "configs/tune/space.yaml"
TRIAL_FN_ENV = "HILMD_TUNE_TRIAL_FN"  # "module:function" replacing the Lightning trial (tests)


# ----------------------------------------------------------------------------------------------
# space, objective, storage
# ----------------------------------------------------------------------------------------------
def load_space(path: str | Path) -> dict:
    space = yaml.safe_load(Path(path).read_text())
    params = space.get("params") or {}
    if not params:
        raise ValueError(f"{path}: no params")
    for key, spec in params.items():
        if not (isinstance(spec, dict) and {"low", "high"} <= set(spec)):
            raise ValueError(f"{path}: {key} needs low and high")
        if not float(spec["low"]) < float(spec["high"]):
            raise ValueError(f"{path}: {key}: low must be below high")
        if spec.get("log") and float(spec["low"]) <= 0:
            raise ValueError(f"{path}: {key}: a log range must be positive")
    space.setdefault("objective", {"metrics": ["val/bleu4", "val/miou"], "direction": "maximize"})
    return space


def suggest(trial, space: dict) -> dict[str, float]:
    return {
        key: trial.suggest_float(
            key, float(spec["low"]), float(spec["high"]), log=bool(spec.get("log", False))
        )
        for key, spec in space["params"].items()
    }


def objective_value(metrics: dict[str, Any], names: list[str]) -> float:
    """The mean of the named metrics (tensors or numbers); NaN when one is missing or NaN."""
    vals = []
    for name in names:
        v = metrics.get(name)
        if v is None:
            return float("nan")
        v = float(v.item() if hasattr(v, "item") else v)
        vals.append(v)
    return sum(vals) / len(vals) if vals else float("nan")


def make_storage(url: str | None, out: Path, study_name: str):
    """An Optuna storage from a URL: RDB (``sqlite:///``, ``postgresql://``, ...) or ``journal:PATH``."""
    import optuna

    if not url:
        out.mkdir(parents=True, exist_ok=True)
        url = f"sqlite:///{(out / f'{study_name}.db').resolve()}"
    if url.startswith("journal:") or url.endswith((".log", ".journal")):
        from optuna.storages import JournalStorage
        from optuna.storages.journal import JournalFileBackend

        path = Path(url.split(":", 1)[1] if url.startswith("journal:") else url)
        path.parent.mkdir(parents=True, exist_ok=True)
        return JournalStorage(JournalFileBackend(str(path)))
    if url.startswith("sqlite:///"):
        Path(url[len("sqlite:///") :]).parent.mkdir(parents=True, exist_ok=True)
        # several processes on one SQLite file: wait for the lock instead of failing at once
        return optuna.storages.RDBStorage(url, engine_kwargs={"connect_args": {"timeout": 60}})
    return optuna.storages.RDBStorage(url)


# ----------------------------------------------------------------------------------------------
# the Lightning trial
# ----------------------------------------------------------------------------------------------
def pruning_callback(trial, metrics: list[str]):
    """optuna-integration's Lightning pruning callback, reporting the objective by global step."""
    from optuna_integration import PyTorchLightningPruningCallback

    class GlobalStepPruning(PyTorchLightningPruningCallback):
        def on_validation_end(self, trainer, pl_module) -> None:
            if trainer.sanity_checking:
                return
            if self.is_ddp_backend:  # the parent's DDP path (reports by epoch) is kept as is
                return super().on_validation_end(trainer, pl_module)
            value = objective_value(trainer.callback_metrics, metrics)
            if math.isnan(value):
                missing = [m for m in metrics if m not in trainer.callback_metrics]
                if missing:
                    warnings.warn(
                        f"pruning: {missing} not logged at step {trainer.global_step}", stacklevel=1
                    )
                    return
                raise FloatingPointError(f"the validation objective is NaN at step {trainer.global_step}")
            step = trainer.global_step
            self._trial.report(value, step=step)
            if self._trial.should_prune():
                import optuna

                raise optuna.TrialPruned(f"pruned at global step {step} (objective {value:.3f})")

    return GlobalStepPruning(trial, monitor=metrics[0])


def lightning_trial(trial, params: dict[str, float], ctx: dict) -> float:
    """Fit one trial in-process through ``hilmd.cli`` and return the validation objective."""
    from hilmd.cli import build_cli

    run_dir = ctx["out"] / "trials" / f"trial-{trial.number:04d}"
    args: list[str] = []
    for c in ctx["configs"]:
        args += ["--config", c]
    args += [f"--{k}={v:.6e}" for k, v in params.items()]  # a dot and an exponent: YAML reads a float
    args += list(ctx["extra"])
    args += [f"--run_dir={run_dir}", f"--seed_everything={ctx['seed']}", "--test_after_fit=false"]
    cli = build_cli(args, run=False)
    try:
        if ctx["prune"]:
            cli.trainer.callbacks.append(pruning_callback(trial, ctx["metrics"]))
        cli.trainer.fit(cli.model, datamodule=cli.datamodule)
        metrics = dict(cli.trainer.callback_metrics)
        if any(m not in metrics for m in ctx["metrics"]):
            # fit ended (max_steps) before a validation: validate the final weights once
            for d in cli.trainer.validate(cli.model, datamodule=cli.datamodule, verbose=False):
                metrics.update(d)
        missing = [m for m in ctx["metrics"] if m not in metrics]
        if missing:
            trial.set_user_attr("fail_reason", f"metrics not logged: {missing}; logged: {sorted(metrics)}")
        value = objective_value(metrics, ctx["metrics"])
        trial.set_user_attr("run_dir", str(run_dir))
        trial.set_user_attr("global_step", int(cli.trainer.global_step))
        return value
    finally:
        del cli
        gc.collect()


def resolve_trial_fn(spec: str | None) -> Callable:
    spec = spec or os.environ.get(TRIAL_FN_ENV)
    if not spec:
        return lightning_trial
    module, _, name = spec.partition(":")
    return getattr(importlib.import_module(module), name)


# ----------------------------------------------------------------------------------------------
# the study
# ----------------------------------------------------------------------------------------------
def run_study(
    configs: list[str],
    n_trials: int,
    storage: str | None,
    study_name: str,
    space_path: str | Path = DEFAULT_SPACE,
    out: str | Path = "results/optuna",
    extra: list[str] | None = None,
    timeout: float | None = None,
    seed: int | None = None,
    prune: bool = True,
    trial_fn: Callable | None = None,
    write_report: bool = True,
):
    import optuna

    out = Path(out)
    space = load_space(space_path)
    metrics = list(space["objective"]["metrics"])
    direction = space["objective"].get("direction", "maximize")
    pruner_cfg = space.get("pruner") or {}
    pruner = (
        optuna.pruners.MedianPruner(
            n_startup_trials=int(pruner_cfg.get("n_startup_trials", 3)),
            n_warmup_steps=int(pruner_cfg.get("n_warmup_steps", 0)),
        )
        if prune
        else optuna.pruners.NopPruner()
    )
    study = optuna.create_study(
        study_name=study_name,
        storage=make_storage(storage, out, study_name),
        direction=direction,
        sampler=optuna.samplers.TPESampler(seed=seed),
        pruner=pruner,
        load_if_exists=True,
    )
    study.set_user_attr("objective", f"mean of {metrics} ({direction})")
    fn = trial_fn or lightning_trial
    ctx = {
        "configs": configs,
        "extra": list(extra or []),
        "out": out / study_name,
        "metrics": metrics,
        "seed": 0 if seed is None else seed,
        "prune": prune,
    }

    def objective(trial):
        params = suggest(trial, space)
        value = fn(trial, params, ctx)
        if value is None or (isinstance(value, float) and math.isnan(value)):
            # Optuna records a NaN return as FAIL; say why in the trial itself
            if "fail_reason" not in trial.user_attrs:
                trial.set_user_attr("fail_reason", "objective is NaN (a metric missing or diverged)")
            return float("nan")
        return float(value)

    study.optimize(objective, n_trials=n_trials, timeout=timeout, catch=(Exception,), gc_after_trial=True)
    if write_report:
        report(study, out / study_name)
    return study


def report(study, out: Path) -> dict:
    """``best_params.json``, ``trials.csv`` and Optuna's matplotlib plots into ``out``."""
    import optuna

    out.mkdir(parents=True, exist_ok=True)
    trials = study.get_trials(deepcopy=False)
    complete = [t for t in trials if t.state == optuna.trial.TrialState.COMPLETE]
    summary: dict[str, Any] = {
        "study": study.study_name,
        "direction": study.direction.name.lower(),
        "objective": study.user_attrs.get("objective"),
        "n_trials": len(trials),
        "states": {s.name: sum(t.state == s for t in trials) for s in optuna.trial.TrialState},
    }
    if complete:
        best = study.best_trial
        summary.update(
            best_value=best.value,
            best_params=best.params,
            best_trial=best.number,
            best_user_attrs=best.user_attrs,
        )
    (out / "best_params.json").write_text(json.dumps(summary, indent=2, default=str) + "\n")
    keys = sorted({k for t in trials for k in t.params})
    with open(out / "trials.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["number", "state", "value", *keys, "fail_reason"])
        for t in trials:
            w.writerow(
                [
                    t.number,
                    t.state.name,
                    "" if t.value is None else t.value,
                    *[t.params.get(k, "") for k in keys],
                    t.user_attrs.get("fail_reason", ""),
                ]
            )
    _plots(study, out, len(complete))
    return summary


def _plots(study, out: Path, n_complete: int) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from optuna.visualization import matplotlib as ovm

    warnings.filterwarnings("ignore", category=UserWarning, module="optuna")  # experimental-API notices
    plots = [
        ("history.png", ovm.plot_optimization_history, 1),
        ("importances.png", ovm.plot_param_importances, 2),
        ("intermediate.png", ovm.plot_intermediate_values, 1),
    ]
    for name, fn, need in plots:
        if n_complete < need:
            (out / f"{name}.skipped.txt").write_text(f"needs {need} completed trials, has {n_complete}\n")
            continue
        try:
            ax = fn(study)
            fig = ax.figure if hasattr(ax, "figure") else ax[0].figure
            fig.tight_layout()
            fig.savefig(out / name, dpi=110)
            plt.close(fig)
        except Exception as err:  # e.g. no intermediate values
            (out / f"{name}.skipped.txt").write_text(f"{err!r}\n")


# ----------------------------------------------------------------------------------------------
def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m hilmd.tune", description=__doc__.split("\n\n")[0])
    p.add_argument("--config", action="append", default=[], help="LightningCLI config (repeatable)")
    p.add_argument(
        "--scale",
        choices=["smoke", "tiny", "paper", "none"],
        default="tiny",
        help="compose configs/scale/<scale>.yaml last (none: the --config files as given)",
    )
    p.add_argument("--n-trials", type=int, default=20)
    p.add_argument("--storage", default=None, help="RDB URL or journal:PATH (default sqlite under --out)")
    p.add_argument("--study-name", default="hilmd-tune")
    p.add_argument("--space", default=DEFAULT_SPACE)
    p.add_argument("--out", default="results/optuna")
    p.add_argument("--timeout", type=float, default=None, help="seconds for this worker")
    p.add_argument("--seed", type=int, default=None, help="sampler seed (leave unset with several workers)")
    p.add_argument("--no-prune", action="store_true")
    p.add_argument("--trial-fn", default=None, help=argparse.SUPPRESS)  # module:function (tests)
    return p


def main(argv: list[str] | None = None) -> int:
    from hilmd.env import setup_environment

    setup_environment()
    argv = list(sys.argv[1:] if argv is None else argv)
    extra: list[str] = []
    if "--" in argv:
        i = argv.index("--")
        argv, extra = argv[:i], argv[i + 1 :]
    args = _parser().parse_args(argv)
    configs = list(args.config) or ["configs/hilmd.yaml", "configs/data/drama.yaml"]
    if args.scale != "none":
        configs.append(f"configs/scale/{args.scale}.yaml")
    import optuna

    optuna.logging.set_verbosity(optuna.logging.INFO)
    study = run_study(
        configs,
        args.n_trials,
        args.storage,
        args.study_name,
        args.space,
        args.out,
        extra,
        args.timeout,
        args.seed,
        not args.no_prune,
        resolve_trial_fn(args.trial_fn),
    )
    summary = json.loads((Path(args.out) / args.study_name / "best_params.json").read_text())
    print(
        json.dumps(
            {k: summary.get(k) for k in ("study", "n_trials", "states", "best_value", "best_params")},
            default=str,
        )
    )
    return 0 if study is not None else 1


if __name__ == "__main__":
    sys.exit(main())
