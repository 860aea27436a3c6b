"""``python -m hilmd.cli fit|validate|test|predict --config F [--config G] [--key=value]``.

A LightningCLI: the model and the data module are chosen by ``class_path`` in YAML, several
``--config`` files compose (the last wins), ``--print_config`` prints the resolved config.

What this CLI adds to Lightning's:

* every run gets its own directory, ``--run_dir`` (default ``results/runs/<UTC time>-<pid>``), which
  is the trainer's ``default_root_dir``; the resolved config (``config.yaml``) and the run's record
  (``run_info.json``: git commit, package versions, seed, parameter counts) are written there, never
  into a folder shared between runs. No run overwrites another (``resolve_run_dir``): ``fit`` into a
  directory that holds a run is refused unless it resumes that run (``--ckpt_path`` inside it), and
  ``validate`` / ``test`` / ``predict`` on a training run's config write into a new
  ``<run>/<stage>-<time>-<pid>/``;
* loggers: a CSV logger and a W&B logger (offline by default, ``--wandb.mode``), both inside the run
  directory; the resolved config is logged to the W&B run (and its data / trainer settings as flat
  keys, ``data.batch_size``, ``trainer.max_steps``); trainable / frozen parameter counts are logged
  with the hyperparameters; ``fit`` logs the learning rate of each parameter group (``lr/mllm``,
  ``lr/spatial``, ...);
* evaluation: ``hilmd.evaluation.callback.EvaluationWriter`` (files and metrics of every validation
  and test) and ``hilmd.callbacks.PredictionPictures`` (pictures, to W&B too);
* the model summary without Lightning's FLOPs column of zeros, with the trainable / frozen
  parameters of each part (``hilmd.callbacks``); no ``--optimizer`` / ``--lr_scheduler`` (HiLMD's own
  AdamW and schedule are the paper's); torch threads = the cores the loader's workers leave;
* a command composing ``configs/scale/smoke.yaml`` or ``tiny.yaml`` runs under the kernel pin
  (``hilmd.machine``: ATen / MKL / oneDNN at AVX2, 2 threads; ``python -m hilmd.cli`` restarts itself
  once with it, ``HILMD_KERNEL_PIN=off`` turns it off; a resume or test on a run's own config takes
  the pin that run recorded), and ``run_info.json`` records the machine;
* ``--test_after_fit=true`` tests the final weights in the same process after ``fit`` (one process
  start per sweep cell);
* with ``--ckpt_path``, the command line's model settings win over the checkpoint's saved
  hyperparameters (Lightning's CLI does it the other way round, silently), and a warning names
  every setting where the two differ.
"""

from __future__ import annotations

import json
import os
import sys
import time
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

from hilmd.env import project_root, setup_environment

setup_environment()
if __name__ == "__main__":   # `python -m hilmd.cli` at a smoke / tiny scale: restart once with the kernel pin
    import sys

    from hilmd.machine import cli_env, reexec_pinned, scale_of_argv

    reexec_pinned(scale_of_argv(sys.argv[1:]), "hilmd.cli", env=cli_env(sys.argv[1:]))

from lightning.pytorch import Callback, LightningModule, Trainer  # noqa: E402
from lightning.pytorch.callbacks import LearningRateMonitor, ModelCheckpoint  # noqa: E402
from lightning.pytorch.cli import LightningArgumentParser, LightningCLI, SaveConfigCallback  # noqa: E402
from lightning.pytorch.loggers import CSVLogger, WandbLogger  # noqa: E402

from hilmd.runinfo import parameter_split, run_info  # noqa: E402

RUN_DIR_ENV = "HILMD_RUN_DIR"


@dataclass
class WandbSettings:
    """W&B logging. ``mode: null`` takes ``$WANDB_MODE`` (``offline`` unless set)."""

    mode: Literal["online", "offline", "disabled"] | None = None
    project: str = "hilmd"
    entity: str | None = None
    group: str | None = None
    name: str | None = None
    tags: list[str] = field(default_factory=list)


RUN_FILES = ("config.yaml", "run_info.json")  # a directory holding one of these holds a run
_exported_run_dir: str | None = None  # the $HILMD_RUN_DIR this process set (for its DDP children)


def _is_child_rank() -> bool:
    """A DDP process other than rank 0 (Lightning's relaunch or torchrun set these)."""
    return any(int(os.environ.get(k, "0") or 0) > 0 for k in ("LOCAL_RANK", "RANK", "NODE_RANK"))


def default_run_dir() -> Path:
    """A fresh run directory, shared by all ranks of one launch (through ``$HILMD_RUN_DIR``).

    ``$HILMD_RUN_DIR`` set by the user (or by rank 0 for its DDP children) is used as is; the value
    this process exported for an earlier run (a second in-process run: the tuner, tests) is not."""
    env = os.environ.get(RUN_DIR_ENV)
    if env and (env != _exported_run_dir or _is_child_rank()):
        return Path(env)
    stamp = time.strftime("%Y%m%d-%H%M%S", time.gmtime())
    return project_root() / "results" / "runs" / f"{stamp}-{os.getpid()}"


def holds_run(path: Path) -> bool:
    return any((path / name).exists() for name in RUN_FILES)


def run_started(path: Path) -> bool:
    """Whether the run in ``path`` got past its start-up: a checkpoint, a logged row, or metrics.
    A directory a start-up failure left (config.yaml and run_info.json, nothing trained) has none."""
    ckpts = path / "checkpoints"
    if ckpts.is_dir() and any(p.is_file() for p in ckpts.iterdir()):
        return True
    if any((path / f"{s}_metrics.json").exists() for s in ("val", "test")):
        return True
    metrics = path / "csv" / "metrics.csv"
    if metrics.is_file():
        with open(metrics) as f:
            return sum(1 for line in f if line.strip()) > 1   # a header and a row
    return False


def _recorded_run_dir(run: Path) -> Path | None:
    """The ``run_dir`` a run's own ``config.yaml`` recorded (where it was when it ran), if any."""
    import yaml

    try:
        recorded = yaml.safe_load((run / "config.yaml").read_text()).get("run_dir")
    except (OSError, ValueError, AttributeError, yaml.YAMLError):
        return None
    return Path(recorded).resolve() if recorded else None


def _checkpoint_run(ckpt: Path | None) -> Path | None:
    """The run directory a checkpoint sits in (``<run>/checkpoints/<name>.ckpt``), if it is one."""
    if ckpt is None or ckpt.parent.name != "checkpoints" or not holds_run(ckpt.parent.parent):
        return None
    return ckpt.parent.parent


def resolve_run_dir(stage: str | None, given: str | None, ckpt_path: str | None = None) -> Path:
    """This run's own directory; never one that another run wrote.

    * ``fit``: ``given`` (or a fresh ``results/runs/<time>-<pid>``). A directory that already holds
      a run (``config.yaml`` / ``run_info.json``) is refused, except the resume of that same run:
      ``fit --ckpt_path`` with a checkpoint inside it.
    * ``validate`` / ``test`` / ``predict``: ``given`` when it holds no run yet; when it does (the
      ``run_dir`` saved in a training run's ``config.yaml`` points there), a new sub-directory
      ``<run>/<stage>-<time>-<pid>/``, so the training run's files are never touched.

    DDP children (rank > 0) take rank 0's directory from ``$HILMD_RUN_DIR``.
    """
    if _is_child_rank() and os.environ.get(RUN_DIR_ENV):
        return Path(os.environ[RUN_DIR_ENV]).resolve()
    run_dir = Path(given).resolve() if given else default_run_dir().resolve()
    ckpt = Path(ckpt_path).resolve() if ckpt_path and ckpt_path not in ("last", "best", "hpc") else None
    if stage in (None, "fit") and ckpt is not None:
        home = _checkpoint_run(ckpt)
        if home is not None and home != run_dir and _recorded_run_dir(home) == run_dir:
            # a run that was moved (or copied): its config names where it was; resume where it is now
            warnings.warn(f"resuming the run in {home} (the directory of --ckpt_path {ckpt}), not in {run_dir} "
                          f"(its config's run_dir, where it was before it moved)", stacklevel=2)
            return home
    if not holds_run(run_dir) or _is_child_rank():   # (rank 0 checked it; its config.yaml may be there)
        return run_dir
    found = ", ".join(n for n in RUN_FILES if (run_dir / n).exists())
    if stage in (None, "fit"):
        if ckpt_path == "last" or (ckpt is not None and ckpt.is_relative_to(run_dir)):
            return run_dir   # resuming this run into its own directory
        from hilmd.rundir import RunLock

        if not run_started(run_dir) and not RunLock(run_dir).busy():
            # a start-up failure's leftovers (nothing trained, no live process): the corrected rerun goes there
            warnings.warn(f"--run_dir {run_dir}: the run there stopped before its first step; this run "
                          f"replaces its {found}", stacklevel=2)
            return run_dir
        raise SystemExit(
            f"error: --run_dir {run_dir} already holds another run ({found}); a run never overwrites "
            f"another. Pass a new --run_dir (or --run_dir=null for a fresh results/runs/<time>-<pid>), "
            f"or resume that run with fit --ckpt_path {run_dir}/checkpoints/<checkpoint>.ckpt"
            + (f" (--ckpt_path {ckpt} is in another run's directory, {ckpt.parent.parent})" if ckpt else ""))
    stamp = time.strftime("%Y%m%d-%H%M%S", time.gmtime())
    sub = run_dir / f"{stage}-{stamp}-{os.getpid()}"
    n = 1
    while sub.exists():
        n += 1
        sub = run_dir / f"{stage}-{stamp}-{os.getpid()}-{n}"
    return sub


def parameter_counts(module: LightningModule) -> dict[str, int]:
    """The model's own per-part report when it has one, else trainable / frozen totals."""
    if hasattr(module, "parameter_counts"):
        counts = dict(module.parameter_counts())
    else:
        counts = {}
    trainable, frozen = parameter_split(module)
    counts.setdefault("trainable", trainable)
    counts.setdefault("frozen", frozen)
    return counts


class RunRecord(SaveConfigCallback):
    """Writes ``config.yaml`` and ``run_info.json`` into the run's own directory (rank 0)."""

    def __init__(self, parser, config, **kwargs):
        kwargs.update(save_to_log_dir=False, overwrite=True)
        super().__init__(parser, config, **kwargs)

    def save_config(self, trainer: Trainer, pl_module: LightningModule, stage: str) -> None:
        run_dir = Path(trainer.default_root_dir)
        run_dir.mkdir(parents=True, exist_ok=True)
        config_path = run_dir / self.config_filename
        with warnings.catch_warnings():  # keep null values: the saved config must be complete
            warnings.simplefilter("ignore")
            self.parser.save(self.config, str(config_path), skip_none=False, overwrite=True, multifile=False)
        counts = parameter_counts(pl_module)
        seed = self.config.get("seed_everything")
        info = run_info(stage=stage, seed=seed, run_dir=str(run_dir), parameters=counts)
        (run_dir / "run_info.json").write_text(json.dumps(info, indent=2, default=str) + "\n")
        hparams = {f"params/{k}": v for k, v in counts.items()}
        hparams.update(seed=seed, git_commit=info["git"]["commit"])
        for logger in trainer.loggers:
            logger.log_hyperparams(hparams)
            if isinstance(logger, WandbLogger):
                experiment = logger.experiment
                resolved = self.parser.dump(self.config, format="json")
                experiment.config.update({"resolved_config": resolved, **wandb_config(json.loads(resolved))},
                                         allow_val_change=True)
                _save_to_wandb(experiment, run_dir, config_path)


WANDB_CONFIG_NAME = "lightning_config.yaml"  # W&B keeps its own run config as config.yaml in a run's files


def _save_to_wandb(experiment, run_dir: Path, config_path: Path) -> None:
    """The resolved config and the run record into the W&B run's files: the config as
    ``lightning_config.yaml`` (a copy under ``<run_dir>/wandb_files/``), since ``config.yaml`` is the
    name W&B gives its own record of ``run.config``."""
    import shutil

    staged = run_dir / "wandb_files"
    staged.mkdir(exist_ok=True)
    shutil.copyfile(config_path, staged / WANDB_CONFIG_NAME)
    shutil.copyfile(run_dir / "run_info.json", staged / "run_info.json")
    for name in (WANDB_CONFIG_NAME, "run_info.json"):
        experiment.save(str(staged / name), base_path=str(staged), policy="now")


class FinalCheckpoint(Callback):
    """``<run_dir>/checkpoints/final.ckpt`` when fit ends, wherever in an epoch that is (max_steps)."""

    def on_train_end(self, trainer: Trainer, pl_module: LightningModule) -> None:
        if trainer.state.stage is not None and not trainer.interrupted:
            trainer.save_checkpoint(str(Path(trainer.default_root_dir) / "checkpoints" / "final.ckpt"))


class ExactKeysParser(LightningArgumentParser):
    """Exact keys only: argparse's prefix matching (``allow_abbrev``) would take
    ``--model.init_args.spatial.num_p_adapter=2`` for ``num_p_adapters`` -- a typo in a sweep would
    silently become another setting. jsonargparse builds the parsers of nested classes (the model's
    ``init_args``) with the parser's own class, so they inherit this default."""

    def __init__(self, *args, **kwargs):
        kwargs.setdefault("allow_abbrev", False)
        super().__init__(*args, **kwargs)


class HiLMDCLI(LightningCLI):
    def __init__(self, *args, **kwargs):
        kwargs.setdefault("save_config_callback", RunRecord)
        kwargs.setdefault("seed_everything_default", 0)
        kwargs.setdefault("subclass_mode_model", True)
        kwargs.setdefault("subclass_mode_data", True)
        kwargs.setdefault("parser_class", ExactKeysParser)
        # no --optimizer / --lr_scheduler: they would silently replace HiLMD's configure_optimizers
        # (the paper's AdamW with two learning rates and its cosine schedule)
        kwargs.setdefault("auto_configure_optimizers", False)
        from hilmd.config_check import ConfigError, check_config_files

        argv = kwargs.get("args")
        argv = sys.argv[1:] if argv is None else argv if isinstance(argv, (list, tuple)) else []
        try:
            check_config_files([str(a) for a in argv])
        except ConfigError as e:
            raise SystemExit(f"error: {e}") from None
        self._run_lock = None
        try:
            super().__init__(*args, **kwargs)
        finally:   # the run (a subcommand) ran inside; its directory is free again
            if self._run_lock is not None:
                self._run_lock.release()

    # -- parser settings: checkpoints read as data ---------------------------------------------
    def _prepare_subcommand_parser(self, klass, subcommand: str, **kwargs):
        parser = super()._prepare_subcommand_parser(klass, subcommand, **kwargs)
        if "weights_only" in self._subcommand_method_arguments.get(subcommand, []):
            # a checkpoint is read as tensors and plain containers: nothing in it runs (HiLMD's own
            # checkpoints hold nothing else); Lightning's default would leave it to torch
            parser.set_defaults(weights_only=True)
        return parser

    def add_arguments_to_parser(self, parser) -> None:
        parser.add_argument("--run_dir", type=str | None, default=None, help="this run's own directory")
        parser.add_argument("--checkpoint_every", type=int, default=100,
                            help="fit: <run_dir>/checkpoints/last.ckpt every N optimizer steps, to resume with "
                                 "--ckpt_path (0: off; a trainer config's own ModelCheckpoint with save_last, "
                                 "e.g. configs/trainer/*.yaml, takes its place)")
        parser.add_argument("--test_after_fit", type=bool, default=False, help="test the final weights after fit")
        parser.add_argument("--wandb", type=WandbSettings, default=WandbSettings(), help="W&B logging")

    # -- a checkpoint's hyperparameters ---------------------------------------------------------
    def _parse_ckpt_path(self) -> None:
        """With ``--ckpt_path``, Lightning replaces the model's whole config by the hyperparameters
        saved in the checkpoint, over whatever the command line says: ``test --ckpt_path C
        --model.init_args.generation.num_beams=5`` would decode greedily without a word. Here the
        command line wins; the checkpoint's hyperparameters are used only when the command line gives
        no model (``--config`` or ``--model``), and every key where the two differ is named in a
        warning. (A checkpoint whose trainable weights do not fit the model fails when it is loaded.)
        """
        sub = self.config.get("subcommand")
        model = self.config[sub].get("model") if sub else None
        if not model or not model.get("class_path"):
            return super()._parse_ckpt_path()
        ckpt_path = self.config[sub].get("ckpt_path")
        if not ckpt_path or not Path(ckpt_path).is_file():
            return None
        import torch

        # only the hyperparameters are read: mapped, the weights and optimizer states stay on disk
        saved = torch.load(ckpt_path, weights_only=True, map_location="cpu", mmap=True).get("hyper_parameters", {})
        saved = {k: v for k, v in saved.items() if not k.startswith("_")}
        given = model.get("init_args")
        given = given.as_dict() if hasattr(given, "as_dict") else dict(given or {})
        differ = _differences(saved, given)
        if differ:
            warnings.warn(f"{ckpt_path}: the command line's model settings differ from the checkpoint's "
                          f"hyperparameters and are used: " + "; ".join(differ), stacklevel=2)
        return None

    # -- run directory and loggers --------------------------------------------------------------
    def _cfg(self):
        return self.config[self.subcommand] if self.subcommand else self.config

    def before_instantiate_classes(self) -> None:
        global _exported_run_dir
        from hilmd.config_check import ConfigError, check_config

        cfg = self._cfg()
        try:   # before the run directory, the data module or the model exist
            check_config(cfg)
        except ConfigError as e:
            raise SystemExit(f"error: {e}") from None
        run_dir = resolve_run_dir(self.subcommand, cfg.get("run_dir"), cfg.get("ckpt_path"))
        cfg["run_dir"] = str(run_dir)
        os.environ[RUN_DIR_ENV] = _exported_run_dir = str(run_dir)  # DDP children re-launched by Lightning inherit it
        cfg["trainer"]["default_root_dir"] = str(run_dir)
        from hilmd.scaleout import resolve_num_nodes

        try:   # beyond one node: the count srun / torchrun --nnodes started
            cfg["trainer"]["num_nodes"] = resolve_num_nodes(cfg["trainer"].get("num_nodes"))
        except ValueError as e:
            raise SystemExit(f"error: {e}") from None
        self.run_dir = run_dir
        if self.subcommand is not None and not _is_child_rank():
            from hilmd.rundir import RunLock

            self._run_lock = RunLock(run_dir).acquire()   # one run per directory, held for the run's life

    def _loggers(self) -> list:
        cfg = self._cfg()
        settings = cfg.get("wandb")
        get = (lambda k, d=None: getattr(settings, k, d)) if not isinstance(settings, dict) else settings.get
        mode = get("mode") or os.environ.get("WANDB_MODE", "offline")
        loggers: list = [_csv_logger(self.run_dir, cfg.get("ckpt_path") if self.subcommand == "fit" else None)]
        if mode != "disabled":
            os.environ["WANDB_DIR"] = str(self.run_dir)
            loggers.append(
                WandbLogger(
                    save_dir=str(self.run_dir),
                    dir=str(self.run_dir),
                    project=get("project", "hilmd"),
                    entity=get("entity"),
                    group=get("group"),
                    name=get("name") or self.run_dir.name,
                    tags=list(get("tags") or []),
                    mode=mode,
                )
            )
        return loggers

    def instantiate_classes(self) -> None:
        super().instantiate_classes()
        size_torch_threads(getattr(self.datamodule, "num_workers", 0))

    def instantiate_trainer(self, **kwargs) -> Trainer:
        trainer_cfg = self._get(self.config_init, "trainer", default={})
        if trainer_cfg.get("logger") in (None, True):
            kwargs.setdefault("logger", self._loggers())
        trainer = super().instantiate_trainer(**kwargs)
        from hilmd.rundir import use_atomic_checkpoints

        use_atomic_checkpoints(trainer)   # checkpoints: temporary file beside the target, fsync, rename
        trainer.callbacks.extend(self._extra_callbacks())
        if self.subcommand == "fit":
            _add_periodic_checkpoint(trainer, int(self._cfg().get("checkpoint_every") or 0))
            if trainer.loggers:
                trainer.callbacks.append(LearningRateMonitor(logging_interval="step"))  # lr/mllm, lr/spatial, ...
        honest_summary(trainer)
        # Checkpoints live in the run directory (not under the first logger's folder).
        for cb in trainer.checkpoint_callbacks:
            if isinstance(cb, ModelCheckpoint) and cb.dirpath is None:
                cb.dirpath = str(self.run_dir / "checkpoints")
        return trainer

    def _extra_callbacks(self) -> list[Callback]:
        """Evaluation files and metrics for validate / test (and fit's validations), pictures, the final
        checkpoint, the prediction writer. Without a subcommand (``build_cli(run=False)``: the tuner,
        ``load_run``) the evaluation files and metrics only."""
        from hilmd.callbacks import PredictionPictures, PredictionWriter
        from hilmd.evaluation.callback import EvaluationWriter

        if self.subcommand == "predict":
            return [PredictionWriter()]
        out: list[Callback] = [EvaluationWriter()]
        if self.subcommand is not None:
            out.append(PredictionPictures())
        if self.subcommand == "fit":
            out.append(FinalCheckpoint())
        return out

    def after_fit(self) -> None:
        if self._cfg().get("test_after_fit"):
            self.trainer.test(self.model, datamodule=self.datamodule)


def size_torch_threads(num_workers: int) -> int:
    """Torch threads of the main process = the cores the data loader's workers leave (each worker
    runs one torch thread, which is DataLoader's own setting, and one OpenCV thread). One worker and
    two torch threads on 2 cores oversubscribe them (measured: the loader took 40 ms a clip instead of
    11)), but never fewer than 2: with cached frames the workers idle after the first epoch, and one
    torch thread halved the tiny scale's training speed here (0.54 s a step against 0.26 s on 2 cores,
    a whole ablation-adapters cell 197 s against ~115 s), so on 2 cores the default stays.
    ``$OMP_NUM_THREADS`` set by the user wins."""
    import torch

    if os.environ.get("OMP_NUM_THREADS"):
        return torch.get_num_threads()
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)
    threads = min(torch.get_num_threads(), max(2, cores - int(num_workers or 0)))
    if threads != torch.get_num_threads():
        # Only when it changes: set_num_threads also sets MKL's and OpenMP's pools, whose own default
        # here is not torch's count, and that alone moves the last bits of every matmul (measured: the
        # tiny cells' step-10 loss 6.6256 instead of 6.6454 with torch.get_num_threads() == 2 both ways).
        torch.set_num_threads(threads)
    return threads


def honest_summary(trainer: Trainer) -> None:
    """Lightning's ModelSummary (FLOPs column of zeros) -> hilmd.callbacks.PartsSummary, same depth;
    its default rich bar -> hilmd.callbacks.StepsProgressBar (no "Epoch 3/-2" on a max_steps run)."""
    from lightning.pytorch.callbacks import ModelSummary, RichProgressBar

    from hilmd.callbacks import PartsSummary, StepsProgressBar

    for k, cb in enumerate(trainer.callbacks):
        if isinstance(cb, ModelSummary) and not isinstance(cb, PartsSummary):
            trainer.callbacks[k] = PartsSummary(max_depth=cb._max_depth)
        elif type(cb) is RichProgressBar:   # Lightning's default bar (not one the user configured)
            trainer.callbacks[k] = StepsProgressBar()


def wandb_config(config: dict) -> dict:
    """The data and trainer settings (and the seed) as flat W&B config keys: ``data.batch_size``,
    ``data.class_path``, ``trainer.max_steps``, ... (the model's come with its hyperparameters)."""
    out: dict = {}

    def flat(prefix: str, value) -> None:
        if isinstance(value, dict):
            if set(value) <= {"class_path", "init_args", "dict_kwargs"} and "class_path" in value:
                out[f"{prefix}.class_path"] = value["class_path"]
                value = {**(value.get("init_args") or {}), **(value.get("dict_kwargs") or {})}
            for k, v in value.items():
                flat(f"{prefix}.{k}", v)
        elif value is None or isinstance(value, (bool, int, float, str)):
            out[prefix] = value
        else:
            out[prefix] = json.dumps(value, default=str)

    for key in ("data", "trainer"):
        if isinstance(config.get(key), dict):
            flat(key, config[key])
    if "seed_everything" in config:
        out["seed_everything"] = config["seed_everything"]
    return out


def _differences(saved: dict, given: dict, prefix: str = "") -> list[str]:
    """'key: checkpoint -> command line' for every setting in ``saved`` that ``given`` sets otherwise."""
    out = []
    for key, value in saved.items():
        if key not in given:
            continue
        other = given[key]
        other = other.as_dict() if hasattr(other, "as_dict") else other
        if isinstance(value, dict) and isinstance(other, dict):
            out += _differences(value, other, f"{prefix}{key}.")
        elif value != other and not (isinstance(value, (list, tuple)) and list(value) == list(other or [])):
            out.append(f"{prefix}{key}: {value!r} -> {other!r}")
    return out


def _add_periodic_checkpoint(trainer: Trainer, every: int) -> None:
    """``--checkpoint_every N`` (default 100): ``checkpoints/last.ckpt`` after every N optimizer steps
    (mid-epoch too). A default, not a scale key: the sweep runner keys its cells on the overlays'
    contents, and runs shorter than N steps (the smoke scale) write none."""
    if every < 0:
        raise ValueError(f"--checkpoint_every must be >= 0, got {every}")
    if not every:
        return
    if any(isinstance(cb, ModelCheckpoint) and cb.save_last for cb in trainer.checkpoint_callbacks):
        return   # the trainer config's own periodic checkpoint (the paper scale: every 500 steps)
    trainer.callbacks.append(ResumeCheckpoint(every_n_train_steps=every, save_last=True, save_top_k=0))


class ResumeCheckpoint(ModelCheckpoint):
    """``last.ckpt`` every N steps (and at epoch ends); deleted when fit finishes and ``final.ckpt``,
    which holds the same state, is written (a sweep then keeps one checkpoint per cell, not two)."""

    def on_train_end(self, trainer: Trainer, pl_module: LightningModule) -> None:
        final = Path(trainer.default_root_dir) / "checkpoints" / "final.ckpt"
        if trainer.is_global_zero and not trainer.interrupted and final.is_file() and self.last_model_path:
            Path(self.last_model_path).unlink(missing_ok=True)


def _csv_logger(run_dir: Path, resume_from: str | None) -> CSVLogger:
    """The run's CSV logger, written to disk at every logged step (a killed run keeps its rows). When
    ``fit`` resumes from a checkpoint, ``metrics.csv`` keeps its rows from before the checkpoint's step
    (Lightning would delete the file) and the resumed run appends to them."""
    import csv

    logger = CSVLogger(save_dir=str(run_dir), name="csv", version="", flush_logs_every_n_steps=1)
    path = run_dir / "csv" / "metrics.csv"
    if not resume_from or not path.is_file() or not Path(resume_from).is_file():
        return logger
    import torch

    step = int(torch.load(resume_from, map_location="cpu", weights_only=True, mmap=True)["global_step"])
    with open(path, newline="") as f:
        rows = [r for r in csv.DictReader(f) if r.get("step") not in (None, "") and int(r["step"]) < step]
    from lightning.fabric.utilities.rank_zero import rank_zero_only

    if rank_zero_only.rank == 0:
        logger.experiment.metrics[:0] = rows   # the writer removed the file; its first save writes these first
    return logger


def build_cli(args: list[str] | None = None, run: bool = True) -> HiLMDCLI:
    """Programmatic entry (the tuner, tests): ``build_cli(["fit", "--config", ...])``."""
    return HiLMDCLI(args=args, run=run)


def load_run(run: str | Path, checkpoint: str = "final.ckpt", overrides: list[str] | None = None):
    """A run directory back as (model with its trained weights, in eval mode; its data module).

    ``run`` holds ``config.yaml`` and ``checkpoints/<checkpoint>`` (every CLI run and sweep cell
    does); ``overrides`` are extra ``--key=value`` arguments (e.g. ``--data.init_args.shuffle=false``).
    The data module shares the model's text processor and is not set up yet. Nothing is written
    into ``run``.
    """
    import tempfile

    import torch
    import yaml

    run = Path(run)
    config = yaml.safe_load((run / "config.yaml").read_text())
    for key in ("ckpt_path", "weights_only", "run_dir", "optimizer", "lr_scheduler", "test_after_fit",
                "checkpoint_every"):
        config.pop(key, None)
    before = os.environ.get(RUN_DIR_ENV)
    try:
        with tempfile.TemporaryDirectory() as scratch:
            cfg = Path(scratch) / "config.yaml"
            cfg.write_text(yaml.safe_dump(config))
            cli = build_cli(["--config", str(cfg), f"--run_dir={Path(scratch) / 'run'}", "--wandb.mode=disabled",
                             *(overrides or [])], run=False)
    finally:   # the CLI exports its (scratch) run directory for DDP children; a later run must not inherit it
        if before is None:
            os.environ.pop(RUN_DIR_ENV, None)
        else:
            os.environ[RUN_DIR_ENV] = before
    model, dm = cli.model, cli.datamodule
    ckpt = torch.load(run / "checkpoints" / checkpoint, map_location="cpu", weights_only=True)
    if hasattr(model, "on_load_checkpoint"):
        model.on_load_checkpoint(ckpt)   # e.g. HiLMD refuses frozen weights of another origin
    model.load_state_dict(ckpt["state_dict"])
    model.eval()
    dm.text_processor = model.text_processor
    return model, dm


def main() -> None:
    HiLMDCLI()


if __name__ == "__main__":
    main()
