"""The table beside the paper's: ``table.md``, ``table.csv``, ``table.png``, ``ordering.json`` (and
``findings.json`` where the paper file lists findings).

One line per paper row (in the paper's order; grid points that are no paper row follow), our metric
(mean ± std over seeds) beside the paper's for every column of the paper's table, the scale and the
size-bin setting, and the class of machines the numbers hold on (``hilmd.machine.machine_class`` of
the cells' records: pinned kernels, or the one machine). Under it, per metric, Kendall's tau-b between
the paper's and our values over the rows that have both: does our run order the rows as the paper
does? -- and whether the rows' differences exceed the seed spread (``stats.pairs_against_spread``):
the sweep's own seeds where every row has two or more, else the spread the ``trends`` sweep measured
at that scale (``reference_spread``: ``results/trends`` when it is there, else ``RECORDED_SPREAD``);
a tau whose sign the spread does not settle reads "within the seed spread". A difference row (``delta``)
is ours A - B and stays out of the ordering; a composed row (``compose``: Table joint's
"independent", two separately trained models) is merged seed by seed from two run rows
(``compose_runs``) and then counts as any row.
"""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path
from typing import Any

from hilmd.evaluation.metrics import BOX_KEYS, CAPTION_KEYS
from hilmd.sweeps.spec import Sweep
from hilmd.sweeps.stats import is_constant, kendall_tau_b, mean_std, pairs_against_spread

DERIVED = {"avg": ("bleu4", "miou")}  # the paper's AVG column: the mean of B4 and mIoU


def our_value(metrics: dict[str, Any], key: str) -> float | None:
    """A column's value from one cell's metrics JSON (``avg`` derived as the paper defines it)."""
    if key in metrics and isinstance(metrics[key], (int, float)) and not isinstance(metrics[key], bool):
        v = float(metrics[key])
        return None if math.isnan(v) else v
    if key in DERIVED:
        parts = [our_value(metrics, k) for k in DERIVED[key]]
        if all(p is not None for p in parts):
            return sum(parts) / len(parts)
    return None


# a composed row is two trainings: its cost is the sum of the two (peak memory: the larger)
_COMPOSED_SUM = ("_wall_time_s", "_trainable_m")
_COMPOSED_MAX = ("_peak_rss_mib", "_peak_rss_gib")


def compose_runs(captions: list[dict], boxes: list[dict]) -> list[dict]:
    """The metrics of a ``compose`` row, seed by seed: every key of the caption model's metrics but
    the box keys (``hilmd.evaluation.metrics.BOX_KEYS``), and the box keys of the detection model's.
    Runs are paired by ``_seed`` (a seed one side lacks is left out), by position when a run has none."""
    if all(m.get("_seed") is not None for m in captions + boxes):
        by_seed = {m["_seed"]: m for m in boxes}
        pairs = [(c, by_seed[c["_seed"]]) for c in captions if c["_seed"] in by_seed]
    else:
        pairs = list(zip(captions, boxes))
    out = []
    for c, b in pairs:
        merged = {k: v for k, v in c.items() if k not in BOX_KEYS}
        merged.update({k: b[k] for k in BOX_KEYS if k in b})
        for keys, how in ((_COMPOSED_SUM, sum), (_COMPOSED_MAX, max)):
            for k in keys:
                vals = [_num(m.get(k)) for m in (c, b)]
                if all(v is not None for v in vals):
                    merged[k] = how(vals)
                else:
                    merged.pop(k, None)
        out.append(merged)
    return out


def with_composed(sweep: Sweep, results: dict[str, list[dict]]) -> dict[str, list[dict]]:
    """``results`` with the runs of every ``compose`` row of ``sweep`` (``compose_runs``), and each
    task row it reads reduced to its own task's metrics (the caption model's boxes come from a head
    that never trained, the detection model's captions from an LLM that never learned them: shown,
    they would read as results)."""
    out = dict(results)
    for r in sweep.rows:
        if r.compose:
            caps, boxes = r.compose["captions"], r.compose["boxes"]
            out[r.label] = compose_runs(results.get(caps, []), results.get(boxes, []))
            out[caps] = [{k: v for k, v in m.items() if k not in BOX_KEYS} for m in results.get(caps, [])]
            out[boxes] = [{k: v for k, v in m.items() if k not in CAPTION_KEYS} for m in results.get(boxes, [])]
    return out


def _num(v: Any) -> float | None:
    if isinstance(v, bool) or v is None:
        return None
    if isinstance(v, (int, float)):
        return float(v)
    return None


def _fmt(v: float | None, decimals: int) -> str:
    if v is None:
        return "–"
    text = f"{v:.{decimals}f}"
    return text[1:] if text.startswith("-") and float(text) == 0 else text   # no "-0.0"


def _fmt_mean_std(mean: float | None, std: float | None, decimals: int) -> str:
    """``mean ± std`` (just the mean for one seed), as every table here prints ours."""
    return _fmt(mean, decimals) + ("" if std is None else f" ± {std:.{decimals}f}")


PROFILE = "profile"  # a column whose ours comes from `python -m hilmd.profile` (paper-size counts)
PROFILE_JSON = "profile/resolution_cost.json"  # under the sweep's --out (make figure-resolution-cost)


def load_profile(path: Path) -> dict | None:
    """``resolution_cost.json`` of ``python -m hilmd.profile`` (None when it was not run)."""
    try:
        return json.loads(Path(path).read_text())
    except (OSError, ValueError):
        return None


def profile_value(profile: dict | None, sweep: Sweep, row) -> float | None:
    """Our multiply-adds (G MACs) for a figure row: the profile's model for the row's series
    (``plot: {profile: {series: model}}``) at the row's ``x`` (resolution). The profile counts FLOPs
    (2 per multiply-add) or MACs, as its ``counting`` says; the paper's numbers are multiply-adds."""
    if not profile or row is None or row.x is None:
        return None
    model = ((sweep.paper.get("plot") or {}).get("profile") or {}).get(row.series)
    per_mac = 2.0 if profile.get("counting", "flops") == "flops" else 1.0
    for rec in profile.get("rows", []):
        if rec.get("model") == model and int(rec.get("resolution", -1)) == int(row.x):
            return float(rec["flops"]) / per_mac / 1e9
    return None


TRENDS = "trends"   # the sweep whose seeds measure the seed spread of a scale (sweeps/trends.yaml)

#: The seed spread ``trends`` measured, for a machine without its records: per metric, the median over
#: its six rows of each row's std over 5 seeds (tiny scale, under the kernel pin: issue 27's one
#: re-recording, 2026-12-24; rows ours / video / w/o HRES / numeric / first / w/o alpha: B4 stds 0.78 0.56
#: 0.34 0.39 0.23 1.07, CIDEr 9.96 11.81 5.32 4.88 9.23 21.22, mIoU 0.76 1.47 1.40 0.23 1.44 0.84; IoU_S
#: prints 0.0 and is left out). Before the pin (2026-12-15, unpinned) it was B4 0.75, CIDEr 10.9, mIoU 1.35.
RECORDED_SPREAD: dict[str, dict] = {
    "tiny": {"values": {"bleu4": 0.47, "cider": 9.6, "miou": 1.12}, "kind": "recorded",
             "source": "the trends sweep's seed spread at scale tiny as recorded in docs/results.md (5 seeds, "
                       "2026-12-24, kernels pinned): the median of its rows' stds"},
}


def reference_spread(results_root: Path | None, scale: str, root: Path | None = None) -> dict | None:
    """The seed spread of ``scale`` for a table whose rows have one seed: per metric, the median over
    the ``trends`` sweep's rows (those with 2+ seeds) of each row's std over its seeds, from its
    finished cells under ``results_root/trends`` (the current grid's only: ``collect_local``); else
    ``RECORDED_SPREAD[scale]``; else None. ``{"values": {metric: std}, "kind", "source"}``."""
    import statistics

    if results_root is not None and root is not None and (Path(root) / "sweeps" / f"{TRENDS}.yaml").is_file():
        try:
            from hilmd.sweeps.runner import collect_local
            from hilmd.sweeps.spec import load_sweep

            runs = collect_local(load_sweep(Path(root) / "sweeps" / f"{TRENDS}.yaml", root), Path(results_root), scale)
        except Exception:   # noqa: BLE001 - unreadable records: the recorded value
            runs = {}
        runs = {label: ms for label, ms in runs.items() if len(ms) >= 2}
        keys = sorted({k for ms in runs.values() for m in ms for k in m if not k.startswith("_")} | set(DERIVED))
        values = {}
        for key in keys:
            stds = [mean_std([v for v in (our_value(m, key) for m in ms) if v is not None])[1] for ms in runs.values()]
            stds = [s for s in stds if s is not None]
            if stds:
                values[key] = statistics.median(stds)
        if values:
            seeds = sorted({len(ms) for ms in runs.values()})
            return {"values": values, "kind": "trends",
                    "source": f"the trends sweep's seed spread at scale {scale} ({Path(results_root) / TRENDS}, "
                              f"{len(runs)} rows, {'/'.join(map(str, seeds))} seeds): the median of its rows' stds"}
    return RECORDED_SPREAD.get(scale)


def _machines(results: dict[str, list[dict]]) -> list[str]:
    """The machine classes of the cells' records (``_machine``), each once, in order."""
    seen: list[str] = []
    for runs in results.values():
        for m in runs:
            c = m.get("_machine")
            if c and c not in seen:
                seen.append(c)
    return seen


def build_table(
    sweep: Sweep, results: dict[str, list[dict]], scale: str, failures: dict[str, str] | None = None,
    profile: dict | None = None, spread: dict | None = None,
) -> dict:
    """The table as data: rows with paper and our values per column, the ordering check, and the
    ordering against the seed spread (``spread``: the reference of one-seed rows, as
    ``reference_spread`` gives it; default ``RECORDED_SPREAD[scale]``)."""
    failures = failures or {}
    spread = RECORDED_SPREAD.get(scale) if spread is None else spread
    machines = _machines(results)
    results = with_composed(sweep, results)
    columns = sweep.columns
    labels = [r.label for r in sweep.rows]
    extra = [lbl for lbl in results if lbl not in labels]
    size_bins = None
    for runs in results.values():
        for m in runs:
            if m.get("size_bins") is not None:
                size_bins = m["size_bins"]
                break
        if size_bins is not None:
            break
    rows = []
    row_objs = {r.label: r for r in sweep.rows}
    for label in labels + extra:
        r = row_objs.get(label)
        runs = results.get(label, [])
        entry: dict[str, Any] = {
            "label": label,
            "group": r.group if r else None,
            "note": r.note if r else None,
            "x": r.x if r else None,
            "series": r.series if r else None,
            "seeds": len(runs),
            "values": {},
        }
        if r is not None and r.delta:
            entry["status"] = f"difference: {r.delta[0]} minus {r.delta[1]}"
        elif r is not None and r.compose:
            entry["status"] = (f"composed: captions from {r.compose['captions']}, boxes from {r.compose['boxes']} "
                               f"({len(runs)} seed{'s' if len(runs) != 1 else ''})")
        elif r is not None and not r.run:
            entry["status"] = "not run (system not built here)"
        elif runs:
            entry["status"] = f"ran ({len(runs)} seed{'s' if len(runs) != 1 else ''})"
        elif label in failures:
            entry["status"] = "failed"
        else:
            entry["status"] = "not run yet"
        if r is None:
            entry["status"] += "; not a row of the paper"
        for col in columns:
            key = col["key"]
            paper = r.paper.get(key) if r else None
            if col.get("paper_scale") and _num(paper) is not None:   # the printed unit -> the column's
                paper = _num(paper) * float(col["paper_scale"])
            if col.get("ours") == PROFILE:
                mean, std = profile_value(profile, sweep, r), None
            else:
                ours = [our_value(m, col.get("ours", key)) for m in runs] if col.get("ours", key) else []
                mean, std = mean_std([v for v in ours if v is not None])
            entry["values"][key] = {"paper": paper, "ours": mean, "std": std}
        rows.append(entry)
    by_label = {e["label"]: e for e in rows}
    for e in rows:  # difference rows: ours = mean(A) - mean(B), std not propagated
        r = row_objs.get(e["label"])
        if r is None or not r.delta:
            continue
        a, b = (by_label.get(lbl) for lbl in r.delta)
        for col in columns:
            key = col["key"]
            va = a["values"][key]["ours"] if a else None
            vb = b["values"][key]["ours"] if b else None
            e["values"][key]["ours"] = None if va is None or vb is None else va - vb

    ordering = []
    for col in columns:
        key = col["key"]
        counted = [
            e for e in rows
            if _num(e["values"][key]["paper"]) is not None
            and e["values"][key]["ours"] is not None
            and not (row_objs.get(e["label"]) and row_objs[e["label"]].delta)
        ]
        pairs = [(_num(e["values"][key]["paper"]), e["values"][key]["ours"]) for e in counted]
        tau = kendall_tau_b([p for p, _ in pairs], [o for _, o in pairs]) if len(pairs) >= 2 else None
        if len(pairs) < 2:
            verdict = "not enough rows"
        elif is_constant([o for _, o in pairs]):
            verdict = "ours constant (no ordering)"
        elif is_constant([p for p, _ in pairs]):
            verdict = "paper constant (no ordering)"
        elif tau is None:
            verdict = "undefined"
        elif tau == 1:
            verdict = "same order"
        elif tau > 0:
            verdict = "mostly agrees"
        elif tau == 0:
            verdict = "no agreement"
        else:
            verdict = "disagrees"
        against = _against_spread(counted, key, spread)
        if tau is not None and against.get("inside") and against.get("settled") is None:
            verdict = "within the seed spread"
        ordering.append(
            {"key": key, "header": col.get("header", key), "n": len(pairs), "tau_b": tau, "verdict": verdict,
             **against}
        )
    return {
        "sweep": sweep.name,
        "table": sweep.paper.get("table"),
        "findings": check_findings(sweep.paper.get("findings") or [], results,
                                   {c["key"]: int(c.get("decimals", 1)) for c in columns}),
        "caption": sweep.paper.get("caption"),
        # false: not a table of the paper (modern-bases): no paper column, no ordering against it
        "paper_column": bool(sweep.paper.get("paper_column", True)),
        "scale": scale,
        "machines": machines,
        "size_bins": size_bins,
        "columns": columns,
        "rows": rows,
        "ordering": ordering,
        "notes": list(sweep.paper.get("notes") or []),
        "failures": failures,
    }


def _against_spread(counted: list[dict], key: str, spread: dict | None) -> dict:
    """The ordering's pairs against the seed spread (``stats.pairs_against_spread``): the rows' own stds
    when every row has 2+ seeds, else the reference ``spread`` of the metric; ``spread_kind`` None
    (and nothing judged) when neither is known."""
    none = {"spread": None, "spread_kind": None, "spread_source": None}
    if len(counted) < 2:
        return none
    stds = [e["values"][key]["std"] for e in counted]
    basis: dict = {}   # a derived metric's: the source its spread is computed from
    if all(e["seeds"] >= 2 for e in counted) and all(s is not None for s in stds):
        spreads, kind, source, shown = stds, "seeds", "this sweep's seeds (each row's std; a pair: the larger)", max(stds)
    elif spread and spread.get("values", {}).get(key) is not None:
        shown = float(spread["values"][key])
        spreads, kind, source = [shown] * len(counted), spread.get("kind", "reference"), spread.get("source")
    elif spread and key in DERIVED and all(spread.get("values", {}).get(k) is not None for k in DERIVED[key]):
        # a mean of metrics (AVG): its std is at most the mean of theirs -- an upper bound, so no pair
        # reads as apart that is not
        shown = sum(float(spread["values"][k]) for k in DERIVED[key]) / len(DERIVED[key])
        spreads, kind = [shown] * len(counted), spread.get("kind", "reference")
        source = f"for {key}, the mean of {' and '.join(DERIVED[key])}'s (an upper bound of its own)"
        basis = {"spread_from": spread.get("source")}
    else:
        return none
    paper = [_num(e["values"][key]["paper"]) for e in counted]
    ours = [e["values"][key]["ours"] for e in counted]
    return {"spread": shown, "spread_kind": kind, "spread_source": source, **basis,
            **pairs_against_spread(paper, ours, spreads)}


def check_findings(findings: list[dict], results: dict[str, list[dict]], decimals: dict[str, int] | None = None
                   ) -> list[dict]:
    """The paper's claims as row pairs (paper file ``findings``: ``claim``, ``better``, ``worse``,
    ``metrics``, each higher-is-better): per metric, each side's mean ± std over its seeds, the gap mean(better) -
    mean(worse), the spread (the larger of the two stds) and a verdict. A claim is *shown* when the
    gap is positive and larger than the spread, with at least two seeds on each side; a gap that
    rounds to 0 at the column's ``decimals`` is "no gap"."""
    decimals = decimals or {}
    out = []
    for f in findings:
        for key in f["metrics"]:
            sides = {}
            for side in ("better", "worse"):
                vals = [v for v in (our_value(m, key) for m in results.get(f[side], [])) if v is not None]
                mean, std = mean_std(vals)
                sides[side] = {"label": f[side], "seeds": len(vals), "mean": mean, "std": std}
            b, w = sides["better"], sides["worse"]
            gap, spread, verdict = _verdict(b, w, 0.5 * 10 ** -decimals.get(key, 1))
            out.append({"claim": f["claim"], "metric": key, "decimals": decimals.get(key, 1), "better": b,
                        "worse": w, "gap": gap, "spread": spread, "verdict": verdict})
    return out


def _verdict(b: dict, w: dict, no_gap: float) -> tuple[float | None, float | None, str]:
    """(gap, spread, verdict) of one claim from its two sides' seeds, means and stds."""
    if b["mean"] is None or w["mean"] is None:
        return None, None, "not run yet"
    gap = b["mean"] - w["mean"]
    if min(b["seeds"], w["seeds"]) < 2:
        return gap, None, "needs 2+ seeds a side"
    spread = max(b["std"], w["std"])
    if abs(gap) < no_gap:
        return gap, spread, "not shown (no gap)"
    if gap > spread:
        return gap, spread, "shown"
    return gap, spread, "the paper's direction, within the spread" if gap > 0 else "not shown (reversed)"


def render(
    sweep: Sweep,
    results: dict[str, list[dict]],
    scale: str,
    out_dir: Path,
    failures: dict[str, str] | None = None,
    source: str = "local",
) -> dict:
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    profile = None
    spread = reference_spread(out_dir.parent, scale, sweep.root)
    if any(c.get("ours") == PROFILE for c in sweep.columns):
        profile = load_profile(out_dir.parent / PROFILE_JSON)
        if profile is None:
            print(f"[sweep] {out_dir.parent / PROFILE_JSON} is missing: our compute column stays empty "
                  "(make figure-resolution-cost writes it)")
    table = build_table(sweep, results, scale, failures, profile, spread)
    table["source"] = source
    (out_dir / "table.md").write_text(to_markdown(table))
    write_csv(table, out_dir / "table.csv")
    (out_dir / "ordering.json").write_text(json.dumps(table["ordering"], indent=2) + "\n")
    if table["findings"]:
        (out_dir / "findings.json").write_text(json.dumps(table["findings"], indent=2) + "\n")
    try:
        plot(table, out_dir / "table.png", sweep.paper.get("plot"))
    except Exception as err:  # a chart must not lose the table
        (out_dir / "table.png.error.txt").write_text(repr(err) + "\n")
    return table


def _size_bins_text(size_bins: Any) -> str:
    if size_bins is None:
        return "not reported by the metrics"
    if isinstance(size_bins, (dict, list)):
        return json.dumps(size_bins, sort_keys=True)
    return str(size_bins)


def to_markdown(table: dict) -> str:
    cols = table["columns"]
    has_group = any(r["group"] for r in table["rows"])
    lines = [f"# {table['sweep']} — {table.get('table') or ''}".rstrip(" —"), ""]
    paper_col = table.get("paper_column", True)
    if table.get("caption"):
        lines += [f"{'Paper' if paper_col else 'Table'}: {table['caption']}", ""]
    if not paper_col:
        lines += ["Not a table of the paper: no paper prints these rows, so there is no paper column.", ""]
    lines += [
        f"Scale: **{table['scale']}** · size bins: {_size_bins_text(table['size_bins'])} · source: {table.get('source', 'local')}",
        "",
        f"Machine: {machine_text(table.get('machines'))}",
        "",
    ]
    head = (["Group"] if has_group else []) + ["Row"]
    for c in cols:
        h = c.get("header", c["key"])
        if not paper_col:
            head.append(h)
        else:
            head += [f"{h} paper", f"{h} ours"]
    head += ["seeds", "status"]
    lines.append("| " + " | ".join(head) + " |")
    lines.append("|" + "|".join("---" for _ in head) + "|")
    for r in table["rows"]:
        cells = ([r["group"] or ""] if has_group else []) + [r["label"]]
        for c in cols:
            v = r["values"][c["key"]]
            d = int(c.get("decimals", 1))
            paper = v["paper"]
            paper_text = _fmt(_num(paper), d) if _num(paper) is not None else ("–" if paper is None else str(paper))
            if not paper_col:   # one column: ours, or the row's own description (resolution) where no run value
                cells.append(paper_text if c.get("ours", "") is None else _fmt_mean_std(v["ours"], v["std"], d))
                continue
            cells.append(paper_text)
            cells.append(_fmt_mean_std(v["ours"], v["std"], d))
        cells += [str(r["seeds"]), r["status"]]
        lines.append("| " + " | ".join(cells) + " |")
    if paper_col:
        lines += [
            "",
            "Ordering of the rows, ours against the paper's (Kendall's tau-b over rows with both values):",
            "",
        ]
        lines.append("| metric | rows | tau_b | seed spread | pairs apart | verdict |")
        lines.append("|---|---|---|---|---|---|")
        decimals = {c["key"]: int(c.get("decimals", 1)) for c in cols}
        sources: list[str] = []   # the spreads' sources, each once, in order of first use

        def _mark(source: str) -> str:
            i = sources.index(source)
            return "¹²³⁴⁵⁶⁷⁸⁹"[i] if i < 9 else f"[{i + 1}]"

        def _source(o: dict) -> str:
            """The row's source line, registered; a derived metric's (AVG) names the line of its basis."""
            if o.get("spread_from") and o["spread_from"] not in sources:
                sources.append(o["spread_from"])
            text = f"{o['spread_source']}, from {_mark(o['spread_from'])}" if o.get("spread_from") else o["spread_source"]
            if text not in sources:
                sources.append(text)
            return text

        for o in table["ordering"]:
            tau = "–" if o["tau_b"] is None else f"{o['tau_b']:+.2f}"
            if o.get("spread_kind"):
                mark = _mark(_source(o))
                spread = ("≤ " if o["spread_kind"] == "seeds" else "") + f"{o['spread']:.{decimals.get(o['key'], 1) + 1}f}{mark}"
                apart = f"{o['apart']} of {o['pairs']}"
            else:
                spread, apart = "unknown", "–"
            lines.append(f"| {o['header']} | {o['n']} | {tau} | {spread} | {apart} | {o['verdict']} |")
        lines += ["", "A pair of rows is apart when our two values differ by more than the seed spread (the larger of "
                  "the two rows'); a tau whose sign the pairs inside the spread could turn reads \"within the seed "
                  "spread\". Seed spread: " + ("; ".join(f"{_mark(s)}{s}" for s in sources) or "unknown for every metric") + "."]
    if table.get("findings"):
        lines += ["", "The paper's findings, row against row (shown: the gap is larger than the spread, the "
                  "larger of the two rows' stds over seeds):", "",
                  "| finding | metric | rows (better, worse) | ours | gap | spread | verdict |", "|---|---|---|---|---|---|---|"]
        for f in table["findings"]:
            d = f["decimals"]
            b, w = f["better"], f["worse"]
            ours = " vs ".join(_fmt_mean_std(x["mean"], x["std"], d) for x in (b, w))
            lines.append(f"| {f['claim']} | {f['metric']} | {b['label']}, {w['label']} | {ours} | "
                         f"{_fmt(f['gap'], d)} | {_fmt(f['spread'], d)} | {f['verdict']} |")
    if table["notes"]:
        lines += ["", "Notes:", ""] + [f"- {n}" for n in table["notes"]]
    if table.get("failures"):
        lines += ["", "Failed cells (see their cell.json):", ""]
        for label, err in table["failures"].items():
            last = err.splitlines()[-1] if err else ""
            lines.append(f"- {label}: {last}")
    return "\n".join(lines) + "\n"


def machine_text(machines: list[str] | None) -> str:
    """The header's machine line: the class(es) of machines the cells' numbers hold on."""
    if not machines:
        return "not recorded (cells from before the machine was recorded, or another source)"
    if len(machines) == 1:
        return machines[0]
    return "mixed: " + "; ".join(machines) + " (rows from different machine classes are not comparable bit for bit)"


def write_csv(table: dict, path: Path) -> None:
    cols = table["columns"]
    header = ["group", "row", "status", "seeds", "scale", "size_bins"]
    for c in cols:
        header += [f"{c['key']}_paper", f"{c['key']}_ours", f"{c['key']}_ours_std"]
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(header)
        for r in table["rows"]:
            line = [
                r["group"] or "",
                r["label"],
                r["status"],
                r["seeds"],
                table["scale"],
                _size_bins_text(table["size_bins"]),
            ]
            for c in cols:
                v = r["values"][c["key"]]
                line += [
                    "" if v["paper"] is None else v["paper"],
                    "" if v["ours"] is None else round(v["ours"], 4),
                    "" if v["std"] is None else round(v["std"], 4),
                ]
            w.writerow(line)


def plot(table: dict, path: Path, spec: dict | None = None) -> None:
    """``table.png``: one panel per column, the paper's value beside ours for every row (bars), or
    value against ``x`` per series (``plot: {kind: line}``). A missing value is written "n/a" where
    its bar would be, a zero is marked on the axis, so that neither looks like the other; one legend
    for the figure, above the panels, hides no bar."""
    import matplotlib.pyplot as plt

    fig = make_figure(table, spec)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def make_figure(table: dict, spec: dict | None = None):
    """The figure of ``plot`` (not saved)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    spec = spec or {}
    cols = [
        c
        for c in table["columns"]
        if any(
            _num(r["values"][c["key"]]["paper"]) is not None or r["values"][c["key"]]["ours"] is not None
            for r in table["rows"]
        )
    ]
    cols = cols[:8] or table["columns"][:1]
    n = max(1, len(cols))
    ncols = min(n, 4)
    nrows = math.ceil(n / ncols)
    fig, axes = plt.subplots(nrows, ncols, figsize=(4.2 * ncols, 3.6 * nrows + 0.6), squeeze=False)
    rows = table["rows"]
    labels = [r["label"] for r in rows]
    ours_label = f"this reproduction ({table['scale']} scale)"
    handles: dict[str, Any] = {}
    for ax, c in zip(axes.flat, cols):
        key = c["key"]
        if spec.get("kind") == "line":
            _line(ax, table, key, spec, handles)
        else:
            paper = [_num(r["values"][key]["paper"]) for r in rows]
            ours = [r["values"][key]["ours"] for r in rows]
            std = [r["values"][key]["std"] or 0.0 for r in rows]
            xs = list(range(len(rows)))
            handles["paper"] = _bars(ax, [x - 0.2 for x in xs], paper, None, "#9aa5b1")
            handles[ours_label] = _bars(ax, [x + 0.2 for x in xs], ours, std, "#2f6db5")
            ax.set_xticks(xs)
            ax.set_xticklabels(labels, rotation=60, ha="right", fontsize=7)
            ax.set_xlabel(spec.get("xlabel", "row of the table"), fontsize=8)
            ax.margins(y=0.15)
        ax.set_title(c.get("header", key), fontsize=9)
        ax.set_ylabel(c.get("unit", c.get("header", key)), fontsize=8)
    for ax in list(axes.flat)[len(cols) :]:
        ax.axis("off")
    fig.suptitle(f"{table['sweep']} ({table.get('table') or ''}) at scale {table['scale']}", fontsize=10)
    handles = {k: v for k, v in handles.items() if v is not None}
    if handles:
        fig.legend(list(handles.values()), list(handles), loc="upper center", bbox_to_anchor=(0.5, 0.965),
                   ncol=min(len(handles), 4), fontsize=7, frameon=False)
    fig.tight_layout(rect=(0, 0, 1, 0.92))
    return fig


def _bars(ax, xs: list[float], values: list[float | None], std: list[float] | None, color: str):
    """Bars of ``values``; a None is no bar and "n/a" written at the axis, a zero a marker on it."""
    present = [(x, v, (std[i] if std else 0.0)) for i, (x, v) in enumerate(zip(xs, values)) if v is not None]
    handle = None
    if present:
        handle = ax.bar([x for x, _, _ in present], [v for _, v, _ in present], 0.4,
                        yerr=[e for _, _, e in present] if std else None, color=color)
        zeros = [x for x, v, _ in present if abs(v) < 0.05]
        if zeros:   # a bar that shows no height (the table prints 0.0): a visible tick at 0 and "0" written
            ax.plot(zeros, [0] * len(zeros), marker="_", markersize=14, mew=2.5, ls="none", color=color)
            for x in zeros:
                ax.annotate("0", (x, 0), xytext=(0, 3), textcoords="offset points", ha="center", fontsize=6,
                            color=color)
    for x, v in zip(xs, values):
        if v is None:
            ax.annotate("n/a", (x, 0), xytext=(0, 3), textcoords="offset points", ha="center", fontsize=6,
                        color="#777777")
    return handle


def _line(ax, table: dict, key: str, spec: dict, handles: dict | None = None) -> None:
    """A figure's panel: value against ``x`` for each ``series`` (paper dashed, ours solid)."""
    handles = {} if handles is None else handles
    series: dict[str, list] = {}
    for r in table["rows"]:
        if r.get("x") is None:
            continue
        series.setdefault(r.get("series") or "", []).append(
            (r["x"], _num(r["values"][key]["paper"]), r["values"][key]["ours"])
        )
    xs_all = set()
    colors = plt_colors()
    for i, (name, pts) in enumerate(series.items()):
        color = colors[i % len(colors)]
        pts.sort(key=lambda t: t[0])
        xs_all.update(p[0] for p in pts)
        paper = [(x, p) for x, p, _ in pts if p is not None]
        ours = [(x, o) for x, _, o in pts if o is not None]
        prefix = f"{name}: " if name else ""
        if paper:
            (h,) = ax.plot([x for x, _ in paper], [p for _, p in paper], "--o", color=color, alpha=0.6)
            handles.setdefault(f"{prefix}paper", h)
        if ours:
            (h,) = ax.plot([x for x, _ in ours], [o for _, o in ours], "-s", color=color)
            handles.setdefault(f"{prefix}this reproduction ({table['scale']} scale)", h)
    ax.set_xticks(sorted(xs_all))
    ax.set_xlabel(spec.get("xlabel", "x"), fontsize=8)


def plt_colors() -> list[str]:
    return ["tab:red", "tab:blue", "tab:green", "tab:orange", "tab:purple"]
