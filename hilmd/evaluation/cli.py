"""``python -m hilmd.evaluate --annotations A.json --predictions P.json [--out M.json]``.

Prints the metrics JSON (DESIGN §6 keys, ×100) with the size bins it used, and writes it to ``--out``.
``--annotations`` is an official-format ROLISP file (``{"annotations": [...]}``) or a plain list;
``--predictions`` a JSON list of ``{"id", "image_id", "caption", "boxes"}`` (or ``{"predictions": [...]}``).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from hilmd.evaluation import DEFAULT_SIZE_BINS, METRIC_GROUPS, SpiceConfig, compute_metrics
from hilmd.evaluation.metrics import match_predictions, normalize_annotations


def _load(path: str, key: str):
    try:
        text = Path(path).read_text(encoding="utf-8")
    except UnicodeDecodeError as e:
        raise SystemExit(f"{path}: not UTF-8 text (byte {e.start}: {e.reason}); the {key} must be a UTF-8 "
                         f"JSON file") from None
    except OSError as e:
        raise SystemExit(f"{path}: cannot read the {key} file: {e.strerror or e}") from None
    try:
        data = json.loads(text)
    except json.JSONDecodeError as e:
        raise SystemExit(f"{path}: malformed JSON at line {e.lineno} column {e.colno}: {e.msg}") from None
    if isinstance(data, dict) and key in data:
        data = data[key]
    if not isinstance(data, list):
        raise SystemExit(f"{path}: expected a JSON list (or an object with a {key!r} list)")
    return data


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m hilmd.evaluate", description=__doc__.split("\n")[0])
    p.add_argument("--annotations", required=True, help="ROLISP annotation file (official format)")
    p.add_argument("--predictions", required=True, help="predictions JSON list")
    p.add_argument("--out", help="where to write the metrics JSON")
    p.add_argument("--metrics", nargs="+", default=None,
                   help=f"metric groups (default: bleu meteor rouge_l cider iou); known: {' '.join(METRIC_GROUPS)}")
    p.add_argument("--size-bins", nargs=2, type=float, metavar=("SMALL", "MEDIUM"), default=list(DEFAULT_SIZE_BINS),
                   help="normalized-area thresholds of the small and medium bins (default: (32/1000)^2 (96/1000)^2)")
    p.add_argument("--spice-java", help=f"Java 8 binary for SPICE (or ${SpiceConfig.ENV_JAVA})")
    p.add_argument("--corenlp-dir", help=f"folder with the CoreNLP 3.6.0 jars for SPICE (or ${SpiceConfig.ENV_CORENLP})")
    p.add_argument("--semantic-model", help="folder of the sentence-embedding model (semantic_sim)")
    p.add_argument("--trajectory-steps", type=int, default=6, help="waypoints asked for (trajectory)")
    return p


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    spice = None
    if args.spice_java or args.corenlp_dir:
        env = SpiceConfig.from_env()
        spice = SpiceConfig(java=args.spice_java or (env.java if env else ""),
                            corenlp_dir=args.corenlp_dir or (env.corenlp_dir if env else ""))
    annotations, predictions = _load(args.annotations, "annotations"), _load(args.predictions, "predictions")
    for path, check in ((args.annotations, lambda: normalize_annotations(annotations)),
                        (args.predictions, lambda: match_predictions(normalize_annotations(annotations), predictions))):
        try:   # a bad record is named with its file
            check()
        except (ValueError, TypeError) as e:
            print(f"error: {path}: {e}", file=sys.stderr)
            return 2
    try:
        metrics = compute_metrics(annotations, predictions,
                                  metrics=args.metrics, size_bins=tuple(args.size_bins), spice=spice,
                                  semantic_model=args.semantic_model, trajectory_steps=args.trajectory_steps)
    except (ValueError, RuntimeError) as e:
        msg = str(e)   # a record's error is named with its file
        where = args.predictions if msg.startswith("prediction") else args.annotations \
            if msg.startswith("annotation") else None
        print(f"error: {where + ': ' if where else ''}{msg}", file=sys.stderr)
        return 2
    text = json.dumps(metrics, indent=2)
    print(text)
    bins = metrics.get("size_bins")
    if bins:
        print(f"size bins (normalized GT box area): small < {bins['small_max_area']:.6g} "
              f"(n={bins['n_small']}), medium < {bins['medium_max_area']:.6g} (n={bins['n_medium']}), "
              f"large (n={bins['n_large']})", file=sys.stderr)
    if args.out:
        Path(args.out).parent.mkdir(parents=True, exist_ok=True)
        Path(args.out).write_text(text + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
