"""``python -m hilmd.report [--sweeps NAME ...] [--results results] [--out docs/results.md]``.

Assembles ``docs/results.md`` from what the sweep runner wrote -- never typed by hand: for each
sweep, the command that produced it, the machine, the cells' wall times, the rendered table
(``results/<name>/table.md``) and its chart (copied to ``docs/results/<name>.png``), the captions
part by part (``hilmd.evaluation.parts``, from the cells' test predictions); and the stage-0
record (``artifacts/<recipe>/stage0.json``). Before them: the hand-written stable findings
(``--intro docs/results_notes.md``) and a link to the dated measurements (``docs/log.md``).
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
import time
from pathlib import Path

from hilmd.env import project_root


def _cells(sweep_dir: Path) -> list[dict]:
    cells = []
    for p in sorted(sweep_dir.glob("*/cell.json")):
        try:
            cells.append(dict(json.loads(p.read_text()), _dir=str(p.parent)))
        except json.JSONDecodeError:
            continue
    return cells


def _machine(cells: list[dict]) -> str:
    """The cells' machine from their records (``cell.json``'s ``machine``): CPU model, cores, the
    class of machines the numbers hold on (``hilmd.machine.machine_class``); each distinct one once.
    Cells recorded before the machine was: "not recorded" (never this machine's, which is not theirs)."""
    from hilmd.machine import machine_class

    seen: list[str] = []
    for c in cells:
        m = c.get("machine")
        if not m:
            continue
        cpu = (m.get("cpu") or {}).get("model") or "unknown CPU"
        text = f"{cpu}, {m.get('cpu_count') or '?'} CPUs, {m.get('platform') or '?'}; numbers of the class: {machine_class(m)}"
        if text not in seen:
            seen.append(text)
    return " | ".join(seen) or "not recorded in the cells"


def sweep_section(name: str, results: Path, docs_dir: Path) -> str:
    from hilmd.sweeps.spec import make_target

    sweep_dir = results / name
    table = sweep_dir / "table.md"
    target = make_target(name, project_root() / "sweeps")   # its paper file's kind: table-<name> | figure-<name>
    if not table.is_file():
        return f"## {name}\n\nNot run yet: `make {target}`.\n"
    meta = json.loads((sweep_dir / "sweep.json").read_text()) if (sweep_dir / "sweep.json").is_file() else {}
    cells = _cells(sweep_dir)
    done = [c for c in cells if c.get("status") == "done" and c.get("scale") == meta.get("scale")]
    failed = [c for c in cells if c.get("status") == "failed" and c.get("scale") == meta.get("scale")]
    wall = sum(float(c.get("wall_time_s") or 0) for c in done)
    seeds = meta.get("seeds") or []
    lines = [f"## {name}", ""]
    cmd = f"make {target} SCALE={meta.get('scale', 'tiny')} SEEDS={len(seeds) or 1}"
    lines += [f"Command: `{cmd}` (`python -m hilmd.sweep run sweeps/{name}.yaml --scale "
              f"{meta.get('scale', 'tiny')} --seeds {len(seeds) or 1}`).", ""]
    per = [float(c.get("wall_time_s") or 0) for c in done]
    if per:
        lines.append(f"{len(done)} cells finished ({len(failed)} failed), {wall / 60:.1f} min of cell wall time "
                     f"(per cell {min(per):.0f}–{max(per):.0f} s), peak RSS up to "
                     f"{max(float(c.get('peak_rss_mib') or 0) for c in done):.0f} MiB; machine: {_machine(done)}.")
        commits = sorted({(c.get("git") or {}).get("commit") or c.get("git_commit") or "?" for c in done})
        lines.append(f"Code: commit(s) {', '.join(x[:10] for x in commits)}.")
        lines.append("")
    lines.append(table.read_text().strip())
    png = sweep_dir / "table.png"
    if png.is_file():
        docs_dir.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(png, docs_dir / f"{name}.png")
        lines += ["", f"![{name}](results/{name}.png)"]
    parts = captions_section(done, table.read_text())
    if parts:
        lines += ["", parts]
    return "\n".join(lines) + "\n"


def captions_section(cells: list[dict], table: str = "") -> str:
    """The cells' generated captions, sentence by sentence (``hilmd.evaluation.parts``), rows in the
    order of ``table``; empty when no cell kept its test predictions or its test split is not on
    this machine."""
    from hilmd.evaluation.parts import parts_table, references_of, run_accuracy

    rows: dict[str, list[dict]] = {}
    for c in cells:
        run = Path(c["_dir"])
        if not (run / "test_predictions.json").is_file() or not (run / "config.yaml").is_file():
            continue
        refs = references_of(run)
        if not refs.is_file():
            continue
        rows.setdefault(c.get("label") or run.name, []).append(run_accuracy(run, refs))
    if not rows:
        return ""
    def place(label: str) -> int:   # where the row is in the rendered table; a row not there goes last
        at = table.find(f"| {label} |")
        return at if at >= 0 else len(table)

    rows = dict(sorted(rows.items(), key=lambda kv: place(kv[0])))
    return ("Captions, part by part (exact match of each sentence against the reference, %, mean ± std "
            "over seeds; *object* is the risk object's colour and kind; the first line is the accuracy of "
            "writing the test split's most frequent sentence every time; "
            "`python -m diagnostics.caption_accuracy --by-row results/<sweep>/*-seed*/`):\n\n"
            + parts_table(rows))


def stage0_section(root: Path) -> str:
    from hilmd.artifacts import RECIPE_VERSION

    rec_path = root / "artifacts" / RECIPE_VERSION / "stage0.json"
    if not rec_path.is_file():
        return "## Stage 0\n\nNot built yet: `make artifacts`.\n"
    rec = json.loads(rec_path.read_text())
    t = rec["times_s"]
    r = rec["results"]
    rows = [
        "| artifact | what | result | time |", "|---|---|---|---|",
        f"| tokenizer | byte-level BPE | vocabulary {r['tokenizer']['vocab_size']} | {t['tokenizer']:.0f} s |",
        f"| llm | tiny Llama ({r['llm']['params'] / 1e6:.2f}M) LM on the ROLISP language | final loss "
        f"{r['llm']['final_loss']:.3f} | {t['llm']:.0f} s |",
    ]
    if "final_visual_loss" in r["llm"]:
        rows.append(
            f"| projection | linear CLIP → LLM, trained with the LLM on every other step (visual tokens in the "
            f"image slot) | answer loss {r['llm']['final_visual_loss']:.3f} | (in llm) |")
    rows.append(
        f"| clip | tiny CLIP ({r['clip']['params'] / 1e6:.2f}M), contrastive | image→text top-1 "
        f"{r['clip']['image_to_text_acc']:.2f} (chance {r['clip']['chance_acc']:.3f}) | {t['clip']:.0f} s |")
    shapes = {"resnet50": "ResNet-50-shaped", "vit_b": "ViT-B-shaped"}
    for b, shape in shapes.items():   # stage 0 builds a backbone only for a sweep that names it
        if b in r:
            rows.append(f"| {b} | {shape} ({r[b]['params'] / 1e6:.2f}M), crop classification | train acc "
                        f"{r[b]['train_acc']:.2f} (majority {r[b]['majority_acc']:.2f}) | {t[b]:.0f} s |")
    info = rec.get("run_info") or {}
    # the machine as the cells name theirs (its CPU and the class its numbers hold on), where recorded
    where = (_machine([{"machine": info["hardware"]}]) if info.get("hardware")
             else f"{info.get('platform', '?')}, {info.get('cpu_count', '?')} CPUs")
    return ("## Stage 0 (`make artifacts`)\n\n"
            f"Recipe {rec['recipe']['version']}, rendering {t['render']:.0f} s, total {t['total']:.0f} s on "
            f"{where}, commit "
            f"{((info.get('git') or {}).get('commit') or '?')[:10]}.\n\n" + "\n".join(rows) + "\n")


LOG = "log.md"   # beside the report: the dated measurement sessions behind the notes


def generated_line(out: Path) -> str:
    """What separates the hand-written notes from the generated sections: the link to the dated log
    (when ``out``'s folder has one) and when and from what the sections below were generated."""
    log = f"Dated measurements (sessions, timings, the diagnostics' output) are in [the log]({LOG}). " \
        if (out.parent / LOG).is_file() else ""
    return (f"{log}The sections below are generated by `python -m hilmd.report` from the sweep runner's records "
            f"under `results/` ({time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}); nothing in them is typed "
            "by hand. Each table puts our numbers (mean ± std over seeds) beside the paper's; Kendall's τ under "
            "a table says whether our ordering of the rows agrees with the paper's, and beside it how many pairs of "
            "rows are further apart than the seed spread (a τ those inside it could turn reads \"within the "
            "seed spread\").")


def build_report(names: list[str], results: Path, out: Path, intro: str | None = None) -> str:
    root = project_root()
    docs_dir = out.parent / "results"
    parts = [
        "# Results at the tiny scale",
        "",
        "The tiny scale is the synthetic DRAMA-format benchmark (DESIGN §4) with the stage-0 substitutes: "
        "its absolute numbers are not comparable with the paper's, its orderings are the point.",
        "",
    ]
    if intro:   # the stable findings (docs/results_notes.md), typed by hand
        parts += [Path(intro).read_text().strip(), ""]
    parts += [generated_line(out), ""]
    parts.append(stage0_section(root))
    for name in names:
        parts.append(sweep_section(name, results, docs_dir))
    text = "\n".join(parts)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(text)
    return text


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m hilmd.report", description=__doc__.split("\n\n")[0])
    ap.add_argument("--sweeps", nargs="*", default=None, help="sweep names (default: every results/<name>/table.md)")
    ap.add_argument("--results", default="results")
    ap.add_argument("--out", default="docs/results.md")
    ap.add_argument("--intro", default=None, help="a markdown file put after the header (the stable findings: docs/results_notes.md)")
    args = ap.parse_args(argv)
    results = Path(args.results)
    names = args.sweeps or sorted(p.parent.name for p in results.glob("*/table.md"))
    build_report(names, results, Path(args.out), args.intro)
    print(f"wrote {args.out} ({len(names)} sweeps)", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
