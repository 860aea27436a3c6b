"""What every run records about itself: code version, package versions, machine (CPU, kernels, pin), seed."""

from __future__ import annotations

import importlib.metadata
import platform
import subprocess
import sys
from pathlib import Path

from hilmd.machine import machine_record

PACKAGES = (
    "torch", "lightning", "torchmetrics", "transformers", "tokenizers", "peft", "wandb", "optuna",
    "optuna-integration", "opencv-python-headless", "pycocoevalcap", "jsonargparse", "numpy",
)


def git_info(path: str | Path | None = None) -> dict:
    """Commit and dirty state of the checkout holding ``path`` (the package by default)."""
    cwd = Path(path) if path else Path(__file__).resolve().parent
    def git(*args: str) -> str | None:
        try:
            out = subprocess.run(["git", *args], cwd=cwd, capture_output=True, text=True, timeout=10)
        except (OSError, subprocess.TimeoutExpired):
            return None
        return out.stdout.strip() if out.returncode == 0 else None
    commit = git("rev-parse", "HEAD")
    status = git("status", "--porcelain", "--untracked-files=no")
    return {"commit": commit, "dirty": bool(status) if status is not None else None}


def package_versions(names: tuple[str, ...] = PACKAGES) -> dict[str, str | None]:
    versions: dict[str, str | None] = {}
    for name in names:
        try:
            versions[name] = importlib.metadata.version(name)
        except importlib.metadata.PackageNotFoundError:
            versions[name] = None
    return versions


def run_info(**extra) -> dict:
    import torch

    info = {
        "git": git_info(),
        "python": sys.version.split()[0],
        "packages": package_versions(),
        "platform": platform.platform(),
        "machine": platform.machine(),
        "cpu_count": __import__("os").cpu_count(),
        "torch_threads": torch.get_num_threads(),   # results can differ in the last bits between thread counts
        # CPU model, torch's CPU capability, MKL / oneDNN, the kernel pin, threads (hilmd.machine)
        "hardware": machine_record(),
        "cuda": torch.version.cuda if torch.cuda.is_available() else None,
        "gpus": [torch.cuda.get_device_name(i) for i in range(torch.cuda.device_count())],
        "argv": sys.argv,
    }
    info.update(extra)
    return info


def parameter_split(model) -> tuple[int, int]:
    """(trainable, frozen) parameters of a module, each tensor once (tied weights count once)."""
    seen, trainable, frozen = set(), 0, 0
    for p in model.parameters():
        if id(p) not in seen:
            seen.add(id(p))
            if p.requires_grad:
                trainable += p.numel()
            else:
                frozen += p.numel()
    return trainable, frozen
