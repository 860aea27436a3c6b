"""Is each part of a run's generated captions right? (``hilmd.evaluation.parts``)

``python benchmarks/caption_accuracy.py RUN_DIR [RUN_DIR ...] [--references FILE] [--by-row]``

RUN_DIR is a CLI run directory with ``test_predictions.json`` (every sweep cell is one); the
reference captions are the run's own test split (``config.yaml``'s ``rolisp_dir``, else
``<drama_root>/rolisp/test.json``) unless ``--references`` names a ROLISP file. Prints, per run
(or per sweep row, mean ± std over its seeds, with ``--by-row``), the exact-match accuracy of the
risk-object sentence, the object's colour and kind, the intention and the suggestion, each beside
the accuracy of always writing the split's most frequent sentence, and how collapsed the captions
are (distinct captions, share of the most frequent one).
"""

from __future__ import annotations

import argparse
import json
import re
import sys
from pathlib import Path

import yaml

from hilmd.evaluation.parts import part_accuracy, summarize

COLUMNS = ("object", "risk", "intention", "suggestion")


def references_of(run: Path) -> Path:
    data = yaml.safe_load((run / "config.yaml").read_text())["data"]["init_args"]
    root = Path(data["rolisp_dir"]) if data.get("rolisp_dir") else Path(data["drama_root"]) / "rolisp"
    return root / "test.json"


def load_captions(path: Path, what: str) -> dict[str, str]:
    items = json.loads(path.read_text())
    items = items["annotations"] if isinstance(items, dict) else items
    out = {}
    for k, item in enumerate(items):
        if "image_id" not in item or "caption" not in item:
            raise ValueError(f"{path}: {what} record {k} has no image_id / caption")
        out[item["image_id"]] = item["caption"]
    return out


def row_name(run: Path) -> str:
    return re.sub(r"-seed\d+-[0-9a-f]+$", "", run.name)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("runs", nargs="+", type=Path)
    ap.add_argument("--references", type=Path, default=None, help="ROLISP file (default: each run's test split)")
    ap.add_argument("--by-row", action="store_true", help="mean ± std over the seeds of each sweep row")
    a = ap.parse_args(argv)
    results: dict[str, list[dict]] = {}
    prior = None
    for run in a.runs:
        ref_path = a.references or references_of(run)
        refs = load_captions(ref_path, "reference")
        preds = load_captions(run / "test_predictions.json", "prediction")
        acc = part_accuracy(preds, refs)
        prior = prior or acc
        results.setdefault(row_name(run) if a.by_row else run.name, []).append(acc)
    width = max(len(k) for k in results)
    print(f"{'run':{width}}  " + "  ".join(f"{c:>12}" for c in COLUMNS) + "  distinct  mode share")
    print(f"{'(most frequent sentence)':{width}}  " + "  ".join(f"{prior[c + '_prior']:12.1f}" for c in COLUMNS))
    for name, rows in results.items():
        s = summarize(rows)
        cells = "  ".join(f"{s[c][0]:6.1f} ± {s[c][1]:3.1f}" for c in COLUMNS)
        print(f"{name:{width}}  {cells}  {s['distinct'][0]:8.0f}  {s['mode_share'][0]:9.1f}%")
    return 0


if __name__ == "__main__":
    sys.exit(main())
