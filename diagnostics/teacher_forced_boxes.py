"""Boxes of a trained run when H reads the reference answer instead of the generated one.

``python -m diagnostics.teacher_forced_boxes RUN_DIR [RUN_DIR ...] [--split val|test] [--batches N]``

RUN_DIR is a CLI run directory (``config.yaml`` + ``checkpoints/final.ckpt``; every sweep cell is
one). The test metrics read H after generation, so a box can be wrong because the caption named
the wrong object or because the detector could not find the object it was told about. This
separates the two: with teacher forcing (the reference caption in the LLM's input, exactly the
training pass) the mIoU measures localization given the right identification. Prints one line
per run: the mIoU with generated captions (from ``test_metrics.json``) and with the reference.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np
import torch


def teacher_forced_miou(run: Path, split: str, batches: int | None) -> float | None:
    """None when the run has no trained detector head: its boxes are written as text (nothing to
    force), or it is Table joint's caption model (``loss.mode: caption_only``, the head never trained)."""
    from hilmd.cli import load_run
    from hilmd.model.detector import box_iou

    model, dm = load_run(run)
    if model.detector is None or not model.criterion.trains_detector:
        return None
    dm.setup("test" if split == "test" else "fit")
    loader = dm.test_dataloader() if split == "test" else dm.val_dataloader()
    ious = []
    with torch.no_grad():
        for i, batch in enumerate(loader):
            if batches is not None and i >= batches:
                break
            _, det = model(batch)
            keep = batch["has_box"]
            ious += box_iou(model.detector.predict(det)[keep], batch["box"][keep].float()).tolist()
    return 100 * float(np.mean(ious))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("runs", nargs="+", type=Path)
    ap.add_argument("--split", default="test", choices=["val", "test"])
    ap.add_argument("--batches", type=int, default=None)
    a = ap.parse_args(argv)
    for run in a.runs:
        metrics = json.loads((run / "test_metrics.json").read_text()) if (run / "test_metrics.json").is_file() else {}
        tf = teacher_forced_miou(run, a.split, a.batches)
        forced = "no detector head" if tf is None else f"{tf:.1f}"
        print(f"{run.name}: mIoU generated {metrics.get('miou', float('nan')):.1f}  "
              f"teacher-forced ({a.split}) {forced}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
