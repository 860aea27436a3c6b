"""The paper's optimisation: AdamW with two learning rates, a cosine schedule with optional warmup.

``param_groups`` splits the trainable parameters of each of HiLMD's groups (``mllm``: ST-Adapters,
projection, LoRA / new tokens / decoder; ``spatial``: HRS encoder, P-Adapters, detector head) into
a decayed part (matrices) and an undecayed one (biases, norms, alpha, scale embeddings).

``build_scheduler``: step-wise factor of the base learning rate

* warmup (``warmup_steps`` = W > 0): ``(s + 1) / W`` for steps s < W (torch's ``LinearLR``; the first
  step already trains, at lr / W);
* then ``cosine``: transformers' ``get_cosine_with_min_lr_schedule_with_warmup`` over the T - W
  remaining steps, from 1 down to ``min_lr_ratio`` at step T (T = ``optim.max_steps``, else the
  trainer's ``estimated_stepping_batches``); steps past T stay at ``min_lr_ratio``;
* or ``constant``: 1 after the warmup.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import torch
from torch import nn
from torch.optim.lr_scheduler import ConstantLR, LinearLR, LRScheduler, SequentialLR

from .settings import OptimSettings

SCHEDULERS = ("cosine", "constant")


def param_groups(groups: Mapping[str, Sequence[tuple[str, nn.Parameter]]], o: OptimSettings) -> list[dict]:
    """AdamW parameter groups: per HiLMD group (``mllm`` | ``spatial``) a decayed and a ``_no_decay`` one."""
    lrs = {"mllm": o.lr_mllm, "spatial": o.lr_spatial}
    out = []
    for group, params in groups.items():
        if group not in lrs:
            raise KeyError(f"parameter group {group!r} has no learning rate (known: {sorted(lrs)})")
        decay = [p for _, p in params if p.ndim >= 2]
        no_decay = [p for _, p in params if p.ndim < 2]     # biases, norms, alpha, scale embeddings
        for ps, wd, suffix in ((decay, o.weight_decay, ""), (no_decay, 0.0, "_no_decay")):
            if ps:
                out.append({"params": ps, "lr": lrs[group], "weight_decay": wd, "name": group + suffix})
    if not out:
        raise ValueError("nothing to train: every parameter is frozen")
    return out


def build_optimizer(groups: Mapping[str, Sequence[tuple[str, nn.Parameter]]], o: OptimSettings
                    ) -> torch.optim.AdamW:
    return torch.optim.AdamW(param_groups(groups, o), betas=tuple(o.betas))


def build_scheduler(optimizer: torch.optim.Optimizer, o: OptimSettings, total_steps: int) -> LRScheduler | None:
    """The step-wise schedule of the module docstring, or None (constant lr, no warmup)."""
    if o.scheduler not in SCHEDULERS:
        raise ValueError(f"optim.scheduler must be {' | '.join(SCHEDULERS)}, got {o.scheduler!r}")
    warm = int(o.warmup_steps)
    if warm < 0:
        raise ValueError(f"optim.warmup_steps must be >= 0, got {o.warmup_steps!r}")
    if o.scheduler == "constant" and warm == 0:
        return None
    if not 0.0 <= o.min_lr_ratio <= 1.0:
        raise ValueError(f"optim.min_lr_ratio must be in [0, 1], got {o.min_lr_ratio!r}")
    stages: list[LRScheduler] = []
    milestones: list[int] = []
    if warm:
        # factor 1/W at step 0, (s + 1)/W at step s, 1 from step W - 1 on
        stages.append(LinearLR(optimizer, start_factor=1.0 / warm, end_factor=1.0, total_iters=max(warm - 1, 1)))
    if o.scheduler == "cosine":
        from transformers import get_cosine_with_min_lr_schedule_with_warmup

        decay = max(int(total_steps) - warm, 1)
        if warm:
            milestones.append(warm)
        stages.append(get_cosine_with_min_lr_schedule_with_warmup(
            optimizer, num_warmup_steps=0, num_training_steps=decay, min_lr_rate=float(o.min_lr_ratio)))
        # transformers' cosine rises again past its last step: hold the floor instead
        milestones.append(warm + decay)
        stages.append(ConstantLR(optimizer, factor=float(o.min_lr_ratio), total_iters=2**62))
    if len(stages) == 1:
        return stages[0]
    return SequentialLR(optimizer, stages, milestones)


def configure(groups: Mapping[str, Sequence[tuple[str, nn.Parameter]]], o: OptimSettings, total_steps) -> dict:
    """What ``LightningModule.configure_optimizers`` returns. ``total_steps``: a callable giving the
    trainer's step count, asked only when the schedule needs it and ``optim.max_steps`` is null."""
    optimizer = build_optimizer(groups, o)
    needs_total = o.scheduler == "cosine"
    total = (o.max_steps or int(total_steps())) if needs_total else 0
    scheduler = build_scheduler(optimizer, o, total)
    if scheduler is None:
        return {"optimizer": optimizer}
    return {"optimizer": optimizer, "lr_scheduler": {"scheduler": scheduler, "interval": "step", "name": "lr"}}
