"""Test-wide settings: offline hubs, W&B disabled, CPU only, no workers, every output in tmp_path."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]


def shared_path(*parts: str) -> Path:
    """A path under the shared folder: ``$HILMD_SHARED`` when set, else ``../shared`` beside the
    checkout. The one place the tests name it (module-level constants import this function)."""
    return Path(os.environ.get("HILMD_SHARED", REPO.parent / "shared"), *parts)


SHARED = shared_path()

os.environ["HF_HUB_OFFLINE"] = "1"
os.environ["TRANSFORMERS_OFFLINE"] = "1"
os.environ["WANDB_MODE"] = "disabled"
os.environ["WANDB_SILENT"] = "true"
os.environ["CUDA_VISIBLE_DEVICES"] = ""
os.environ["TOKENIZERS_PARALLELISM"] = "false"
os.environ["HILMD_NUM_WORKERS"] = "0"
os.environ.setdefault("PYTHONHASHSEED", "0")


@pytest.fixture(autouse=True)
def _isolated_outputs(tmp_path, monkeypatch):
    """Every generated file of a test (runs, W&B, HF caches) lands under its tmp_path."""
    monkeypatch.setenv("HILMD_HOME", str(tmp_path))
    monkeypatch.setenv("HF_HOME", str(tmp_path / "hf"))
    monkeypatch.setenv("WANDB_DIR", str(tmp_path / "wandb"))
    monkeypatch.setenv("WANDB_CACHE_DIR", str(tmp_path / "wandb" / "cache"))
    monkeypatch.setenv("WANDB_CONFIG_DIR", str(tmp_path / "wandb" / "config"))
    monkeypatch.setenv("WANDB_DATA_DIR", str(tmp_path / "wandb" / "data"))
    monkeypatch.setenv("MPLBACKEND", "Agg")
    monkeypatch.delenv("HILMD_RUN_DIR", raising=False)
    yield


@pytest.fixture
def shared_dir() -> Path:
    """``../shared`` (the design, the paper, the official annotations); skipped when absent."""
    if not SHARED.is_dir():
        pytest.skip(f"{SHARED} is absent (a user's clone has no ../shared)")
    return SHARED


@pytest.fixture
def official_val(shared_dir) -> Path:
    path = shared_dir / "data" / "drama-rolisp" / "val.json"
    if not path.is_file():
        pytest.skip(f"{path} is absent")
    return path
