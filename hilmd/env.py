"""Process-wide defaults: offline hubs, W&B offline with all of its folders inside the project.

Called once at the start of every entry point (CLI, sweep runner, tuner). Existing environment
variables win, so a user can still point W&B online or at another folder.
"""

from __future__ import annotations

import os
from pathlib import Path


def project_root() -> Path:
    """The folder generated files go under: ``$HILMD_HOME``, else the current directory."""
    return Path(os.environ.get("HILMD_HOME", os.getcwd())).resolve()


def setup_environment() -> None:
    root = project_root()
    wandb_root = root / "wandb"
    defaults = {
        # Nothing is fetched from a hub at run time: weights come from local paths.
        "HF_HUB_OFFLINE": "1",
        "TRANSFORMERS_OFFLINE": "1",
        "HF_HUB_DISABLE_TELEMETRY": "1",
        # W&B: offline by default (no account, no network); its caches stay in the project.
        "WANDB_MODE": "offline",
        "WANDB_DIR": str(wandb_root),
        "WANDB_CACHE_DIR": str(wandb_root / "cache"),
        "WANDB_CONFIG_DIR": str(wandb_root / "config"),
        "WANDB_DATA_DIR": str(wandb_root / "data"),
        "WANDB_ARTIFACT_DIR": str(wandb_root / "artifacts"),
        "WANDB_SILENT": "true",
        "TOKENIZERS_PARALLELISM": "false",
    }
    for key, value in defaults.items():
        os.environ.setdefault(key, value)
