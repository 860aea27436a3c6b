"""Frame loading with OpenCV: the L-frame clip and the high-resolution frame(s).

* Video: ``num_frames`` (L = 5) indices uniform over the clip, the last frame always included
  (``numpy.linspace(0, n - 1, L)`` rounded), each resized to ``video_size``².
* HR frame(s), by ``hr_frame``: ``last`` (default: the keyframe PNG, DRAMA's full-resolution last
  frame), ``first``, ``middle``, or ``last_third`` with ``num_hr_frames`` K in 1..3 indices uniform
  over the last third of the clip (the last one included); resized to ``hr_size``². An HR frame
  other than the last comes from the clip (half resolution in DRAMA) and is upsampled: DRAMA
  ships only the keyframe at full resolution.
* Only what is needed is decoded: frames before the last needed index are ``grab()``-bed, only the
  needed ones ``retrieve()``-d, and reading stops there.

A missing or unreadable file, a truncated GIF (no trailer byte), a clip with fewer decodable frames
than its container declares or than the L frames it must give, raise :class:`FrameError` naming
the file and the annotation id.
Arrays are RGB float32 in [0, 1], ``K×3×S×S``; no mean / std normalisation (each encoder does its
own).
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import torch

HR_FRAMES = ("last", "first", "middle", "last_third")
VIDEO_NAMES = ("movie.gif", "movie.mp4", "movie.avi", "movie.mkv")


class FrameError(OSError):
    """A frame or video is missing or unreadable; the message names the file and the annotation."""


def video_indices(n: int, num_frames: int) -> list[int]:
    """num_frames indices uniform over [0, n-1], the last included (repeats when n < num_frames)."""
    if n < 1:
        raise ValueError("a clip has no frames")
    return [int(i) for i in np.round(np.linspace(0, n - 1, num_frames)).astype(int)]


def hr_indices(n: int, hr_frame: str = "last", num_hr_frames: int = 1) -> list[int]:
    if hr_frame not in HR_FRAMES:
        raise ValueError(f"hr_frame must be one of {HR_FRAMES}, got {hr_frame!r}")
    if not 1 <= num_hr_frames <= 3:
        raise ValueError(f"num_hr_frames must be 1, 2 or 3, got {num_hr_frames}")
    if num_hr_frames > 1 and hr_frame != "last_third":
        raise ValueError(f"num_hr_frames={num_hr_frames} needs hr_frame='last_third', got {hr_frame!r}")
    if hr_frame == "last":
        return [n - 1]
    if hr_frame == "first":
        return [0]
    if hr_frame == "middle":
        return [(n - 1) // 2]
    start = int(np.ceil(2 * (n - 1) / 3))
    if num_hr_frames == 1:
        return [n - 1]
    return [int(i) for i in np.round(np.linspace(start, n - 1, num_hr_frames)).astype(int)]


def find_video(folder: Path) -> Path | None:
    for name in VIDEO_NAMES:
        p = folder / name
        if p.is_file():
            return p
    return None


def resize(img: np.ndarray, size: int | tuple[int, int]) -> np.ndarray:
    w, h = (size, size) if isinstance(size, int) else size
    interp = cv2.INTER_AREA if img.shape[1] > w or img.shape[0] > h else cv2.INTER_LINEAR
    return cv2.resize(img, (w, h), interpolation=interp)


def to_tensor(frames: list[np.ndarray]) -> torch.Tensor:
    """list of BGR uint8 H×W×3 -> float32 K×3×H×W RGB in [0, 1]."""
    arr = np.stack(frames)[..., ::-1]
    return torch.from_numpy(np.ascontiguousarray(arr.transpose(0, 3, 1, 2))).float().div_(255.0)


def read_image(path: Path, ann_id) -> np.ndarray:
    if not path.is_file():
        raise FrameError(f"missing frame {path} (annotation {ann_id!r})")
    img = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if img is None:
        raise FrameError(f"unreadable frame {path} (annotation {ann_id!r})")
    return img


def check_gif_complete(path: Path, ann_id) -> None:
    """A GIF ends with its trailer byte (0x3B). A truncated one lacks it, and OpenCV decodes what is
    left without an error: fewer frames (the clip is then built from repeats), the last one half
    garbage. GIFs declare no frame count, so the trailer is what tells a truncated file."""
    with open(path, "rb") as f:
        f.seek(max(0, path.stat().st_size - 64))
        tail = f.read().rstrip(b"\0")
    if not tail.endswith(b";"):
        raise FrameError(f"truncated video {path}: the GIF has no trailer, its last frames are missing or "
                         f"partly decoded (annotation {ann_id!r})")


def _check_complete(path: Path, ann_id) -> None:
    if path.suffix.lower() == ".gif":
        check_gif_complete(path, ann_id)


def read_video(path: Path, indices_for, ann_id) -> tuple[dict, int]:
    """Open a clip once: n = its frame count, then decode only ``indices_for(n)``.

    Frames before the last needed one are ``grab()``-bed, only the needed ones ``retrieve()``-d.
    When the container does not state its length, every frame is decoded once and n counted.
    Returns ({index: BGR frame}, n).
    """
    if not path.is_file():
        raise FrameError(f"missing video {path} (annotation {ann_id!r})")
    cap = cv2.VideoCapture(str(path))
    try:
        if not cap.isOpened():
            raise FrameError(f"unreadable video {path} (annotation {ann_id!r})")
        n = int(cap.get(cv2.CAP_PROP_FRAME_COUNT))
        if n <= 0:
            frames = []
            while True:
                ok, f = cap.read()
                if not ok or f is None:
                    break
                frames.append(f)
            if not frames:
                raise FrameError(f"unreadable video {path}: no frame decodes (annotation {ann_id!r})")
            _check_complete(path, ann_id)
            return {i: frames[i] for i in set(indices_for(len(frames)))}, len(frames)
        want = set(indices_for(n))
        last, out, i = max(want), {}, 0
        while i <= last:
            if not cap.grab():
                break
            if i in want:
                ok, f = cap.retrieve()
                if not ok or f is None:
                    raise FrameError(f"unreadable frame {i} of video {path} (annotation {ann_id!r})")
                out[i] = f
            i += 1
        if not want.issubset(out):
            raise FrameError(f"unreadable video {path}: {i} of its {n} frames decode, index {last} is needed "
                             f"(annotation {ann_id!r})")
        _check_complete(path, ann_id)
        return out, n
    finally:
        cap.release()


class ClipLoader:
    """Loads (video, hr) tensors of one sample. Picklable (settings only)."""

    def __init__(self, video_size: int = 224, num_frames: int = 5, hr_size: int = 1000, hr_frame: str = "last",
                 num_hr_frames: int = 1):
        if num_frames < 1:
            raise ValueError(f"num_frames must be >= 1, got {num_frames}")
        hr_indices(8, hr_frame, num_hr_frames)  # validates the settings
        self.video_size, self.num_frames = int(video_size), int(num_frames)
        self.hr_size, self.hr_frame, self.num_hr_frames = int(hr_size), hr_frame, int(num_hr_frames)

    def load(self, keyframe: Path | None, video: Path | None, ann_id, frames: list[Path] | None = None):
        """keyframe: the full-resolution last frame (PNG) or None; video: the clip file, or
        ``frames``: the clip as a list of image files. Returns (video L×3×S×S, hr K×3×H×H).
        Any decoding failure is a :class:`FrameError` naming the files and the annotation."""
        try:
            return self._load(keyframe, video, ann_id, frames)
        except FrameError:
            raise
        except (cv2.error, ValueError) as e:   # e.g. a frame OpenCV returns empty, a clip without frames
            files = video if frames is None else f"{len(frames)} frames from {frames[0] if frames else '?'}"
            raise FrameError(f"cannot decode {files} / keyframe {keyframe} (annotation {ann_id!r}): "
                             f"{type(e).__name__}: {e}") from e

    def _load(self, keyframe, video, ann_id, frames):
        if frames is not None:
            n = len(frames)
            vi, hi = video_indices(n, self.num_frames), hr_indices(n, self.hr_frame, self.num_hr_frames)
            cache = {i: read_image(frames[i], ann_id) for i in sorted(set(vi) | set(hi))}
            if keyframe is not None:
                cache_hr = dict(cache)
                cache_hr[n - 1] = read_image(keyframe, ann_id)
            else:
                cache_hr = cache
        else:
            if video is None:
                raise FrameError(f"no video for annotation {ann_id!r} (keyframe {keyframe})")

            def need(n):
                hi = hr_indices(n, self.hr_frame, self.num_hr_frames)
                return sorted(set(video_indices(n, self.num_frames))
                              | {i for i in hi if not (i == n - 1 and keyframe is not None)})

            cache, n = read_video(video, need, ann_id)
            if n < self.num_frames:
                raise FrameError(f"short video {video}: {n} frames decode, the clip needs {self.num_frames} "
                                 f"(annotation {ann_id!r})")
            vi, hi = video_indices(n, self.num_frames), hr_indices(n, self.hr_frame, self.num_hr_frames)
            cache_hr = dict(cache)
            if keyframe is not None and n - 1 in hi:
                cache_hr[n - 1] = read_image(keyframe, ann_id)
        v = to_tensor([resize(cache[i], self.video_size) for i in vi])
        h = to_tensor([resize(cache_hr[i], self.hr_size) for i in hi])
        return v, h
