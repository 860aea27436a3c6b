"""A Lightning callback for the DDP tests run through ``python -m hilmd.cli`` (imported by the CLI's
child processes from ``tests/`` on PYTHONPATH; not a test module).

At the first optimizer step it writes, per rank, the gradients the optimizer is about to apply
(after DDP's all-reduce and the accumulation) and the ids of the training samples each rank saw.
"""

from __future__ import annotations

import json
from pathlib import Path

import torch
from lightning.pytorch.callbacks import Callback


class GradProbe(Callback):
    def __init__(self, out: str):
        self.out = Path(out)
        self.ids: list = []
        self.done = False

    def on_train_batch_start(self, trainer, pl_module, batch, batch_idx):
        if not self.done:
            self.ids.extend(batch["id"])

    def on_before_optimizer_step(self, trainer, pl_module, optimizer):
        if self.done:
            return
        self.done = True
        self.out.mkdir(parents=True, exist_ok=True)
        grads = {n: p.grad.detach().clone() for n, p in pl_module.named_parameters() if p.grad is not None}
        r = trainer.global_rank
        torch.save(grads, self.out / f"rank{r}_grads.pt")
        (self.out / f"rank{r}_ids.json").write_text(json.dumps(
            {"ids": self.ids, "world_size": trainer.world_size, "accumulate": trainer.accumulate_grad_batches}))
