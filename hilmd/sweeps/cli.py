"""``python -m hilmd.sweep run|table sweeps/<name>.yaml``: run a table of the paper, render it.

    python -m hilmd.sweep run sweeps/ablation-adapters.yaml [--scale smoke|tiny|paper] [--seeds N]
        [--out results/] [--only ROW ...] [--dry-run] [--timeout S] [--jobs N] [--cli "python other_cli.py"]
    python -m hilmd.sweep table sweeps/ablation-adapters.yaml [--scale S] [--out results/]
        [--from-wandb ENTITY/PROJECT/SWEEP_ID]
    python -m hilmd.sweep check sweeps/ablation-adapters.yaml [--scale S] [--only ROW ...]
    python -m hilmd.sweep list

``run`` expands the W&B grid locally (no W&B server), runs each cell not yet finished as
``hilmd.cli fit ... --test_after_fit=true`` in its own process (W&B offline unless ``WANDB_MODE``
says otherwise), then renders ``results/<name>/table.{md,csv,png}``. It exits 1 when a cell failed
(the others still run). ``table`` re-renders from the finished cells, or from a W&B sweep's runs.
"""

from __future__ import annotations

import argparse
import shlex
import sys
from pathlib import Path

from hilmd.env import setup_environment


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m hilmd.sweep", description=__doc__.split("\n\n")[0])
    sub = p.add_subparsers(dest="command", required=True)

    def common(sp):
        sp.add_argument("sweep", type=Path, help="sweeps/<name>.yaml")
        sp.add_argument("--scale", default="tiny", choices=["smoke", "tiny", "paper"])
        sp.add_argument("--out", type=Path, default=Path("results"))

    r = sub.add_parser("run", help="run or resume a sweep, then render its table")
    common(r)
    r.add_argument("--seeds", type=int, default=1, help="seeds 0..N-1 (mean ± std in the table)")
    r.add_argument("--only", nargs="+", metavar="ROW", help="only these rows (label or its slug)")
    r.add_argument("--dry-run", action="store_true", help="print the cells and their commands")
    r.add_argument("--timeout", type=float, default=None, help="seconds a cell may run")
    r.add_argument(
        "--cli", default=None, help="command prefix instead of `python -m hilmd.cli` (also $HILMD_SWEEP_CLI)"
    )
    r.add_argument("--no-artifacts", action="store_true", help="do not call the stage-0 hook")
    r.add_argument("--no-check", action="store_true", help="skip the preflight check (`check`) of the cells")
    r.add_argument(
        "--jobs", type=int, default=1,
        help="cells run at a time: on CPU each gets cores/jobs torch threads, on a GPU node one GPU "
        "each, round-robin (default 1)",
    )

    t = sub.add_parser("table", help="render the table without running")
    common(t)
    t.add_argument("--from-wandb", metavar="ENTITY/PROJECT/SWEEP_ID", default=None)

    c = sub.add_parser("check", help="resolve every cell's config and build its model on meta (seconds)")
    c.add_argument("sweep", type=Path, nargs="+", help="sweeps/<name>.yaml (several: each in turn)")
    c.add_argument("--scale", default="tiny", choices=["smoke", "tiny", "paper"])
    c.add_argument("--only", nargs="+", metavar="ROW", help="only these rows (label or its slug)")

    sub.add_parser("list", help="list the sweep files")
    return p


def main(argv: list[str] | None = None, wandb_api=None) -> int:
    setup_environment()
    from hilmd.sweeps import render as render_mod
    from hilmd.sweeps.runner import collect_local, failures_local, run_sweep, sweep_lock
    from hilmd.sweeps.spec import load_sweep, sweep_files

    args = _parser().parse_args(argv)
    if args.command == "list":
        for f in sweep_files(Path("sweeps")):
            print(f)
        return 0
    if args.command == "check":
        from hilmd.sweeps.check import check_files

        return check_files(args.sweep, args.scale, args.only)
    sweep = load_sweep(args.sweep)
    if args.command == "run":
        run = run_sweep(
            sweep,
            scale=args.scale,
            seeds=list(range(max(1, args.seeds))),
            out=args.out,
            only=args.only,
            dry_run=args.dry_run,
            cli=shlex.split(args.cli) if args.cli else None,
            artifacts=not args.no_artifacts,
            timeout=args.timeout,
            jobs=args.jobs,
            check=not args.no_check,
        )
        if args.dry_run:
            return 0
        with sweep_lock(args.out.resolve() / sweep.name):
            results = collect_local(sweep, args.out, args.scale)
            failures = failures_local(sweep, args.out, args.scale)
            for r in run.failed:   # also the cells whose directory could not take a record
                failures.setdefault(r.cell.label, (r.error or "").strip())
            render_mod.render(sweep, results, args.scale, args.out / sweep.name, failures)
        print(f"[sweep] table: {args.out / sweep.name / 'table.md'}")
        if run.failed:
            print(
                f"[sweep] {len(run.failed)} cell(s) failed: {', '.join(r.cell.dirname for r in run.failed)}",
                file=sys.stderr,
            )
            return 1
        return 0
    if args.from_wandb:
        from hilmd.sweeps.wandb_source import collect_wandb

        results = collect_wandb(sweep, args.from_wandb, api=wandb_api)
        render_mod.render(
            sweep, results, args.scale, args.out / sweep.name, source=f"wandb:{args.from_wandb}"
        )
    else:
        with sweep_lock(args.out.resolve() / sweep.name):
            results = collect_local(sweep, args.out, args.scale)
            render_mod.render(
                sweep, results, args.scale, args.out / sweep.name, failures_local(sweep, args.out, args.scale)
            )
    print(f"[sweep] table: {args.out / sweep.name / 'table.md'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
