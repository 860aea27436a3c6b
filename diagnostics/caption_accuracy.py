"""Is each part of a run's generated captions right? (``hilmd.evaluation.parts``)

``python -m diagnostics.caption_accuracy RUN_DIR [RUN_DIR ...] [--references FILE] [--by-row]``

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
import sys
from pathlib import Path

from hilmd.evaluation.parts import COLUMNS, run_accuracy, summarize, sweep_row


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("runs", nargs="+", type=Path)
    ap.add_argument("--references", type=Path, default=None, help="ROLISP file (default: each run's test split)")
    ap.add_argument("--by-row", action="store_true", help="mean ± std over the seeds of each sweep row")
    a = ap.parse_args(argv)
    results: dict[str, list[dict]] = {}
    prior = None
    for run in a.runs:
        acc = run_accuracy(run, a.references)
        prior = prior or acc
        results.setdefault(sweep_row(run) if a.by_row else run.name, []).append(acc)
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
