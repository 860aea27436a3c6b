"""Shared by the tests that run the CLI end to end or import a diagnostic (``diagnostics/``)."""

from __future__ import annotations

import importlib
from pathlib import Path
from types import ModuleType

ROOT = Path(__file__).resolve().parents[1]


def benchmark(name: str) -> ModuleType:
    """``diagnostics/<name>.py`` (the diagnostics package at the repository root)."""
    return importlib.import_module(f"diagnostics.{name}")


def fit(tmp_path: Path, monkeypatch, steps: int = 1, scale: str = "smoke", extra: tuple[str, ...] = ()
        ) -> tuple[Path, Path]:
    """A fit of ``steps`` steps at ``configs/scale/<scale>.yaml`` (W&B off, ``extra`` arguments last)
    -> (its benchmark root, its run directory)."""
    from hilmd.cli import build_cli

    monkeypatch.chdir(ROOT)
    data, run = tmp_path / "data", tmp_path / "fit"
    build_cli(["fit", "--config", "configs/hilmd.yaml", "--config", "configs/data/drama.yaml",
               "--config", f"configs/scale/{scale}.yaml", f"--run_dir={run}", f"--data.init_args.drama_root={data}",
               f"--trainer.max_steps={steps}", "--wandb.mode=disabled", *extra])
    return data, run


def fit_smoke(tmp_path: Path, monkeypatch, steps: int = 1) -> tuple[Path, Path]:
    """A smoke-scale fit of ``steps`` steps (W&B off) -> (its benchmark root, its run directory)."""
    return fit(tmp_path, monkeypatch, steps)
