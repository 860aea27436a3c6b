"""``python -m hilmd.profile``: the command line of the profile (the resolution figure, ``--params``,
``--bases``), kept apart from ``resolution`` and ``bases`` so that neither imports the other's caller."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from hilmd.profiling import bases
from hilmd.profiling.memory import MEMORY_METHOD
from hilmd.profiling.resolution import __doc__ as _RESOLUTION_DOC
from hilmd.profiling.resolution import (
    markdown_table,
    parameter_counts,
    params_table,
    profile,
    reading,
    reading_table,
    write_outputs,
)


def _backbones() -> tuple[str, ...]:
    """The ``--hrs-encoder`` choices: the names registered when the command runs."""
    from hilmd.model.hrs_encoder import BACKBONES

    return BACKBONES.names()


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m hilmd.profile", description=_RESOLUTION_DOC.split("\n")[0])
    p.add_argument("--resolutions", type=int, nargs="+", default=None,
                   help="sides R (default 224 336 400 448 672 1000; with --bases 336 448 672 1000)")
    p.add_argument("--bases", action="store_true",
                   help="the modern bases (LLaVA-1.5, Qwen2.5-VL) at 7B: their own path at R vs + SPS "
                        "(hilmd.profiling.bases) -> <out>/bases_cost.{md,json,png}")
    p.add_argument(
        "--counting",
        choices=["flops", "macs"],
        default="flops",
        help="flops: 2 per multiply-add (default); macs: multiply-adds",
    )
    p.add_argument("--json", action="store_true", help="print only the JSON rows")
    p.add_argument("--out", type=Path, default=Path("results/profile"))
    p.add_argument(
        "--params", action="store_true", help="print trainable parameter counts per part at paper size"
    )
    p.add_argument(
        "--reading",
        action="store_true",
        help="the baseline's counts under each counting (all / modules / paper) x text setting",
    )
    p.add_argument(
        "--text",
        choices=["full", "visual"],
        default="full",
        help="full: the prompt and a ROLISP answer beside the 32 visual tokens; visual: the visual "
        "tokens, a bos and a one-word answer",
    )
    p.add_argument(
        "--hrs-encoder",
        default=None,
        choices=_backbones(),
        help="HRS encoder of the hilmd rows (default: configs/hilmd.yaml's, the paper's CNN)",
    )
    args = p.parse_args(argv)
    if args.bases:
        rows, skipped = bases.profile(args.resolutions or bases.DEFAULT_RESOLUTIONS)
        print(bases.write_outputs(rows, skipped, args.out))
        print(f"wrote {args.out}/bases_cost.{{md,json,png}}", file=sys.stderr)
        return 0
    if args.resolutions is None:
        args.resolutions = [224, 336, 400, 448, 672, 1000]
    if args.params:
        print(params_table(parameter_counts()))
        return 0
    if args.reading:
        rows = reading(args.counting)
        print(reading_table(rows))
        args.out.mkdir(parents=True, exist_ok=True)
        (args.out / "reading.json").write_text(json.dumps(rows, indent=1))
        return 0
    rows = profile(args.resolutions, args.counting, args.hrs_encoder, args.text)
    if args.json:
        keys = ("model", "resolution", "flops", "train_memory_gb")
        print(json.dumps({"rows": [{k: r[k] for k in keys} for r in rows], "counting": args.counting}))
    else:
        print(markdown_table(rows, args.counting))
        print(f"\nmemory: {MEMORY_METHOD}")
    write_outputs(rows, args.counting, args.out)
    if not args.json:
        print(f"wrote {args.out}/resolution_cost.{{md,csv,json,png}}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
