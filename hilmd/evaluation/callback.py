"""Evaluation as a Lightning callback: ``<stage>_predictions.json``, ``<stage>_metrics.json`` and the
``<stage>/<metric>`` logs of every validation and test.

The module's ``validation_step`` / ``test_step`` return ``{"loss", "predictions"}`` (HiLMD's
``generate`` rows: ``{"id", "image_id", "caption", "boxes"}``); :class:`EvaluationWriter` collects
them with the batch's references, and at the end of the epoch

* logs ``<stage>/miou``, ``<stage>/iou_s|m|l`` from :class:`~hilmd.evaluation.iou_metric.BoxIoU`,
  a torchmetrics Metric each rank updates and that syncs itself;
* gathers predictions and references from every rank (``all_gather_object``), keeping one row per
  id (``DistributedSampler`` pads the last ranks with repeats), scores the whole split on rank 0
  with ``hilmd.evaluation.compute_metrics`` (the caption metrics are pycocoevalcap's over the whole
  split), writes the two files into the trainer's ``default_root_dir`` (the run directory) and
  logs every other number on every rank (``ModelCheckpoint`` / pruning monitor them there).

What is scored comes from the module's ``evaluation_record()`` when it has one (metric groups,
size bins, decoding settings recorded beside the metrics). The sanity check is not scored. A module
whose steps return no ``predictions`` is left alone.
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Mapping

import torch
from lightning.pytorch import Callback, LightningModule, Trainer

from .detection import DEFAULT_SIZE_BINS
from .iou_metric import IOU_KEYS, BoxIoU
from .metrics import compute_metrics, resolve_metrics

STAGES = ("val", "test")


def _distributed() -> bool:
    return torch.distributed.is_available() and torch.distributed.is_initialized() \
        and torch.distributed.get_world_size() > 1


def _references(batch: Mapping) -> list[dict]:
    out = []
    for i in range(len(batch["id"])):
        ann = {"id": batch["id"][i], "image_id": batch["image_id"][i], "caption": batch["caption"][i]}
        if bool(batch["has_box"][i]):
            ann["boxes"] = [float(v) for v in batch["box"][i].tolist()]
        out.append(ann)
    return out


def gather_rows(preds: list[dict], anns: list[dict]) -> tuple[list[dict], list[dict]]:
    """Every rank's (prediction, reference) rows, in rank order, one per id (the first seen)."""
    if not _distributed():
        return preds, anns
    gathered: list = [None] * torch.distributed.get_world_size()
    torch.distributed.all_gather_object(gathered, (preds, anns))
    seen, preds, anns = set(), [], []
    for p_list, a_list in gathered:
        for p, a in zip(p_list, a_list):
            if p["id"] not in seen:
                seen.add(p["id"])
                preds.append(p)
                anns.append(a)
    return preds, anns


def split_metrics(preds: list[dict], anns: list[dict], record: Mapping) -> dict:
    """``<stage>_metrics.json``'s content: ``compute_metrics`` plus what the scores depend on."""
    size_bins = tuple(float(v) for v in record.get("size_bins", DEFAULT_SIZE_BINS))
    n_missing = sum(1 for p, a in zip(preds, anns) if "boxes" in a and p["boxes"] is None)
    scored = [p if p["boxes"] is not None else {**p, "boxes": [0.0, 0.0, 0.0, 0.0]} for p in preds]
    metrics = dict(compute_metrics(anns, scored, metrics=record.get("metrics"), size_bins=size_bins))
    metrics.setdefault("n_missing", n_missing)
    metrics["n_no_box"] = n_missing  # predictions without a parsable box, scored as IoU 0
    metrics["size_bins"] = list(size_bins)
    if "decoding" in record:
        metrics["decoding"] = dict(record["decoding"])
    return metrics


class EvaluationWriter(Callback):
    """See the module docstring. Added to every Trainer the CLI builds."""

    def __init__(self) -> None:
        self.preds: list[dict] = []
        self.anns: list[dict] = []
        self.iou: BoxIoU | None = None

    @staticmethod
    def _record(pl_module: LightningModule) -> dict:
        return dict(pl_module.evaluation_record()) if hasattr(pl_module, "evaluation_record") else {}

    def _start(self, trainer: Trainer, pl_module: LightningModule) -> None:
        self.preds, self.anns = [], []
        bins = self._record(pl_module).get("size_bins", DEFAULT_SIZE_BINS)
        self.iou = BoxIoU(bins).to(pl_module.device)

    def _collect(self, trainer: Trainer, outputs, batch) -> None:
        if trainer.sanity_checking or not isinstance(outputs, Mapping) or "predictions" not in outputs:
            return
        preds, anns = list(outputs["predictions"]), _references(batch)
        if [p["id"] for p in preds] != [a["id"] for a in anns]:
            raise ValueError("the step's predictions do not follow the batch's ids: "
                             f"{[p['id'] for p in preds][:8]} vs {[a['id'] for a in anns][:8]}")
        self.preds.extend(preds)
        self.anns.extend(anns)
        boxed = [(p, a) for p, a in zip(preds, anns) if "boxes" in a]
        self.iou.update([a["id"] for _, a in boxed], [p["boxes"] for p, _ in boxed], [a["boxes"] for _, a in boxed])

    def _finish(self, trainer: Trainer, pl_module: LightningModule, stage: str) -> None:
        if trainer.sanity_checking or self.iou is None:
            return
        # every rank takes part in the collectives, in the same order, whatever it collected
        collected = torch.tensor(len(self.preds), device=pl_module.device)
        if _distributed():
            torch.distributed.all_reduce(collected)
        if int(collected) == 0:
            return
        record = self._record(pl_module)
        logged_iou = {}
        if "iou" in resolve_metrics(record.get("metrics")):
            logged_iou = {k: float(v) for k, v in self.iou.compute().items() if k in IOU_KEYS}
        preds, anns = gather_rows(self.preds, self.anns)
        metrics = [None]
        if trainer.is_global_zero:
            metrics[0] = split_metrics(preds, anns, record)
            root = trainer.default_root_dir
            os.makedirs(root, exist_ok=True)
            with open(os.path.join(root, f"{stage}_predictions.json"), "w") as f:
                json.dump(preds, f, indent=1)
            with open(os.path.join(root, f"{stage}_metrics.json"), "w") as f:
                json.dump(metrics[0], f, indent=1)
        if _distributed():
            torch.distributed.broadcast_object_list(metrics, src=0)
        values = {k: v for k, v in (metrics[0] or {}).items() if k not in IOU_KEYS}
        values.update(logged_iou)
        for k, v in values.items():
            if isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(float(v)):
                pl_module.log(f"{stage}/{k}", float(v), sync_dist=False)
        self.preds, self.anns = [], []
        self.iou.reset()

    # -- the hooks --------------------------------------------------------------------------------
    def on_validation_epoch_start(self, trainer, pl_module):
        self._start(trainer, pl_module)

    def on_test_epoch_start(self, trainer, pl_module):
        self._start(trainer, pl_module)

    def on_validation_batch_end(self, trainer, pl_module, outputs, batch, batch_idx, dataloader_idx=0):
        self._collect(trainer, outputs, batch)

    def on_test_batch_end(self, trainer, pl_module, outputs, batch, batch_idx, dataloader_idx=0):
        self._collect(trainer, outputs, batch)

    def on_validation_epoch_end(self, trainer, pl_module):
        self._finish(trainer, pl_module, "val")

    def on_test_epoch_end(self, trainer, pl_module):
        self._finish(trainer, pl_module, "test")
