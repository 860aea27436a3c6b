"""Prediction on your own clips, and pictures of predictions.

``python -m hilmd.cli predict --config <the run's config.yaml> --ckpt_path <ckpt> \\
    --data=hilmd.predict.ClipFolderDataModule --data.path <clip folder | video file | folder of clips>``

prints the caption and box of each clip and writes, into the run directory, ``predictions.json``
and one picture per clip (``pictures/<id>.png``: the box drawn on the HR frame, the caption under
it). A clip is

* a video file OpenCV reads (``.mp4``, ``.avi``, ``.gif``, ...), or
* a folder of frame images (sorted by name; the last one is the keyframe), or
* a DRAMA-layout folder (``frame_<n>.png`` keyframe + ``movie.gif``).

A folder that holds clips (sub-folders or video files) predicts each of them.

:class:`PredictionPictures` is added by the CLI to every ``fit`` and ``test``: after each validation and test, pictures of a
seeded sample of the split go to ``<run_dir>/<stage>_pictures/`` and, when W&B is on, to the W&B run
as images with boxes, with a table of the predictions.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import cv2
from lightning.pytorch import Callback, LightningModule, Trainer

from hilmd.data.datamodule import _ClipDataModule
from hilmd.data.frames import find_video
from hilmd.evaluation.render import draw_prediction, save_prediction_grid

VIDEO_EXT = {".mp4", ".avi", ".gif", ".mov", ".mkv", ".webm", ".m4v"}
IMAGE_EXT = {".png", ".jpg", ".jpeg", ".bmp"}
PLACEHOLDER_ANSWER = "unknown."  # predict batches carry no answer; generation reads the prompt only


def _frames_of(folder: Path) -> list[Path]:
    return sorted(p for p in folder.iterdir() if p.suffix.lower() in IMAGE_EXT and not p.name.startswith("flow_"))


def discover_clips(path: str | Path) -> list[dict]:
    """The clips under ``path`` as ClipDataset samples (keyframe / video / frames)."""
    path = Path(path).expanduser()
    if not path.exists():
        raise FileNotFoundError(f"{path} does not exist")

    def one(p: Path) -> dict | None:
        if p.is_file() and p.suffix.lower() in VIDEO_EXT:
            return {"video": p, "keyframe": None, "frames": None, "name": p.stem, "source": str(p)}
        if p.is_dir():
            video = find_video(p)
            keys = sorted(p.glob("frame_*.png"))
            if video is not None:
                return {"video": video, "keyframe": keys[-1] if keys else None, "frames": None,
                        "name": p.name, "source": str(p)}
            frames = _frames_of(p)
            if len(frames) >= 1:
                return {"video": None, "keyframe": None, "frames": frames, "name": p.name, "source": str(p)}
        return None

    found = one(path)
    clips = [found] if found is not None else [c for c in (one(q) for q in sorted(path.iterdir())) if c]
    if not clips:
        raise ValueError(f"{path}: no clip found (a video file, a folder of frames, or a folder of clips)")
    return [{**c, "id": k, "image_id": c["source"], "caption": PLACEHOLDER_ANSWER, "box": None}
            for k, c in enumerate(clips)]


class ClipFolderDataModule(_ClipDataModule):
    """Predict-only DataModule over clips on disk (see the module docstring)."""

    has_box = False

    def __init__(self, path: str, video_size: int = 224, num_frames: int = 5, hr_size: int = 1000,
                 hr_frame: str = "last", num_hr_frames: int = 1, batch_size: int = 1, num_workers: int = 0,
                 prompt: str | None = None):
        super().__init__(video_size, num_frames, hr_size, hr_frame, num_hr_frames, batch_size, num_workers,
                         "error", prompt=prompt, shuffle=False)
        self.path = path

    def load_split(self, split: str, skipped) -> list[dict]:
        return discover_clips(self.path)

    def setup(self, stage: str | None = None) -> None:
        super().setup("predict")

    def samples(self) -> list[dict]:
        return self.datasets["test"].samples


def load_hr_frame(sample: dict):
    """The full-resolution frame the box refers to: the keyframe, else the clip's last frame."""
    for key in ("keyframe", "image"):  # DRAMA keyframe; Shikra-RD's still image
        if sample.get(key) is not None:
            return cv2.imread(str(sample[key]), cv2.IMREAD_COLOR)
    if sample.get("frames"):
        return cv2.imread(str(sample["frames"][-1]), cv2.IMREAD_COLOR)
    cap = cv2.VideoCapture(str(sample["video"]))
    last = None
    while True:
        ok, frame = cap.read()
        if not ok:
            break
        last = frame
    cap.release()
    if last is None:
        raise OSError(f"could not decode {sample['video']}")
    return last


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
