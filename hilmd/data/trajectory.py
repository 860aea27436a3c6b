"""Language trajectory QA: clips with the ego car's future waypoints as the text answer.

Question (the prompt): ``What are the future trajectories of the ego-car?``; answer: the future
waypoints ``(x, y), (x, y), ...`` in metres in the ego's BEV frame at the keyframe (x right,
y forward), ``decimals`` decimals, ``num_waypoints`` of them (6 = 3 s at 0.5 s, UniAD's setting).
``has_box`` is false and ``box`` zeros.

Accepted file format (``<traj_dir>/{train,val,test}.json``; also what a user writes from
nuScenes, e.g. the CAN-bus / ego-pose future of each keyframe sample)::

    {"samples": [{"id": "scene-0061_000012",              # unique key (int or str)
                  "image_id": "scene-0061/000012.jpg",     # shown in predictions (default: keyframe)
                  "keyframe": "scene-0061/000012.jpg",     # full-resolution last frame (optional)
                  "video": "scene-0061/000012.mp4",        # the clip, any OpenCV-readable file, or
                  "frames": ["scene-0061/000008.jpg", ...],# the clip as image files, the last = keyframe
                  "waypoints": [[0.02, 4.1], [0.05, 8.3], ...],  # metres, ego BEV at the keyframe
                  "question": "..."}]}                     # optional, overrides the default prompt

Paths are relative to ``image_root`` (default: ``traj_dir``). One of ``video`` / ``frames`` is
required. A sample with fewer than ``num_waypoints`` waypoints is an error (or a counted skip).

From the synthetic generator: when ``traj_dir`` is missing and ``drama_root`` holds
``synthetic_scenes.jsonl`` (generated first when ``synthetic`` is set), the split is written from the
generator's ego trajectories: every clip whose keyframe exists, split sequentially 70/15/15 as
ROLISP, ``image_root`` = ``<drama_root>/combined``.
"""

from __future__ import annotations

import json
import math
import re
import shutil
import sys
from pathlib import Path

from hilmd.data.datamodule import SPLITS, _ClipDataModule, _expand, check_files, file_lock
from hilmd.data.drama import path_inside, split_counts
from hilmd.data.frames import find_video
from hilmd.data.rolisp import RolispFormatError, Skipped

QUESTION = "What are the future trajectories of the ego-car?"
_PAIR = re.compile(r"\(\s*([-+]?\d*\.?\d+)\s*,\s*([-+]?\d*\.?\d+)\s*\)")


def format_waypoints(wps, decimals: int = 2) -> str:
    return ", ".join(f"({x:.{decimals}f}, {y:.{decimals}f})" for x, y in wps)


def parse_waypoints(text: str, n: int | None = None) -> list[list[float]] | None:
    """The waypoints of a generated answer; None (a parse failure, to be counted) when fewer than n."""
    pts = [[float(a), float(b)] for a, b in _PAIR.findall(text)]
    if n is not None:
        if len(pts) < n:
            return None
        pts = pts[:n]
    return pts


def write_from_synthetic(drama_root: Path, out: Path) -> dict:
    lines = [json.loads(x) for x in (drama_root / "synthetic_scenes.jsonl").read_text().splitlines() if x.strip()]
    samples = []
    for line in lines:
        kf = line["image_id"].lstrip("/")
        if not (drama_root / "combined" / kf).is_file():
            continue
        samples.append({"id": int(line["index"]), "image_id": line["image_id"], "keyframe": kf,
                        "video": str(Path(kf).parent / ("movie.gif" if (drama_root / "combined" / Path(kf).parent /
                                                                         "movie.gif").is_file() else "movie.avi")),
                        "waypoints": line["ego"]["future"], "scenario": line["scenario"]})
    a, b = split_counts(len(samples))
    parts = {"train": samples[:a], "val": samples[a:b], "test": samples[b:]}
    out.mkdir(parents=True, exist_ok=True)
    for k, v in parts.items():
        (out / f"{k}.json").write_text(json.dumps({"samples": v}))
    return {k: len(v) for k, v in parts.items()}


class TrajectoryQADataModule(_ClipDataModule):
    """Future ego waypoints as text (see the module docstring for the file format).

    Args: drama_root (synthetic raw root, for the generator's trajectories), traj_dir (folder of
    ``train/val/test.json``; default ``<drama_root>/trajectory``), image_root, synthetic (generator
    settings, as DramaRolispDataModule), num_waypoints (6), decimals (2), and the shared frame /
    loader settings.
    """

    has_box = False

    def __init__(self, drama_root: str | None = None, traj_dir: str | None = None, image_root: str | None = None,
                 synthetic: dict | None = None, num_waypoints: int = 6, decimals: int = 2, video_size: int = 224,
                 num_frames: int = 5, hr_size: int = 1000, hr_frame: str = "last", num_hr_frames: int = 1,
                 batch_size: int = 8, num_workers: int = 0, on_bad_sample: str = "error",
                 limit_train: int | None = None, limit_val: int | None = None, limit_test: int | None = None,
                 prompt: str | None = QUESTION, seed: int | None = None, shuffle: bool = True, pin_memory: bool = False,
                 cache_frames: bool = False, eval_batch_size: int | None = None):
        super().__init__(video_size, num_frames, hr_size, hr_frame, num_hr_frames, batch_size, num_workers,
                         on_bad_sample, limit_train, limit_val, limit_test, prompt, seed, shuffle, pin_memory,
                         cache_frames=cache_frames, eval_batch_size=eval_batch_size)
        if drama_root is None and traj_dir is None:
            raise ValueError("TrajectoryQADataModule needs traj_dir, or drama_root with the synthetic generator's data")
        self.drama_root = _expand(drama_root, "drama_root") if drama_root else None
        self.traj_dir = _expand(traj_dir, "traj_dir") if traj_dir else self.drama_root / "trajectory"
        if image_root:
            self.image_root = _expand(image_root, "image_root")
        elif traj_dir is None:
            self.image_root = self.drama_root / "combined"
        else:
            self.image_root = self.traj_dir
        self.synthetic, self.num_waypoints, self.decimals = synthetic, int(num_waypoints), int(decimals)

    def prepare_data(self) -> None:
        if all((self.traj_dir / f"{s}.json").is_file() for s in SPLITS):
            return
        if self.drama_root is None:
            raise FileNotFoundError(f"{self.traj_dir} lacks train/val/test.json")
        if not (self.drama_root / "synthetic_scenes.jsonl").is_file():
            if self.synthetic is None:
                raise FileNotFoundError(
                    f"{self.traj_dir} lacks train/val/test.json and {self.drama_root} has no synthetic_scenes.jsonl "
                    f"(set `synthetic` to generate one, or write the files in the documented format)")
            from hilmd.data.datamodule import DramaRolispDataModule

            DramaRolispDataModule(str(self.drama_root), synthetic=self.synthetic).prepare_data()
        out = self.traj_dir
        with file_lock(out.parent / f".{out.name}.lock"):
            if all((out / f"{s}.json").is_file() for s in SPLITS):
                return
            tmp = out.parent / f".{out.name}.tmp"
            if tmp.exists():
                shutil.rmtree(tmp)
            counts = write_from_synthetic(self.drama_root, tmp)
            if out.exists():
                shutil.rmtree(out)
            tmp.rename(out)
            print(f"[TrajectoryQADataModule] wrote {counts} trajectory samples to {out}", file=sys.stderr)

    def setup(self, stage: str | None = None) -> None:
        if not all((self.traj_dir / f"{s}.json").is_file() for s in SPLITS):
            self.prepare_data()
        super().setup(stage)

    def load_split(self, split: str, skipped: Skipped) -> list[dict]:
        path = self.traj_dir / f"{split}.json"
        from hilmd.jsonio import read_json

        data = read_json(path, "trajectory QA file", RolispFormatError)
        if not isinstance(data, dict) or not isinstance(data.get("samples"), list):
            raise RolispFormatError(f"{path}: expected an object with a 'samples' list")
        out, seen = [], set()
        for k, s in enumerate(data["samples"]):
            where = f"{path}: sample #{k} (id {s.get('id')!r})" if isinstance(s, dict) else f"{path}: sample #{k}"
            bad = None
            if not isinstance(s, dict) or "id" not in s or "waypoints" not in s:
                bad = ("malformed", f"{where}: needs 'id' and 'waypoints'")
            elif s["id"] in seen:
                bad = ("duplicate_id", f"{where}: duplicate id")
            else:
                wps = s["waypoints"]
                ok = isinstance(wps, list) and all(isinstance(p, (list, tuple)) and len(p) == 2 and
                                                   all(isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)
                                                       for v in p)
                                                   for p in wps)
                if not ok:
                    bad = ("malformed_waypoints", f"{where}: waypoints must be a list of [x, y] numbers")
                elif len(wps) < self.num_waypoints:
                    bad = ("too_few_waypoints", f"{where}: {len(wps)} waypoints, {self.num_waypoints} needed")
                elif not (s.get("video") or s.get("frames")):
                    bad = ("missing_video", f"{where}: needs 'video' or 'frames'")
            if bad is None:
                root = self.image_root
                try:   # every file inside image_root
                    kf = path_inside(root, s["keyframe"], "keyframe") if s.get("keyframe") else None
                    video = path_inside(root, s["video"], "video") if s.get("video") else None
                    frames = [path_inside(root, f, "frame") for f in s["frames"]] if s.get("frames") else None
                except (ValueError, TypeError) as e:
                    bad = ("path_outside_root", f"{where}: {e}")
            if bad is not None:
                if self.on_bad_sample == "error":
                    raise RolispFormatError(bad[1])
                skipped.add(*bad)
                continue
            seen.add(s["id"])
            if video is None and frames is None and kf is not None:
                video = find_video(kf.parent)
            out.append({"id": s["id"], "image_id": s.get("image_id", s.get("keyframe") or s.get("video")),
                        "caption": format_waypoints(s["waypoints"][: self.num_waypoints], self.decimals),
                        "box": None, "keyframe": kf, "video": video, "frames": frames,
                        "prompt": s.get("question", self.prompt)})
        return check_files(out, self.on_bad_sample, skipped, str(path))
