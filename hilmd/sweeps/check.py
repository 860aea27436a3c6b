"""Preflight of a sweep: every cell's config resolved and its model built on the meta device, in seconds.

    python -m hilmd.sweep check sweeps/<name>.yaml [--scale smoke|tiny|paper] [--only ROW ...]
    make check-sweeps SCALE=paper                       # every sweep file

For each cell of the grid (seed 0) this takes the exact command line the runner would run
(``Sweep.cells`` / ``Cell.cli_args``), resolves it through the CLI's own LightningCLI parser in
process without instantiating anything (so a misspelt key or a value of the wrong type fails here,
naming the key), rewrites every weights path into the architecture's random config
(``hilmd.profiling.meta.without_weights``: paper checkpoints and stage-0 folders alike, built or not), builds
the model through the ``HiLMD`` constructor under ``torch.device("meta")``, runs one training
forward pass on a meta batch of the cell's data shapes (video size, frames, HR size and frames,
the per-device batch), and estimates the training memory per device the way ``hilmd.profile``
does. It prints one line per cell::

    [check] ablation-generator | ADAPT | trainable 85.3M | frozen 1091.3M | 21.4 GB/GPU (batch 8) | OK

or the error with the key that caused it, and returns non-zero when a cell fails. Config keys the
architecture does not know (e.g. ``spatial.config.widths`` of the paper's CNN inherited by a
ResNet-50 row) are errors too: the model would silently ignore them.

The sweep runner calls :func:`check_sweep` before its first cell.
"""

from __future__ import annotations

import json
import time
import traceback
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch

from hilmd.runinfo import parameter_split
from hilmd.sweeps.resolve import GROUPS, ConfigError, _key_in, resolve  # noqa: F401 (GROUPS: importable here as before)
from hilmd.sweeps.spec import Cell, Sweep

# which settings group a failing part belongs to: the innermost hilmd/model/<file>.py frame decides
_FILES = {
    "vision.py": "vision",
    "st_adapter.py": "vision",
    "hrs_encoder.py": "spatial",
    "p_adapter.py": "spatial",
    "projection.py": "projection",
    "llm.py": "llm",
    "tokenizer.py": "llm",
    "detector.py": "detector",
    "loss.py": "loss",
}


@dataclass
class CellCheck:
    label: str
    ok: bool
    trainable: int = 0
    frozen: int = 0
    memory_gb: float | None = None
    batch_size: int | None = None
    error: str | None = None
    key: str | None = None  # the config key the error names, when known
    seconds: float = 0.0

    def line(self, sweep: str) -> str:
        head = f"[check] {sweep} | {self.label}"
        if not self.ok:
            where = f" ({self.key})" if self.key else ""
            return f"{head} | ERROR{where}: {self.error}"
        mem = (
            f"{self.memory_gb:.1f} GB/GPU (batch {self.batch_size})"
            if self.memory_gb is not None
            else "memory n/a"
        )
        return (
            f"{head} | trainable {self.trainable / 1e6:.1f}M | frozen {self.frozen / 1e6:.1f}M | {mem} | OK"
        )


# -- config keys an architecture does not know ---------------------------------------------------------
def unknown_config_keys(init_args: dict[str, Any]) -> list[tuple[str, list[str], str]]:
    """(key, unknown sub-keys, what reads them) for every random-config dict of ``init_args`` whose
    keys the config class does not define (a key inherited from another architecture)."""
    out = []
    vision, spatial = init_args.get("vision") or {}, init_args.get("spatial") or {}
    projection, llm = init_args.get("projection") or {}, init_args.get("llm") or {}
    if vision.get("config") and not vision.get("pretrained"):
        from hilmd.model.vision import VISION_TOWERS

        _check_keys(out, VISION_TOWERS, vision.get("kind", _default("VisionSettings", "kind")),
                    "model.init_args.vision.config", vision["config"])
    if spatial.get("enabled", True) and spatial.get("config") and not spatial.get("pretrained"):
        from hilmd.model.hrs_encoder import BACKBONES

        _check_keys(out, BACKBONES, spatial.get("encoder", _default("SpatialSettings", "encoder")),
                    "model.init_args.spatial.config", spatial["config"])
    if projection.get("config") and not projection.get("pretrained"):
        from hilmd.model.projection import PROJECTIONS

        _check_keys(out, PROJECTIONS, projection.get("type", _default("ProjectionSettings", "type")),
                    "model.init_args.projection.config", projection["config"])
    if llm.get("config") and not llm.get("pretrained"):
        from transformers import CONFIG_MAPPING

        model_type = llm["config"].get("model_type", "llama")
        if model_type in CONFIG_MAPPING:
            cls = CONFIG_MAPPING[model_type]
            out.append(
                ("model.init_args.llm.config", _unknown(cls, llm["config"], {"model_type"}), cls.__name__)
            )
    return [(k, bad, what) for k, bad, what in out if bad]


def _default(settings_class: str, field: str) -> str:
    from hilmd.model import settings

    return getattr(getattr(settings, settings_class)(), field)


def _check_keys(out: list, registry, name: str, key: str, config: dict) -> None:
    """The keys of ``config`` the spec of ``registry[name]`` does not accept, appended to ``out``
    (a part whose spec names no config reader is not checked; an unknown name the model refuses)."""
    if name not in registry or registry.get(name).config is None:
        return
    reader = registry.get(name).config
    accepted = reader.load()
    if isinstance(accepted, type):
        bad, what = _unknown(accepted, config), accepted.__name__
    else:
        bad, what = sorted(set(config) - set(accepted)), reader.name
    out.append((key, bad, f"{what} ({registry.kind} {name})"))


def _known(cls) -> set[str]:
    import inspect

    keys = set(cls().to_dict())
    keys |= {p for p in inspect.signature(cls.__init__).parameters if p not in ("self", "kwargs")}
    keys |= set(getattr(cls, "attribute_map", {}) or {})
    return keys


def _unknown(cls, config: dict, extra: set[str] = frozenset()) -> list[str]:
    return sorted(set(config) - _known(cls) - set(extra))


# -- one cell ----------------------------------------------------------------------------------------
def _group_of(exc: BaseException) -> str | None:
    group = None
    for frame in traceback.extract_tb(exc.__traceback__):
        path = Path(frame.filename)
        if path.parent.name == "model" and path.name in _FILES:
            group = _FILES[path.name]
    return f"model.init_args.{group}" if group else None


def data_shapes(config: dict[str, Any]) -> dict[str, Any]:
    d = (config.get("data") or {}).get("init_args") or {}
    return {k: d.get(k) for k in ("video_size", "num_frames", "hr_size", "num_hr_frames", "batch_size")}


def check_config(config: dict[str, Any], label: str = "", cache: dict | None = None) -> CellCheck:
    """Build the resolved config's model on meta, run a training forward pass, estimate its memory."""
    from hilmd.profiling.meta import UnknownWeights, build_meta, without_weights

    start = time.monotonic()
    model_cfg = config.get("model") or {}
    init_args = dict(model_cfg.get("init_args") or {})
    shapes = data_shapes(config)
    batch = int(shapes.get("batch_size") or 1)
    blob = json.dumps([model_cfg, shapes], sort_keys=True, default=str)
    if cache is not None and blob in cache:
        hit = cache[blob]
        return CellCheck(
            label, hit.ok, hit.trainable, hit.frozen, hit.memory_gb, hit.batch_size, hit.error, hit.key, 0.0
        )
    try:
        for key, bad, what in unknown_config_keys(init_args):
            raise ConfigError(
                f"{bad} are not settings of {what}: the model would ignore them "
                "(inherited from another architecture?)",
                key,
            )
        try:
            init_args, _ = without_weights(init_args)
        except UnknownWeights as err:
            raise ConfigError(str(err), str(err).split(":", 1)[0]) from None
        try:
            model = build_meta(init_args, model_cfg.get("class_path", "hilmd.model.HiLMD"), rewrite=False)
        except Exception as err:
            raise ConfigError(f"{type(err).__name__}: {err}", _key_in(str(err)) or _group_of(err)) from None
        from hilmd.profiling.memory import memory_estimate

        trainable, frozen = parameter_split(model)
        half = sorted(
            {
                n
                for n, p in model.named_parameters()
                if p.requires_grad and p.dtype in (torch.float16, torch.bfloat16)
            }
        )
        if half:
            raise ConfigError(
                f"{len(half)} trainable parameters in half precision (e.g. {half[0]}): AdamW would "
                "update them in float16 / bfloat16",
                _owner_key(half[0]),
            )
        try:
            mem = memory_estimate(model, _batch(model, shapes, batch))
        except Exception as err:
            raise ConfigError(
                f"forward pass with the data's shapes {shapes}: {type(err).__name__}: {err}",
                " / ".join(k for k in ("data.init_args", _group_of(err)) if k),
            ) from None
        result = CellCheck(label, True, trainable, frozen, round(mem["train_memory_gb"], 2), batch)
    except ConfigError as err:
        result = CellCheck(label, False, error=str(err), key=err.key)
    result.seconds = time.monotonic() - start
    if cache is not None:
        cache[blob] = result
    return result


def _owner_key(param: str) -> str:
    """The settings group that owns a parameter name (``llm.model...`` -> model.init_args.llm.dtype)."""
    if param.startswith("llm."):
        return "model.init_args.llm.dtype"
    return "model.init_args." + param.split(".")[0]


def _batch(model, shapes: dict, batch_size: int) -> dict:
    from hilmd.profiling.meta import example_batch

    return example_batch(
        model,
        batch_size,
        hr_size=shapes.get("hr_size") or 1000,
        num_hr_frames=shapes.get("num_hr_frames") or 1,
        video_size=shapes.get("video_size"),
        num_frames=shapes.get("num_frames"),
    )


def check_cell(sweep: Sweep, cell: Cell, cache: dict | None = None) -> CellCheck:
    args = cell.cli_args(sweep.scale_config(cell.scale))
    start = time.monotonic()
    try:
        config = resolve(args, sweep.root)
    except ConfigError as err:
        return CellCheck(cell.label, False, error=str(err), key=err.key, seconds=time.monotonic() - start)
    return check_config(config, cell.label, cache)


def check_sweep(
    sweep: Sweep, scale: str, only: list[str] | None = None, log=print, cache: dict | None = None
) -> list[CellCheck]:
    """Check every cell of ``sweep`` at ``scale`` (seed 0), one printed line each."""
    from hilmd.env import setup_environment

    setup_environment()
    cache = {} if cache is None else cache
    results = []
    for cell in sweep.cells(scale, [0], only):
        res = check_cell(sweep, cell, cache)
        log(res.line(sweep.name))
        results.append(res)
    return results


def check_files(paths: list[Path], scale: str, only: list[str] | None = None, log=print) -> int:
    """``python -m hilmd.sweep check``: every cell of every sweep file; 1 when any cell fails."""
    from hilmd.sweeps.spec import SweepError, load_sweep

    start, cache, failed, total = time.monotonic(), {}, [], 0
    for path in paths:
        try:
            sweep = load_sweep(path)
        except (SweepError, OSError) as err:
            log(f"[check] {path}: ERROR: {err}")
            failed.append(str(path))
            continue
        try:
            results = check_sweep(sweep, scale, only, log, cache)
        except SweepError as err:
            log(f"[check] {sweep.name}: ERROR: {err}")
            failed.append(sweep.name)
            continue
        total += len(results)
        failed += [f"{sweep.name} | {r.label}" for r in results if not r.ok]
    log(
        f"[check] {total} cell(s) at scale {scale} in {time.monotonic() - start:.0f}s: "
        + (f"{len(failed)} failed" if failed else "all OK")
    )
    return 1 if failed else 0


def preflight(sweep: Sweep, scale: str, only: list[str] | None = None, log=print) -> None:
    """The sweep runner's first step: raise ``SweepError`` (naming the rows) when a cell fails the check."""
    from hilmd.sweeps.spec import SweepError

    start = time.monotonic()
    log(f"[sweep] {sweep.name}: preflight of every cell at scale {scale} (python -m hilmd.sweep check)")
    bad = [r for r in check_sweep(sweep, scale, only, log) if not r.ok]
    if bad:
        raise SweepError(
            f"{sweep.name}: {len(bad)} cell(s) fail the preflight check, nothing was run: "
            + "; ".join(f"{r.label}: {r.key or r.error}" for r in bad)
        )
    log(f"[sweep] preflight OK in {time.monotonic() - start:.0f}s")
