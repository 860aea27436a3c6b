"""The run directory's safety (``hilmd.rundir``): checkpoints are written atomically beside their
target (a full disk leaves no unreadable checkpoint), and one run holds a directory at a time."""

from __future__ import annotations

import errno
import os
from pathlib import Path

import pytest
import torch
from toy_lightning import toy_config

from hilmd import rundir
from hilmd.cli import build_cli

HERE = Path(__file__).resolve().parent


def _disk_full_after(n_ok: int):
    """A torch.save that writes n_ok files, then writes half of the next one and fails (ENOSPC)."""
    real, calls = torch.save, []

    def save(obj, f, *args, **kwargs):
        calls.append(1)
        if len(calls) <= n_ok:
            return real(obj, f, *args, **kwargs)
        f.write(b"PK\x03\x04 half a checkpoint")
        raise OSError(errno.ENOSPC, "No space left on device")

    return save


def _leftovers(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.iterdir() if p.name.endswith(".tmp"))


def test_a_failed_write_leaves_the_previous_checkpoint_and_no_temporary_file(tmp_path, monkeypatch):
    target = tmp_path / "checkpoints" / "last.ckpt"
    rundir.atomic_torch_save({"step": 1, "w": torch.ones(3)}, target)
    monkeypatch.setattr(rundir.torch, "save", _disk_full_after(0))
    with pytest.raises(OSError, match="No space left"):
        rundir.atomic_torch_save({"step": 2, "w": torch.zeros(3)}, target)
    with pytest.raises(OSError, match="No space left"):
        rundir.atomic_torch_save({"step": 2}, tmp_path / "checkpoints" / "final.ckpt")
    assert torch.load(target, weights_only=True)["step"] == 1          # the good one, untouched
    assert not (tmp_path / "checkpoints" / "final.ckpt").exists()
    assert _leftovers(target.parent) == []


def test_the_temporary_file_is_beside_the_target_and_renamed(tmp_path, monkeypatch):
    moves = []
    real = os.replace
    monkeypatch.setattr(rundir.os, "replace", lambda a, b: (moves.append((Path(a), Path(b))), real(a, b)))
    target = tmp_path / "run" / "final.ckpt"
    rundir.atomic_torch_save({"x": torch.arange(4)}, target)
    (src, dst), = moves
    assert src.parent == target.parent and dst == target and not src.exists()
    assert torch.equal(torch.load(target, weights_only=True)["x"], torch.arange(4))



def test_a_fit_that_runs_out_of_disk_leaves_only_readable_checkpoints(tmp_path, monkeypatch):
    base, run = toy_config(tmp_path, monkeypatch), tmp_path / "run"
    monkeypatch.setattr(rundir.torch, "save", _disk_full_after(1))    # last.ckpt at step 1, then the disk is full
    with pytest.raises(OSError, match="No space left"):
        build_cli(["fit", "--config", str(base), f"--run_dir={run}", "--wandb.mode=disabled", "--checkpoint_every=1"])
    ckpts = run / "checkpoints"
    assert sorted(p.name for p in ckpts.iterdir()) == ["last.ckpt"]
    assert torch.load(ckpts / "last.ckpt", weights_only=True)["global_step"] == 1


def test_the_cli_trainer_writes_checkpoints_atomically(tmp_path, monkeypatch):
    base = toy_config(tmp_path, monkeypatch)
    cli = build_cli(["--config", str(base), f"--run_dir={tmp_path / 'run'}", "--wandb.mode=disabled"], run=False)
    assert isinstance(cli.trainer.strategy.checkpoint_io, rundir.AtomicCheckpointIO)
