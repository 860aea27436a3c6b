"""A callback for the resume tests: SIGKILLs its own process once, at a given optimizer step."""

from __future__ import annotations

import os
import signal
from pathlib import Path

from lightning.pytorch import Callback


class KillOnce(Callback):
    """Before the micro-batch that follows optimizer step ``step``, SIGKILL this process (no teardown,
    no final checkpoint), unless ``marker`` exists: the resumed run, started with the same config,
    trains on."""

    def __init__(self, step: int, marker: str):
        self.step, self.marker = int(step), Path(marker)

    def on_train_batch_start(self, trainer, pl_module, batch, batch_idx):
        if trainer.global_step >= self.step and not self.marker.exists():
            self.marker.write_text(str(trainer.global_step))
            os.kill(os.getpid(), signal.SIGKILL)
