"""Trains the tiny HiLM-D for a few steps (CPU) and writes what the scale-out tests compare.

    python tests/scaleout_run.py --out DIR --devices N --global-batch G --batch-size B --max-steps S
        [--ckpt-every K] [--die-after-step D] [--resume CKPT] [--mirror-ranks R] [--num-nodes auto]

Run as a script (not imported by pytest) so that Lightning's DDP launcher can start rank 1 by
re-running this same command line (or under ``torchrun``: ``--num-nodes auto`` takes the node count
from the launcher, as the CLI does). Writes ``DIR/rank<r>_losses.json`` (per micro-batch: global
step, batch index, loss) and, on rank 0, ``DIR/first_grad.pt`` (the gradients of the first optimizer
step, after the all-reduce) and at the end ``DIR/final.pt`` (the trainable weights).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

os.environ.setdefault("CUDA_VISIBLE_DEVICES", "")
os.environ.setdefault("HF_HUB_OFFLINE", "1")

import lightning.pytorch as pl  # noqa: E402
import torch  # noqa: E402
from lightning.pytorch.callbacks import Callback, ModelCheckpoint  # noqa: E402
from model_helpers import BOXES, CAPTIONS, tiny_model  # noqa: E402
from torch.utils.data import DataLoader, Dataset  # noqa: E402

from hilmd.scaleout import GlobalBatch, HiLMDDDPStrategy, ResumableSampler, ResumableSampling  # noqa: E402


class Clips(Dataset):
    def __init__(self, n: int, frames: int, size: int, hr: int = 64):
        g = torch.Generator().manual_seed(123)
        self.video = torch.rand(n, frames, 3, size, size, generator=g)
        self.hr = torch.rand(n, 1, 3, hr, hr, generator=g)
        self.n = n

    def __len__(self):
        return self.n

    def __getitem__(self, i):
        return {
            "video": self.video[i],
            "hr": self.hr[i],
            "caption": CAPTIONS[i % 2],
            "box": BOXES[i % 2],
            "id": i,
        }


class Collate:
    def __init__(self, text_processor):
        self.tp = text_processor

    def __call__(self, items):
        caps, boxes = [x["caption"] for x in items], [x["box"] for x in items]
        return {
            "video": torch.stack([x["video"] for x in items]),
            "hr": torch.stack([x["hr"] for x in items]),
            "box": torch.tensor(boxes),
            "has_box": torch.ones(len(items), dtype=torch.bool),
            **self.tp(caps, boxes),
            "id": [x["id"] for x in items],
            "caption": caps,
        }


class Record(Callback):
    def __init__(self, out: Path, die_after_step: int | None):
        self.out, self.die, self.rows = out, die_after_step, []

    def on_train_batch_end(self, trainer, pl_module, outputs, batch, batch_idx):
        self.rows.append(
            {
                "step": trainer.global_step,
                "epoch": trainer.current_epoch,
                "batch_idx": batch_idx,
                "ids": batch["id"],
                "loss": float(outputs["loss"]) * trainer.accumulate_grad_batches,
            }
        )
        path = self.out / f"rank{trainer.global_rank}_losses.json"
        old = json.loads(path.read_text()) if path.exists() else []
        path.write_text(json.dumps(old + [self.rows[-1]]))

    def on_train_batch_start(self, trainer, pl_module, batch, batch_idx):
        # after optimizer step ``die`` and its checkpoint, in the middle of the next micro-batches
        if self.die is not None and trainer.global_step >= self.die:
            os._exit(3)  # a hard kill: no teardown, no final checkpoint


class FirstGradient(Callback):
    """Rank 0's gradients at the first optimizer step (all-reduced under DDP, accumulated otherwise)."""

    def __init__(self, out: Path):
        self.out = out

    def on_before_optimizer_step(self, trainer, pl_module, optimizer):
        if trainer.global_step == 0 and trainer.global_rank == 0:
            torch.save({n: p.grad.detach().clone() for n, p in pl_module.named_parameters() if p.grad is not None},
                       self.out / "first_grad.pt")


def main():
    p = argparse.ArgumentParser()
    p.add_argument("--out", type=Path, required=True)
    p.add_argument("--devices", type=int, default=1)
    p.add_argument("--num-nodes", default="1", help="a number, or auto: the launcher's (torchrun --nnodes, srun)")
    p.add_argument("--global-batch", type=int, default=4)
    p.add_argument("--batch-size", type=int, default=2)
    p.add_argument("--samples", type=int, default=8)
    p.add_argument("--max-steps", type=int, default=2)
    p.add_argument("--ckpt-every", type=int, default=0)
    p.add_argument("--die-after-step", type=int, default=None)
    p.add_argument("--resume", type=str, default=None)
    p.add_argument(
        "--mirror-ranks",
        type=int,
        default=0,
        help="1 process: order the samples as R DDP ranks would see them, micro-batch by micro-batch",
    )
    p.add_argument("--shuffle", action="store_true")
    p.add_argument("--lr", type=float, default=1e-2)
    p.add_argument("--p-adapters", type=int, default=2, help="a different value gives another model config")
    a = p.parse_args()
    a.out.mkdir(parents=True, exist_ok=True)
    torch.manual_seed(0)
    torch.use_deterministic_algorithms(True)
    model = tiny_model(
        seed=0,
        optim={"lr_mllm": a.lr, "lr_spatial": a.lr, "scheduler": "constant"},
        spatial={"num_p_adapters": a.p_adapters},
    )
    if a.resume is None:
        torch.save({k: v.detach().clone() for k, v in model.state_dict().items()}, a.out / "init.pt")
    v = model.settings["vision"]
    data = Clips(a.samples, v.num_frames, model.vision.image_size)
    order = None
    if a.mirror_ranks:
        # DistributedSampler (no shuffle) gives rank r the indices r, r+R, ...; micro-batch j of rank r
        # is rank r's j-th slice; in one process with R x accumulation the same micro-batches follow
        # one another: rank 0's first, rank 1's first, ...
        R, B = a.mirror_ranks, a.batch_size
        per_rank = [list(range(r, a.samples, R)) for r in range(R)]
        order = [i for j in range(0, a.samples // R, B) for r in range(R) for i in per_rank[r][j : j + B]]
    sampler = ResumableSampler(a.samples, a.batch_size, shuffle=a.shuffle, seed=7, order=order)
    loader = DataLoader(
        data, batch_size=a.batch_size, sampler=sampler, collate_fn=Collate(model.text_processor)
    )
    callbacks = [GlobalBatch(a.global_batch), ResumableSampling(sampler), Record(a.out, a.die_after_step),
                 FirstGradient(a.out)]
    from hilmd.scaleout import resolve_num_nodes

    nodes = resolve_num_nodes(1) if a.num_nodes == "auto" else int(a.num_nodes)
    if a.ckpt_every:
        callbacks.append(
            ModelCheckpoint(
                dirpath=a.out / "ckpt",
                every_n_train_steps=a.ckpt_every,
                save_top_k=-1,
                filename="{step}",
                save_last=False,
            )
        )
    trainer = pl.Trainer(
        accelerator="cpu",
        devices=a.devices,
        num_nodes=nodes,
        strategy=HiLMDDDPStrategy() if a.devices * nodes > 1 else "auto",
        use_distributed_sampler=False,
        max_steps=a.max_steps,
        max_epochs=-1,
        logger=False,
        enable_checkpointing=bool(a.ckpt_every),
        enable_progress_bar=False,
        enable_model_summary=False,
        callbacks=callbacks,
        num_sanity_val_steps=0,
        limit_val_batches=0,
        deterministic=True,
        default_root_dir=str(a.out),
    )
    trainer.fit(model, train_dataloaders=loader, ckpt_path=a.resume)
    if trainer.global_rank == 0:
        torch.save({k: v.detach().clone() for k, v in model.state_dict().items()}, a.out / "final.pt")
        (a.out / "accumulate.json").write_text(
            json.dumps({"accumulate": trainer.accumulate_grad_batches, "world_size": trainer.world_size}
                       | ({"num_nodes": trainer.num_nodes} if nodes > 1 else {}))
        )


if __name__ == "__main__":
    main()
