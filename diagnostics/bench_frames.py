"""Frame-loading throughput (clips/s, one process) at the tiny and the paper resolutions.

``python -m diagnostics.bench_frames [--clips N] [--out data/bench_frames]``

Generates synthetic raw DRAMA data (tiny: 512x320 keyframes, 256x160 GIF clips; paper: 1920x1208
keyframes like the Honda camera, 960x604 GIFs) once under ``--out``, then times
``ClipLoader.load`` (L=5 frames -> video_size², the keyframe PNG -> hr_size²):
tiny = 64² video + 256² HR, paper = 224² video + 1000² HR.
"""

import argparse
import json
import time
from pathlib import Path

import cv2

from hilmd.data.frames import ClipLoader, find_video
from hilmd.data.synthetic import GenConfig, generate

SETTINGS = {
    "tiny": dict(gen=dict(width=512, height=320), video_size=64, hr_size=256),
    "paper": dict(gen=dict(width=1920, height=1208), video_size=224, hr_size=1000),
}


def main():
    p = argparse.ArgumentParser()
    p.add_argument("--clips", type=int, default=24)
    p.add_argument("--out", default="data/bench_frames")
    p.add_argument("--threads", type=int, default=1, help="cv2.setNumThreads (a DataLoader worker uses 1)")
    a = p.parse_args()
    cv2.setNumThreads(a.threads)
    results = {}
    for name, s in SETTINGS.items():
        root = Path(a.out) / name
        if not (root / "integrated_output_v2.json").is_file():
            info = generate(root, GenConfig(clips=a.clips, seed=0, invalid_fraction=0.0, **s["gen"]), progress=False)
            print(f"{name}: generated {a.clips} clips in {info['seconds']} s ({info['mb']} MB)")
        kfs = sorted((root / "combined").rglob("frame_*.png"))[: a.clips]
        loader = ClipLoader(s["video_size"], 5, s["hr_size"], "last", 1)
        loader.load(kfs[0], find_video(kfs[0].parent), "warmup")
        t = time.perf_counter()
        for kf in kfs:
            loader.load(kf, find_video(kf.parent), kf.name)
        dt = time.perf_counter() - t
        results[name] = {"clips_per_s": round(len(kfs) / dt, 1), "clips": len(kfs),
                         "video": s["video_size"], "hr": s["hr_size"], "keyframe": f"{s['gen']['width']}x{s['gen']['height']}"}
        print(f"{name}: {results[name]['clips_per_s']} clips/s ({len(kfs)} clips, video {s['video_size']}², "
              f"HR {s['hr_size']}² from {results[name]['keyframe']} keyframes)")
    print(json.dumps(results))


if __name__ == "__main__":
    main()
