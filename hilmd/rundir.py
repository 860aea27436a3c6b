"""The run directory's own safety: checkpoints written atomically beside their target, and one run
per directory at a time (a lock held for the run's life).

* ``AtomicCheckpointIO``: Lightning's ``TorchCheckpointIO`` stages a checkpoint in the system's
  temporary folder and moves it into place, which across file systems is a copy: a full disk leaves
  a truncated ``final.ckpt`` beside a good ``last.ckpt``. Here the checkpoint is written to a
  temporary file in the target's own directory, flushed and fsync'ed, and renamed over the target
  (``os.replace``, atomic on one file system); on any failure the temporary file is removed and the
  target is what it was before (absent, or the previous checkpoint).
* ``RunLock``: an exclusive ``fcntl`` lock on ``<run_dir>/.run.lock`` held while a run lives (fit,
  and each test / predict / validate sub-directory). A second process on the same directory is
  refused naming the holder's pid; the kernel releases the lock when the holder exits, killed or
  not, so a stale lock file never blocks a rerun.
"""

from __future__ import annotations

import contextlib
import errno
import fcntl
import os
import tempfile
from pathlib import Path
from typing import Any

import torch
from lightning.fabric.plugins.io.torch_io import TorchCheckpointIO

LOCK_FILE = ".run.lock"


def _fsync_dir(folder: Path) -> None:
    with contextlib.suppress(OSError):   # not every file system lets a directory be opened for fsync
        fd = os.open(folder, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)


def atomic_torch_save(obj: Any, path: str | os.PathLike) -> None:
    """``torch.save(obj, path)``: through a temporary file beside ``path``, fsync'ed, then renamed."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as f:
            torch.save(obj, f)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise
    _fsync_dir(path.parent)


class AtomicCheckpointIO(TorchCheckpointIO):
    """``TorchCheckpointIO`` whose ``save_checkpoint`` is ``atomic_torch_save`` (local paths)."""

    def save_checkpoint(self, checkpoint: dict[str, Any], path, storage_options: Any | None = None) -> None:
        if storage_options is not None or "://" in str(path):
            return super().save_checkpoint(checkpoint, path, storage_options)
        atomic_torch_save(checkpoint, path)


def use_atomic_checkpoints(trainer) -> None:
    """The trainer's default checkpoint writer -> ``AtomicCheckpointIO`` (one the user configured stays)."""
    if type(trainer.strategy.checkpoint_io) is TorchCheckpointIO:
        trainer.strategy.checkpoint_io = AtomicCheckpointIO()


class RunDirBusy(SystemExit):
    """Another live process holds the run directory."""


class RunLock:
    """An exclusive lock on ``<run_dir>/.run.lock`` for this process's run (see the module docstring)."""

    def __init__(self, run_dir: str | os.PathLike):
        self.run_dir = Path(run_dir)
        self.path = self.run_dir / LOCK_FILE
        self._fd: int | None = None

    def acquire(self) -> RunLock:
        if self._fd is not None:
            return self
        self.run_dir.mkdir(parents=True, exist_ok=True)
        fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError as e:
            holder = os.pread(fd, 64, 0).decode(errors="replace").strip() or "?"
            os.close(fd)
            if e.errno not in (errno.EAGAIN, errno.EACCES, errno.EWOULDBLOCK):
                raise
            raise RunDirBusy(f"error: --run_dir {self.run_dir} is in use by a running process (pid {holder}, "
                             f"{self.path}); one run per directory: wait for it to end, or pass another "
                             f"--run_dir") from None
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"{os.getpid()}\n".encode(), 0)
        self._fd = fd
        return self

    def release(self) -> None:
        if self._fd is None:
            return
        fd, self._fd = self._fd, None
        with contextlib.suppress(OSError):
            os.ftruncate(fd, 0)
        os.close(fd)   # closing the descriptor releases the lock

    def busy(self) -> bool:
        """Whether another live process holds the lock (without taking it)."""
        if not self.path.exists():
            return False
        fd = os.open(self.path, os.O_RDONLY)
        try:
            fcntl.flock(fd, fcntl.LOCK_SH | fcntl.LOCK_NB)
        except OSError:
            return True
        finally:
            os.close(fd)   # (releases the probe's own lock)
        return False

    @property
    def held(self) -> bool:
        return self._fd is not None

    def __enter__(self) -> RunLock:
        return self.acquire()

    def __exit__(self, *exc) -> None:
        self.release()
