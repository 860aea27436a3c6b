"""``python -m hilmd.tune``: Optuna search over lambda_det and the two learning rates.

    python -m hilmd.tune --config configs/hilmd.yaml --config configs/data/synthetic_tiny.yaml \\
        [--scale tiny] --n-trials 20 [--storage URL] [--study-name S] [--space configs/tune/space.yaml] \\
        [--out results/optuna] [--timeout S] [--seed N] [--no-prune] [--heartbeat S] [-- --key=value ...]

Space (``configs/tune/space.yaml``): ``model.init_args.loss.lambda_det``,
``model.init_args.optim.lr_mllm``, ``model.init_args.optim.lr_spatial``, each log-uniform.

Objective: the mean of ``val/bleu4`` and ``val/miou`` after fit, maximised: the paper's AVG column.
lambda_det trades the caption loss against the detection loss (Eq. 6), so a single-task metric
would drive it to an end of its range; the average is what the paper ranks its rows by, and the
validation split keeps the test split out of the search.

Pruning: optuna-integration's ``PyTorchLightningPruningCallback``, reporting the same objective at
every validation by *global step* (the stock callback reports by epoch, which collides when a run
validates several times per epoch). The scales' own configs never validate during fit
(``check_val_every_n_epoch: 1000``), so the tuner composes a tuning overlay after the scale,
``configs/tune/<scale>.yaml``: validation every N global steps (``val_check_interval``, smoke 2 of 12
steps, tiny 60 of 300) on a fixed slice of the validation split. A trial can be pruned at any
validation but the last one (at ``max_steps``: pruning there saves nothing), and the validation after
fit never prunes. A pruned trial keeps its weights (``checkpoints/pruned.ckpt``), a finished one
``checkpoints/final.ckpt``; each trial's W&B run is in the study's group.

Restarts: ``--n-trials`` is the number of finished (complete or pruned) trials the study should
hold, across restarts and workers (``MaxTrialsCallback``). A trial whose worker died (SIGKILL, OOM,
a lost node) is marked FAIL and its parameters queued once more: at once when the worker was a
process of this host that is gone (every trial records its worker's host and pid), else after a
heartbeat grace period (RDB storages: Optuna's heartbeat; journal files: a heartbeat the trial
writes into its own attributes). The sampler is seeded with ``--seed`` plus the number of trials the
study holds, so a restart samples new points instead of repeating the first ones. The command exits
non-zero when the study has no complete trial.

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
import contextlib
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
TUNE_OVERLAY = "configs/tune/{scale}.yaml"  # composed after configs/scale/<scale>.yaml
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


HEARTBEAT_S = 60  # a running trial's heartbeat; it is dead after 2 heartbeats without one
_PRIVATE_ATTRS = ("worker", "heartbeat", "fail_reason")  # a dead trial's, not carried into its retry


def make_storage(url: str | None, out: Path, study_name: str, heartbeat: int | None = HEARTBEAT_S):
    """An Optuna storage from a URL: RDB (``sqlite:///``, ``postgresql://``, ...) or ``journal:PATH``.

    RDB storages get Optuna's heartbeat (``heartbeat`` seconds, grace 2x): a trial whose worker
    stopped beating is failed by the next worker and retried once (``retry_dead_trial``)."""

    if not url:
        out.mkdir(parents=True, exist_ok=True)
        url = f"sqlite:///{(out / f'{study_name}.db').resolve()}"
    if url.startswith("journal:") or url.endswith((".log", ".journal")):
        from optuna.storages import JournalStorage
        from optuna.storages.journal import JournalFileBackend

        path = Path(url.split(":", 1)[1] if url.startswith("journal:") else url)
        path.parent.mkdir(parents=True, exist_ok=True)
        return JournalStorage(JournalFileBackend(str(path)))
    beat = {"heartbeat_interval": heartbeat, "grace_period": 2 * heartbeat,
            "heartbeat_stale_trial_callback": retry_dead_trial} if heartbeat else {}
    kwargs = {}
    if url.startswith("sqlite:///"):
        Path(url[len("sqlite:///") :]).parent.mkdir(parents=True, exist_ok=True)
        # several processes on one SQLite file: wait for the lock instead of failing at once
        kwargs["engine_kwargs"] = {"connect_args": {"timeout": 60}}
    return _rdb_storage(url, {**kwargs, **beat})


def _rdb_storage(url: str, kwargs: dict, tries: int = 5):
    """``RDBStorage(url)``; N workers started at once on a fresh database race to create its tables
    (seen with SQLite: ``UNIQUE constraint failed: alembic_version.version_num``): the losers retry,
    and find the tables made."""
    import time

    import optuna
    from sqlalchemy.exc import IntegrityError, OperationalError

    for k in range(tries):
        try:
            return optuna.storages.RDBStorage(url, **kwargs)
        except (IntegrityError, OperationalError):
            if k == tries - 1:
                raise
            time.sleep(0.2 * (k + 1))


# ----------------------------------------------------------------------------------------------
# dead workers: fail their trials, retry each once
# ----------------------------------------------------------------------------------------------
def retry_dead_trial(study, trial) -> None:
    """Queue a dead trial's parameters once more (Optuna's ``RetryHeartbeatStaleTrialCallback``,
    ``max_retry=1``), without the dead worker's own attributes."""
    import copy

    from optuna.storages import RetryHeartbeatStaleTrialCallback

    clean = copy.deepcopy(trial)
    clean.user_attrs = {k: v for k, v in trial.user_attrs.items() if k not in _PRIVATE_ATTRS}
    clean.user_attrs["retry_of"] = trial.number
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")   # experimental-API notice
        RetryHeartbeatStaleTrialCallback(max_retry=1)(study, clean)


def worker_record() -> dict:
    import socket

    import psutil

    return {"host": socket.gethostname(), "pid": os.getpid(),
            "started": psutil.Process().create_time()}


def _worker_alive(worker: dict) -> bool | None:
    """Whether a trial's worker process still runs; None when it is on another host."""
    import socket

    import psutil

    if not isinstance(worker, dict) or worker.get("host") != socket.gethostname():
        return None
    try:
        proc = psutil.Process(int(worker["pid"]))
        return abs(proc.create_time() - float(worker.get("started", 0))) < 1.0 and proc.status() != "zombie"
    except (psutil.Error, KeyError, ValueError, TypeError):
        return False


def fail_dead_trials(study, grace_s: float = 2 * HEARTBEAT_S, log=print) -> list[int]:
    """Mark FAIL every RUNNING trial whose worker is gone (a process of this host that no longer
    runs, or no heartbeat for ``grace_s``), and queue its parameters once more. Returns their numbers."""
    import time

    import optuna

    dead = []
    now = time.time()
    for t in study.get_trials(deepcopy=False, states=(optuna.trial.TrialState.RUNNING,)):
        worker = t.user_attrs.get("worker")
        alive = _worker_alive(worker)
        beat = t.user_attrs.get("heartbeat")
        if alive is None and beat is not None:   # another host: its heartbeat tells
            alive = now - float(beat) < grace_s
        if alive is not False:
            continue
        where = f"{worker.get('host')}:{worker.get('pid')}" if isinstance(worker, dict) else "unknown"
        reason = f"its worker ({where}) died mid-trial; parameters queued again"
        try:
            study._storage.set_trial_user_attr(t._trial_id, "fail_reason", reason)
            study._storage.set_trial_state_values(t._trial_id, optuna.trial.TrialState.FAIL)
        except Exception:   # another worker failed it first
            continue
        dead.append(t.number)
        log(f"[tune] trial {t.number}: {reason}")
        retry_dead_trial(study, study._storage.get_trial(t._trial_id))
    return dead


class _Heartbeat:
    """A running trial's heartbeat in its own user attributes (for storages without Optuna's)."""

    def __init__(self, trial, interval: float):
        import threading

        self.trial, self.interval, self.stop = trial, interval, threading.Event()
        self.thread = threading.Thread(target=self._run, daemon=True, name="tune-heartbeat")

    def _run(self) -> None:
        import time

        while not self.stop.wait(self.interval):
            try:
                self.trial.storage.set_trial_user_attr(self.trial._trial_id, "heartbeat", time.time())
            except Exception:   # the trial finished meanwhile
                return

    def __enter__(self):
        import time

        self.trial.set_user_attr("heartbeat", time.time())
        self.thread.start()
        return self

    def __exit__(self, *exc) -> None:
        self.stop.set()
        self.thread.join(timeout=5)


def make_pruner(cfg: dict):
    """The space file's ``pruner``: ``kind: median`` (default; ``n_startup_trials``,
    ``n_warmup_steps``) or ``kind: threshold`` (``lower`` / ``upper``, ``n_warmup_steps``)."""
    import optuna

    kind = cfg.get("kind", "median")
    warmup = int(cfg.get("n_warmup_steps", 0))
    if kind == "median":
        return optuna.pruners.MedianPruner(n_startup_trials=int(cfg.get("n_startup_trials", 3)), n_warmup_steps=warmup)
    if kind == "threshold":
        return optuna.pruners.ThresholdPruner(lower=cfg.get("lower"), upper=cfg.get("upper"), n_warmup_steps=warmup)
    raise ValueError(f"pruner kind must be median or threshold, got {kind!r}")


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
            fn = getattr(getattr(trainer, "state", None), "fn", None)
            if fn is not None and str(getattr(fn, "value", fn)) != "fit":
                return   # the validation after fit reports nothing and never prunes a finished trial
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
            max_steps = getattr(trainer, "max_steps", -1)
            if max_steps is not None and 0 < max_steps <= step:
                return   # the last validation of fit: the trial ran all its steps
            if self._trial.should_prune():
                import optuna

                self._trial.set_user_attr("pruned_at_step", int(step))
                root = getattr(trainer, "default_root_dir", None)
                if root and hasattr(trainer, "save_checkpoint"):   # a pruned trial keeps its weights
                    ckpt = Path(root) / "checkpoints" / "pruned.ckpt"
                    trainer.save_checkpoint(str(ckpt))
                    self._trial.set_user_attr("checkpoint", str(ckpt))
                raise optuna.TrialPruned(f"pruned at global step {step} of {max_steps} (objective {value:.3f})")

    return GlobalStepPruning(trial, monitor=metrics[0])


def lightning_trial(trial, params: dict[str, float], ctx: dict) -> float:
    """Fit one trial in-process through ``hilmd.cli`` and return the validation objective."""
    from hilmd.cli import build_cli

    run_dir = ctx["out"] / "trials" / f"trial-{trial.number:04d}"
    if (run_dir / "config.yaml").exists():   # a retried trial of a dead worker: a directory of its own
        run_dir = run_dir.with_name(f"{run_dir.name}-{os.getpid()}")
    args: list[str] = []
    for c in ctx["configs"]:
        args += ["--config", c]
    args += [f"--{k}={v:.6e}" for k, v in params.items()]  # a dot and an exponent: YAML reads a float
    args += list(ctx["extra"])
    args += [f"--run_dir={run_dir}", f"--seed_everything={ctx['seed']}", "--test_after_fit=false",
             f"--wandb.group={ctx.get('study', 'hilmd-tune')}", f"--wandb.name={run_dir.name}",
             f"--wandb.tags={json.dumps(['tune', 'study:' + str(ctx.get('study', 'hilmd-tune'))])}"]
    trial.set_user_attr("run_dir", str(run_dir))
    cli = build_cli(args, run=False)
    try:
        trial.set_user_attr("max_steps", int(cli.trainer.max_steps))
        if ctx["prune"]:
            cli.trainer.callbacks.append(pruning_callback(trial, ctx["metrics"]))
        cli.trainer.fit(cli.model, datamodule=cli.datamodule)
        trial.set_user_attr("checkpoint", str(run_dir / "checkpoints" / "final.ckpt"))
        metrics = dict(cli.trainer.callback_metrics)
        if any(m not in metrics for m in ctx["metrics"]):
            # fit ended (max_steps) before a validation: validate the final weights once
            for d in cli.trainer.validate(cli.model, datamodule=cli.datamodule, verbose=False):
                metrics.update(d)
        missing = [m for m in ctx["metrics"] if m not in metrics]
        if missing:
            trial.set_user_attr("fail_reason", f"metrics not logged: {missing}; logged: {sorted(metrics)}")
        value = objective_value(metrics, ctx["metrics"])
        trial.set_user_attr("global_step", int(cli.trainer.global_step))
        return value
    finally:
        del cli
        _finish_wandb()
        gc.collect()


def _finish_wandb() -> None:
    """End the trial's W&B run, so that the next trial in this process gets its own."""
    import sys as _sys

    wandb = _sys.modules.get("wandb")
    if wandb is not None and getattr(wandb, "run", None) is not None:
        wandb.finish(quiet=True)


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
    heartbeat: int | None = HEARTBEAT_S,
    log=print,
):
    """Run (or go on with) a study until it holds ``n_trials`` finished trials (module docstring)."""
    import optuna

    out = Path(out)
    space = load_space(space_path)
    metrics = list(space["objective"]["metrics"])
    direction = space["objective"].get("direction", "maximize")
    pruner = make_pruner(space.get("pruner") or {}) if prune else optuna.pruners.NopPruner()
    storage_obj = make_storage(storage, out, study_name, heartbeat)
    study = optuna.create_study(
        study_name=study_name,
        storage=storage_obj,
        direction=direction,
        pruner=pruner,
        load_if_exists=True,
    )
    study.set_user_attr("objective", f"mean of {metrics} ({direction})")
    fail_dead_trials(study, grace_s=2 * (heartbeat or HEARTBEAT_S), log=log)
    held = len(study.get_trials(deepcopy=False))
    # seeded from the study's state: a restart with the same --seed samples new points
    study.sampler = optuna.samplers.TPESampler(seed=None if seed is None else seed + held)
    finished_states = (optuna.trial.TrialState.COMPLETE, optuna.trial.TrialState.PRUNED)
    finished = len(study.get_trials(deepcopy=False, states=finished_states))
    remaining = max(0, n_trials - finished)
    log(f"[tune] study {study_name}: {finished} of {n_trials} trials finished, {held} held; "
        f"this worker runs up to {remaining}" + ("" if seed is None else f" (sampler seed {seed + held})"))
    fn = trial_fn or lightning_trial
    ctx = {
        "configs": configs,
        "extra": list(extra or []),
        "out": out / study_name,
        "metrics": metrics,
        "seed": 0 if seed is None else seed,
        "prune": prune,
        "study": study_name,
    }
    own_heartbeat = not isinstance(storage_obj, optuna.storages.RDBStorage) or not heartbeat

    def objective(trial):
        trial.set_user_attr("worker", worker_record())
        with _Heartbeat(trial, heartbeat or HEARTBEAT_S) if own_heartbeat else contextlib.nullcontext():
            params = suggest(trial, space)
            try:
                value = fn(trial, params, ctx)
            except optuna.TrialPruned:
                raise
            except Exception as err:
                trial.set_user_attr("fail_reason", f"{type(err).__name__}: {err}"[:2000])
                raise
        if value is None or (isinstance(value, float) and math.isnan(value)):
            # Optuna records a NaN return as FAIL; say why in the trial itself
            if not trial.user_attrs.get("fail_reason"):
                trial.set_user_attr("fail_reason", "objective is NaN (a metric missing or diverged)")
            return float("nan")
        return float(value)

    if remaining:
        study.optimize(objective, n_trials=remaining, timeout=timeout, catch=(Exception,), gc_after_trial=True,
                       callbacks=[optuna.study.MaxTrialsCallback(n_trials, states=finished_states)])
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
    saved = {t.number: steps_saved(t) for t in trials if t.state == optuna.trial.TrialState.PRUNED}
    planned = sum(int(t.user_attrs.get("max_steps") or 0) for t in trials
                  if t.state in (optuna.trial.TrialState.COMPLETE, optuna.trial.TrialState.PRUNED))
    summary["pruning"] = {"pruned": len(saved), "steps_saved": sum(v or 0 for v in saved.values()),
                          "steps_planned": planned, "by_trial": saved}
    (out / "best_params.json").write_text(json.dumps(summary, indent=2, default=str) + "\n")
    keys = sorted({k for t in trials for k in t.params})
    with open(out / "trials.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["number", "state", "value", *keys, "max_steps", "pruned_at_step", "steps_saved", "fail_reason"])
        for t in trials:
            w.writerow(
                [
                    t.number,
                    t.state.name,
                    "" if t.value is None else t.value,
                    *[t.params.get(k, "") for k in keys],
                    t.user_attrs.get("max_steps", ""),
                    t.user_attrs.get("pruned_at_step", ""),
                    "" if saved.get(t.number) is None else saved[t.number],
                    t.user_attrs.get("fail_reason", ""),
                ]
            )
    _plots(study, out, len(complete))
    return summary


def steps_saved(trial) -> int | None:
    """Training steps a pruned trial did not run: its ``max_steps`` minus the step it was pruned at."""
    total, at = trial.user_attrs.get("max_steps"), trial.user_attrs.get("pruned_at_step")
    if at is None and trial.intermediate_values:
        at = max(trial.intermediate_values)
    if total is None or at is None:
        return None
    return max(0, int(total) - int(at))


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
    p.add_argument("--n-trials", type=int, default=20,
                   help="finished (complete or pruned) trials the study should hold, over restarts and workers")
    p.add_argument("--storage", default=None, help="RDB URL or journal:PATH (default sqlite under --out)")
    p.add_argument("--study-name", default="hilmd-tune")
    p.add_argument("--space", default=DEFAULT_SPACE)
    p.add_argument("--out", default="results/optuna")
    p.add_argument("--timeout", type=float, default=None, help="seconds for this worker")
    p.add_argument("--seed", type=int, default=None, help="sampler seed (leave unset with several workers)")
    p.add_argument("--no-prune", action="store_true")
    p.add_argument("--heartbeat", type=int, default=HEARTBEAT_S,
                   help="seconds between a running trial's heartbeats; dead after 2 missed (0: off)")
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
        overlay = Path(TUNE_OVERLAY.format(scale=args.scale))
        if overlay.is_file():   # validation every N steps, so that pruning has something to go on
            configs.append(str(overlay))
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
        heartbeat=args.heartbeat or None,
    )
    summary = json.loads((Path(args.out) / args.study_name / "best_params.json").read_text())
    pruning = summary.get("pruning") or {}
    for number, saved in sorted((pruning.get("by_trial") or {}).items(), key=lambda kv: int(kv[0])):
        t = study.trials[int(number)]
        print(f"[tune] trial {number} pruned at step {t.user_attrs.get('pruned_at_step')} of "
              f"{t.user_attrs.get('max_steps')}: {saved} steps saved")
    if pruning.get("pruned"):
        print(f"[tune] pruning saved {pruning['steps_saved']} of {pruning['steps_planned']} training steps")
    print(
        json.dumps(
            {k: summary.get(k) for k in ("study", "n_trials", "states", "best_value", "best_params")},
            default=str,
        )
    )
    if not (summary.get("states") or {}).get("COMPLETE"):
        print(f"[tune] study {args.study_name}: no trial completed", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
