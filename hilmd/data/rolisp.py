"""DRAMA-ROLISP files: the official COCO-caption format, loading with validation, statistics.

Format (``shared/data/README.md``, identical to the official ``val.json``)::

    {"annotations": [{"image_id": "/<seq>/<frameno>/frame_<frameno>.png", "caption": "...",
                      "id": 0, "width": 1920, "height": 1208, "boxes": [x1, y1, x2, y2]}],
     "images": [{"id": image_id, "file_name": image_id}],
     "type": "captions", "info": "dummy", "licenses": "dummy"}

``boxes`` is ONE normalized box. The annotation ``id`` is the key of every sample.

``python -m hilmd.data.rolisp stats FILE [--size-bins SMALL_MAX MEDIUM_MAX]`` prints JSON with
exactly the keys ``annotations, images, resolutions, size_bins, intentions, suggestions``.
Default size bins: normalized box area below (32/1000)^2 is small, below (96/1000)^2 medium, else
large (COCO's thresholds on the 1000x1000 HR input; a setting, not a fact of the paper).
"""

from __future__ import annotations

import argparse
import json
import math
import re
import sys
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path

DEFAULT_SIZE_BINS = ((32 / 1000) ** 2, (96 / 1000) ** 2)
CAPTION_RE = re.compile(r"^(?P<risk>.*?)\. The ego car (?P<intention>.*?)\. Please (?P<suggestion>.*?)\.?$", re.S)
BOX_TOL = 1e-6


class RolispFormatError(ValueError):
    """A ROLISP file or one of its records breaks the format; the message names file and record."""


@dataclass
class Skipped:
    """Records left out with ``on_bad_sample: skip``: counted by reason, with examples."""

    counts: Counter = field(default_factory=Counter)
    examples: dict = field(default_factory=dict)

    def add(self, reason: str, message: str) -> None:
        self.counts[reason] += 1
        self.examples.setdefault(reason, message)

    def total(self) -> int:
        return sum(self.counts.values())

    def merge(self, other: Skipped) -> None:
        for k, v in other.counts.items():
            self.counts[k] += v
        for k, v in other.examples.items():
            self.examples.setdefault(k, v)

    def report(self, name: str = "") -> str:
        if not self.counts:
            return f"{name}: no samples skipped"
        parts = ", ".join(f"{k}: {v}" for k, v in sorted(self.counts.items()))
        ex = "; ".join(f"e.g. {v}" for v in self.examples.values())
        return f"{name}: skipped {self.total()} samples ({parts}); {ex}"


def parse_caption(caption: str) -> tuple[str, str, str] | None:
    """``(risk sentence, intention, suggestion)`` of a ROLISP caption, None when it does not parse."""
    m = CAPTION_RE.match(caption.strip())
    if m is None:
        return None
    return m["risk"], m["intention"], m["suggestion"]


def box_area(b) -> float:
    return max(0.0, b[2] - b[0]) * max(0.0, b[3] - b[1])


def size_bin(b, thresholds=DEFAULT_SIZE_BINS) -> str:
    a = box_area(b)
    return "small" if a < thresholds[0] else "medium" if a < thresholds[1] else "large"


def _check_annotation(a, k: int, path: str) -> tuple[str, str] | None:
    """(reason, message) when annotation k is bad, else None."""
    where = f"{path}: annotation #{k}"
    if not isinstance(a, dict):
        return "malformed", f"{where} is not an object"
    missing = [key for key in ("image_id", "caption", "id", "width", "height", "boxes") if key not in a]
    if missing:
        return "malformed", f"{where} (id {a.get('id')!r}) lacks keys {missing}"
    where = f"{path}: annotation #{k} (id {a['id']!r}, image {a['image_id']!r})"
    if not isinstance(a["id"], (int, str)) or isinstance(a["id"], bool):
        return "malformed", f"{where}: id must be an int or a string"
    if not isinstance(a["image_id"], str) or not a["image_id"]:
        return "malformed", f"{where}: image_id must be a non-empty string"
    if not isinstance(a["caption"], str) or not a["caption"].strip():
        return "empty_caption", f"{where}: empty caption"
    for key in ("width", "height"):
        v = a[key]
        if not isinstance(v, int) or isinstance(v, bool) or v <= 0:
            return "malformed", f"{where}: {key} must be a positive int, got {v!r}"
    b = a["boxes"]
    if (not isinstance(b, list) or len(b) != 4
            or not all(isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) for v in b)):
        return "malformed_box", f"{where}: boxes must be 4 finite numbers [x1, y1, x2, y2], got {b!r}"
    if any(v < -BOX_TOL or v > 1 + BOX_TOL for v in b):
        return "box_outside_image", f"{where}: box {b} is outside the image (normalized coordinates must be in [0, 1])"
    if b[2] - b[0] <= 0 or b[3] - b[1] <= 0:
        return "zero_area_box", f"{where}: box {b} has zero area"
    return None


def load_rolisp(path: str | Path, on_bad_sample: str = "error", skipped: Skipped | None = None) -> list[dict]:
    """The valid annotations of a ROLISP file, in file order.

    A bad record (malformed, empty caption, zero-area or out-of-image box, duplicate id) raises
    :class:`RolispFormatError` naming the file and the record, or with ``on_bad_sample="skip"`` is
    left out and counted in ``skipped``. A file that is not JSON or not in the format always raises.
    """
    if on_bad_sample not in ("error", "skip"):
        raise ValueError(f"on_bad_sample must be 'error' or 'skip', got {on_bad_sample!r}")
    path = str(path)
    from hilmd.jsonio import read_json

    data = read_json(path, "ROLISP file", RolispFormatError)
    if not isinstance(data, dict) or not isinstance(data.get("annotations"), list):
        raise RolispFormatError(f"{path}: not a ROLISP file (expected an object with an 'annotations' list)")
    skipped = Skipped() if skipped is None else skipped
    out, seen = [], {}
    for k, a in enumerate(data["annotations"]):
        bad = _check_annotation(a, k, path)
        if bad is None and a["id"] in seen:
            bad = ("duplicate_id", f"{path}: annotation #{k} repeats id {a['id']!r} of annotation #{seen[a['id']]}")
        if bad is not None:
            if on_bad_sample == "error":
                raise RolispFormatError(bad[1])
            skipped.add(*bad)
            continue
        seen[a["id"]] = k
        out.append(a)
    return out


def stats(annotations: list[dict], size_bins=DEFAULT_SIZE_BINS) -> dict:
    """The statistics of ``python -m hilmd.data.rolisp stats`` (exactly the issue's keys)."""
    res = Counter(f"{a['width']}x{a['height']}" for a in annotations)
    bins = Counter({"small": 0, "medium": 0, "large": 0})
    intentions, suggestions = Counter(), Counter()
    for a in annotations:
        bins[size_bin(a["boxes"], size_bins)] += 1
        p = parse_caption(a["caption"])
        if p is None:
            intentions["<unparsed>"] += 1
            suggestions["<unparsed>"] += 1
        else:
            intentions[p[1]] += 1
            suggestions[p[2]] += 1
    return {
        "annotations": len(annotations),
        "images": len({a["image_id"] for a in annotations}),
        "resolutions": dict(res.most_common()),
        "size_bins": {"thresholds": [float(size_bins[0]), float(size_bins[1])],
                      "counts": {k: bins[k] for k in ("small", "medium", "large")}},
        "intentions": dict(intentions.most_common()),
        "suggestions": dict(suggestions.most_common()),
    }


def write_rolisp(path: str | Path, annotations: list[dict]) -> None:
    """Write a ROLISP file in the official layout (images = distinct image ids, first-seen order)."""
    images, seen = [], set()
    for a in annotations:
        if a["image_id"] not in seen:
            seen.add(a["image_id"])
            images.append({"id": a["image_id"], "file_name": a["image_id"]})
    path = Path(path)
    tmp = path.with_name(f".{path.name}.tmp")
    with open(tmp, "w") as f:
        json.dump({"annotations": annotations, "images": images, "type": "captions", "info": "dummy",
                   "licenses": "dummy"}, f)
    tmp.replace(path)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m hilmd.data.rolisp")
    sub = p.add_subparsers(dest="cmd", required=True)
    s = sub.add_parser("stats", help="JSON statistics of a ROLISP file")
    s.add_argument("file")
    s.add_argument("--size-bins", nargs=2, type=float, metavar=("SMALL_MAX", "MEDIUM_MAX"),
                   default=list(DEFAULT_SIZE_BINS), help="normalized-area thresholds")
    s.add_argument("--on-bad-sample", choices=["error", "skip"], default="error")
    a = p.parse_args(argv)
    if a.size_bins[0] > a.size_bins[1]:
        p.error(f"--size-bins must be increasing, got {a.size_bins}")
    skipped = Skipped()
    try:
        anns = load_rolisp(a.file, a.on_bad_sample, skipped)
    except RolispFormatError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    print(json.dumps(stats(anns, tuple(a.size_bins)), indent=1))
    if skipped.total():
        print(skipped.report(a.file), file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
