"""Validates the tiny HiLM-D (CPU) on N processes with hilmd's EvaluationWriter and writes what
``test_scaleout_ddp.py::test_ddp_evaluation_equals_one_process`` compares.

    python tests/scaleout_eval_run.py --out DIR --devices N [--samples S] [--batch-size B]

Lightning's DistributedSampler (no shuffle) gives rank r the samples r, r + N, ... and pads the
last ranks with repeats of the first samples when S is not a multiple of N. Writes, in DIR,
``val_predictions.json`` / ``val_metrics.json`` (the callback, rank 0) and
``rank<r>_logged.json`` (every rank's logged ``val/*`` numbers and the ids it saw).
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
from lightning.pytorch.callbacks import Callback  # noqa: E402
from model_helpers import tiny_model  # noqa: E402
from scaleout_run import Clips, Collate  # noqa: E402
from torch.utils.data import DataLoader  # noqa: E402

from hilmd.evaluation.callback import EvaluationWriter  # noqa: E402


class WithImageIds(Collate):
    def __call__(self, items):
        batch = super().__call__(items)
        batch["image_id"] = [f"clip{i}" for i in batch["id"]]
        return batch


class BoxedClips(Clips):
    """Another box per sample, so that a repeat counted twice moves the mean IoU."""

    def __getitem__(self, i):
        return {**super().__getitem__(i), "box": [0.05 * i, 0.04 * i, 0.3 + 0.1 * i, 0.5 + 0.08 * i]}


class SeenIds(Callback):
    def __init__(self):
        self.ids = []

    def on_validation_batch_end(self, trainer, pl_module, outputs, batch, batch_idx, dataloader_idx=0):
        self.ids += list(batch["id"])


def main():
    p = argparse.ArgumentParser()
    p.add_argument("--out", type=Path, required=True)
    p.add_argument("--devices", type=int, default=1)
    p.add_argument("--samples", type=int, default=5)
    p.add_argument("--batch-size", type=int, default=2)
    a = p.parse_args()
    a.out.mkdir(parents=True, exist_ok=True)
    model = tiny_model(seed=0, generation={"max_new_tokens": 4})
    v = model.settings["vision"]
    data = BoxedClips(a.samples, v.num_frames, model.vision.image_size)
    loader = DataLoader(data, batch_size=a.batch_size, shuffle=False, collate_fn=WithImageIds(model.text_processor))
    seen = SeenIds()
    trainer = pl.Trainer(accelerator="cpu", devices=a.devices, strategy="ddp" if a.devices > 1 else "auto",
                         logger=False, enable_progress_bar=False, enable_model_summary=False,
                         callbacks=[EvaluationWriter(), seen], default_root_dir=str(a.out))
    trainer.validate(model, loader, verbose=False)
    logged = {k: float(v) for k, v in trainer.callback_metrics.items() if k.startswith("val/")}
    (a.out / f"rank{trainer.global_rank}_logged.json").write_text(json.dumps({"logged": logged, "ids": seen.ids}))
    if torch.distributed.is_initialized():
        torch.distributed.barrier()


if __name__ == "__main__":
    main()
