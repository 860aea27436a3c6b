"""The Lightning callbacks the CLI adds (``hilmd.cli``), beside the evaluation writer
(``hilmd.evaluation.callback``):

* ``PredictionWriter`` (``predict``): prints each clip's caption and box, writes ``predictions.json`` and
  one picture per clip (the box drawn on the HR frame, the caption under it);
* ``PredictionPictures`` (``fit``, ``validate``, ``test``): after each validation and test, pictures of a
  seeded sample of the split go to ``<run_dir>/<stage>_pictures/`` and, when W&B is on, to the W&B run
  as images with boxes, with a table of the predictions;
* ``PartsSummary``, in the place of Lightning's model summary (printed when ``fit`` starts): honest
  about what trains. Lightning's own summary has a FLOPs column that is zero for every module (it counts FLOPs only
through ``example_input_array``, which a video + HR-frame + text batch does not fit) and a "Total
Flops: 0" line. :class:`PartsSummary` prints Lightning's module table without that column, then one
row per part of the model (``parameter_counts()``: ST-Adapters, P-Adapters, HRS encoder, the LLM,
LoRA, ...) with its trainable and frozen parameters and the mode of the modules that hold them
(``train``, ``eval`` or ``mixed``: the train() / eval() state that dropout and BatchNorm follow, not
whether the weights train -- LoRA's matrices train inside the frozen LLM, in eval mode). FLOPs per
part come from ``python -m hilmd.profile`` (``hilmd.profiling.flops``), which runs a real batch.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import cv2
from lightning.pytorch import Callback, LightningModule, Trainer
from lightning.pytorch.callbacks import ModelSummary, RichProgressBar
from lightning.pytorch.utilities.model_summary import summarize
from lightning.pytorch.utilities.model_summary.model_summary import get_human_readable_count
from lightning.pytorch.utilities.rank_zero import rank_zero_info

from hilmd.data.clips import load_hr_frame
from hilmd.evaluation.render import draw_prediction, save_prediction_grid


class PredictionWriter(Callback):
    """``predict``: print each clip's caption and box; write predictions.json and one picture per clip."""

    def on_predict_start(self, trainer: Trainer, pl_module: LightningModule) -> None:
        self.rows: list[dict] = []

    def on_predict_batch_end(self, trainer, pl_module, outputs, batch, batch_idx, dataloader_idx=0) -> None:
        dm = trainer.datamodule
        samples = {s["id"]: s for s in dm.samples()} if hasattr(dm, "samples") else {}
        out = Path(trainer.default_root_dir) / "pictures"
        out.mkdir(parents=True, exist_ok=True)
        for pred in outputs:
            sample = samples.get(pred["id"])
            source = sample["source"] if sample else pred["image_id"]
            box = pred.get("boxes")
            box_s = "none" if box is None else "[" + ", ".join(f"{v:.3f}" for v in box) + "]"
            print(f"{source}\n  caption: {pred['caption']}\n  box:     {box_s}", flush=True)
            row = {**pred, "source": source}
            if sample is not None:
                pic = draw_prediction(load_hr_frame(sample), box, pred["caption"])
                name = "".join(ch if ch.isalnum() or ch in "-_" else "_" for ch in sample["name"])
                path = out / f"{pred['id']:04d}_{name}.png"
                cv2.imwrite(str(path), pic)
                row["picture"] = str(path)
            self.rows.append(row)

    def on_predict_end(self, trainer: Trainer, pl_module: LightningModule) -> None:
        if trainer.is_global_zero:
            path = Path(trainer.default_root_dir) / "predictions.json"
            path.write_text(json.dumps(self.rows, indent=1, default=str) + "\n")
            print(f"wrote {len(self.rows)} predictions and pictures to {path.parent}", file=sys.stderr)


class PredictionPictures(Callback):
    """End of every validation and test: pictures of ``n`` seeded predictions of the split into
    ``<run_dir>/<stage>_pictures/``; to W&B as boxed images + a table of the predictions
    (``<stage>/pictures``, ``<stage>/predictions``, at the trainer's global step)."""

    def __init__(self, n: int = 8, seed: int = 0):
        self.n, self.seed = n, seed

    def on_validation_end(self, trainer: Trainer, pl_module: LightningModule) -> None:
        if not trainer.sanity_checking:
            self._pictures(trainer, "val")

    def on_test_end(self, trainer: Trainer, pl_module: LightningModule) -> None:
        self._pictures(trainer, "test")

    def _pictures(self, trainer: Trainer, stage: str) -> None:
        if not trainer.is_global_zero:
            return
        run_dir = Path(trainer.default_root_dir)
        pred_file = run_dir / f"{stage}_predictions.json"
        dm = trainer.datamodule
        if not pred_file.is_file() or dm is None or stage not in getattr(dm, "datasets", {}):
            return
        preds = json.loads(pred_file.read_text())
        samples = {s["id"]: s for s in dm.datasets[stage].samples}
        anns = [{"id": i, "caption": s["caption"], "boxes": s.get("box"), "_sample": s} for i, s in samples.items()]
        paths = save_prediction_grid(preds, anns, lambda a: load_hr_frame(a["_sample"]), run_dir / f"{stage}_pictures",
                                     n=self.n, seed=self.seed)
        self._to_wandb(trainer, paths, samples, stage)

    @staticmethod
    def _to_wandb(trainer: Trainer, paths: list[Path], samples: dict, stage: str = "test") -> None:
        from lightning.pytorch.loggers import WandbLogger

        loggers = [lg for lg in trainer.loggers if isinstance(lg, WandbLogger)]
        if not loggers or not paths:
            return
        import wandb

        index = json.loads((paths[0].parent / "index.json").read_text())
        images, table = [], wandb.Table(columns=["id", "picture", "caption", "reference", "box", "ref_box"])
        for entry in index:
            sample = samples[entry["id"]]
            img = cv2.cvtColor(load_hr_frame(sample), cv2.COLOR_BGR2RGB)
            boxes = {}
            for key, box, cls in (("prediction", entry["boxes"], 0), ("reference", entry["boxes_ref"], 1)):
                if box is not None:
                    boxes[key] = {"box_data": [{"position": {"minX": box[0], "minY": box[1], "maxX": box[2],
                                                             "maxY": box[3]}, "class_id": cls}],
                                  "class_labels": {0: "prediction", 1: "reference"}}
            im = wandb.Image(img, boxes=boxes, caption=entry["caption"])
            images.append(im)
            table.add_data(entry["id"], wandb.Image(str(paths[0].parent / entry["file"])), entry["caption"],
                           entry["caption_ref"], entry["boxes"], entry["boxes_ref"])
        for lg in loggers:
            # WandbLogger steps its metrics by "trainer/global_step": the pictures of a validation
            # line up with its scores
            lg.experiment.log({f"{stage}/pictures": images, f"{stage}/predictions": table,
                               "trainer/global_step": trainer.global_step})


def _table(cols: list[tuple[str, list[str]]]) -> str:
    widths = [max([len(h)] + [len(v) for v in vals]) for h, vals in cols]
    rows = [" | ".join(h.ljust(w) for (h, _), w in zip(cols, widths))]
    rows.append("-" * len(rows[0]))
    for i in range(len(cols[0][1]) if cols else 0):
        rows.append(" | ".join(vals[i].ljust(w) for (_, vals), w in zip(cols, widths)))
    return "\n".join(rows)


def part_modes(pl_module) -> dict[str, str]:
    """``train`` | ``eval`` | ``mixed`` per part: the modes of the modules that own the part's parameters."""
    part_of = getattr(pl_module, "_part", None)
    if part_of is None:
        return {}
    modules = dict(pl_module.named_modules())
    seen: dict[str, set[bool]] = {}
    for name, _ in pl_module.named_parameters():
        owner = modules.get(name.rpartition(".")[0], pl_module)
        seen.setdefault(part_of(name), set()).add(owner.training)
    return {p: "mixed" if len(m) > 1 else ("train" if m.pop() else "eval") for p, m in seen.items()}


def parts_table(pl_module) -> str:
    counts = {k: v for k, v in pl_module.parameter_counts().items() if k != "all"}
    modes = part_modes(pl_module)
    names = list(counts)
    cols = [("Part", names),
            ("Trainable", [get_human_readable_count(counts[n]["trainable"]) for n in names]),
            ("Frozen", [get_human_readable_count(counts[n]["total"] - counts[n]["trainable"]) for n in names]),
            ("Mode", [modes.get(n, "?") for n in names])]
    return _table(cols)


def summary_text(pl_module, max_depth: int = 1) -> str:
    s = summarize(pl_module, max_depth=max_depth)
    cols = [(h, [str(v) for v in vals]) for h, vals in s._get_summary_data() if h != "FLOPs"]
    modes = s.total_training_modes
    lines = [_table(cols),
             f"{get_human_readable_count(s.trainable_parameters):<10} Trainable params",
             f"{get_human_readable_count(s.total_parameters - s.trainable_parameters):<10} Non-trainable params",
             f"{get_human_readable_count(s.total_parameters):<10} Total params",
             f"{s.model_size:<10,.3f} Total estimated model params size (MB)",
             f"{modes['train']:<10} Modules in train mode",
             f"{modes['eval']:<10} Modules in eval mode"]
    if hasattr(pl_module, "parameter_counts"):
        lines += ["", parts_table(pl_module)]
    return "\n".join(lines)


class PartsSummary(ModelSummary):
    """Lightning's ``ModelSummary`` without its FLOPs column, with the model's parts (module docstring)."""

    text: str | None = None   # the last summary printed

    def on_fit_start(self, trainer, pl_module) -> None:
        if self._max_depth and trainer.is_global_zero:
            self.text = summary_text(pl_module, self._max_depth)
            rank_zero_info("\n" + self.text)


class StepsProgressBar(RichProgressBar):
    """Lightning's rich bar, except that a run bounded by ``max_steps`` (``max_epochs`` -1, as at the
    smoke and tiny scales) reads "Epoch 3 (300 steps)" instead of Lightning's "Epoch 3/-2"."""

    def _get_train_description(self, current_epoch: int) -> str:
        if self.trainer.max_epochs is None or self.trainer.max_epochs >= 0:
            return super()._get_train_description(current_epoch)
        text = f"Epoch {current_epoch} ({self.trainer.max_steps} steps)"
        return f"{text:{len(self.validation_description)}}"
