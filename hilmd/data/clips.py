"""Prediction on your own clips: the clips of a folder or a video file as a DataModule.

``python -m hilmd.cli predict --config <the run's config.yaml> --ckpt_path <ckpt> \\
    --data=hilmd.data.ClipFolderDataModule --data.path <clip folder | video file | folder of clips>``

prints the caption and box of each clip and writes, into the run directory, ``predictions.json``
and one picture per clip (``pictures/<id>.png``: the box drawn on the HR frame, the caption under
it). A clip is

* a video file OpenCV reads (``.mp4``, ``.avi``, ``.gif``, ...), or
* a folder of frame images (sorted by name; the last one is the keyframe), or
* a DRAMA-layout folder (``frame_<n>.png`` keyframe + ``movie.gif``).

A folder that holds clips (sub-folders or video files) predicts each of them. With
``--data.on_bad_sample=skip`` a clip that cannot be decoded is left out (each clip is read once at
set-up to know) and named in ``<run_dir>/skips.json`` (``skipped_files``); the default ``error``
stops at it, naming it.

The pictures come from ``hilmd.callbacks.PredictionWriter``, which the CLI adds to ``predict``.
"""

from __future__ import annotations

from pathlib import Path

import cv2

from .datamodule import _ClipDataModule
from .frames import FrameError, find_video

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
                 prompt: str | None = None, on_bad_sample: str = "error"):
        super().__init__(video_size, num_frames, hr_size, hr_frame, num_hr_frames, batch_size, num_workers,
                         on_bad_sample, prompt=prompt, shuffle=False)
        self.path = path

    def load_split(self, split: str, skipped) -> list[dict]:
        clips = discover_clips(self.path)
        if self.on_bad_sample != "skip":
            return clips
        good = []
        for c in clips:   # read once here, so that no batch is left without a clip
            try:
                self.loader.load(c.get("keyframe"), c.get("video"), c["id"], c.get("frames"))
            except FrameError as e:
                skipped.add("unreadable_clip", str(e))
                self.skipped_files.append(c["source"])
                continue
            good.append(c)
        return good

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
