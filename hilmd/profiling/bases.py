"""The cost side of sweeps/modern-bases.yaml: FLOPs and training memory per GPU against resolution
for today's bases at their 7B shapes (the releases' ``config.json`` values, ``hilmd.profiling.meta``),
each against the same base + HiLM-D's spatial perception stream -- the paper's Fig. compare redone.

    python -m hilmd.profile --bases [--resolutions 336 448 672 1000] [--out results/profile]

Per base, two curves over the side R:

* ``<base>`` -- the base's own path at R: LLaVA-1.5 fed R² frames (its CLIP position embeddings
  interpolated to the (R // 14)² grid, ``vision.input_size``: (R // 14)² visual tokens to the LLM);
  Qwen2.5-VL at R (its native dynamic grid: R rounded to a multiple of 28, (R / 28)² merged tokens);
* ``<base> + SPS`` -- the base at its table resolution (LLaVA 336², Qwen 448²) with the HRS encoder
  on one R² HR frame, the P-Adapters and the detector on I.

Each point is the row of ``sweeps/rows/modern-bases/`` with the resolution changed, resolved by the
CLI's parser over the paper configs (``configs/hilmd.yaml``, ``configs/data/drama.yaml``,
``configs/scale/paper.yaml``), built on the meta device, LoRA on the LLM as the table trains it,
batch 1, the last frame only (as the table's base rows); FLOPs of one training forward pass, memory
as ``hilmd.profiling.resolution.MEMORY_METHOD`` states. A base whose kinds are not registered in
this checkout is skipped with its error.
"""

from __future__ import annotations

import json
from pathlib import Path

from hilmd.profiling.resolution import (
    MEMORY_METHOD,
    PAPER_CONFIGS,
    REPO,
    count_forward_flops,
    memory_estimate,
)

ROWS = REPO / "sweeps" / "rows" / "modern-bases"
#: base -> (its own path's row, the + SPS row, the side the + SPS row's base reads)
BASES = {
    "LLaVA-1.5": ("llava15.yaml", "llava15-sps.yaml", 336),
    "Qwen2.5-VL": ("qwen2_5_vl-native.yaml", "qwen2_5_vl-448-sps.yaml", 448),
}
DEFAULT_RESOLUTIONS = (336, 448, 672, 1000)


def _args(row_file: str, overrides: dict) -> list[str]:
    from hilmd.sweeps.spec import format_value, load_row_file

    keys = {**load_row_file(ROWS / row_file), "model.init_args.llm.training": "lora", **overrides}
    return [f"--{k}={format_value(v)}" for k, v in keys.items()]


def point(base: str, sps: bool, resolution: int) -> dict:
    from hilmd.profiling.meta import build_meta, example_batch
    from hilmd.sweeps.check import resolve

    own, with_sps, base_side = BASES[base]
    if sps:
        over = {"data.init_args.hr_size": resolution}
        row = with_sps
    else:
        over = {"data.init_args.video_size": resolution}
        if base == "LLaVA-1.5" and resolution != base_side:
            over["model.init_args.vision.input_size"] = resolution
        if base == "Qwen2.5-VL":   # its frame side: R rounded to a multiple of 28 (Qwen's smart_resize)
            from hilmd.model.bases.qwen2_5_vl import frame_side

            over["model.init_args.vision.input_size"] = frame_side(resolution)
        row = own
    args = ["fit"] + [w for f in PAPER_CONFIGS for w in ("--config", f)] + _args(row, over)
    config = resolve(args, REPO)
    model = build_meta(dict(config["model"]["init_args"]), config["model"]["class_path"])
    d = config["data"]["init_args"]
    batch = example_batch(model, 1, hr_size=d["hr_size"], video_size=d["video_size"], num_frames=d["num_frames"])
    flops, parts = count_forward_flops(model, batch)
    mem = memory_estimate(model, batch)
    return {"base": base, "model": f"{base} + SPS" if sps else base, "resolution": int(resolution),
            "video_size": int(d["video_size"]), "hr_size": int(d["hr_size"]) if sps else None,
            "flops": float(flops), "llm_tokens": int(batch["input_ids"].shape[1]),
            "visual_tokens": int(model.num_visual_tokens),
            **{k: round(v, 3) for k, v in mem.items()}, "parts": parts}


def profile(resolutions=DEFAULT_RESOLUTIONS, bases=tuple(BASES)) -> tuple[list[dict], dict[str, str]]:
    rows, skipped = [], {}
    for base in bases:
        try:
            for sps in (False, True):
                for r in resolutions:
                    rows.append(point(base, sps, r))
        except Exception as err:   # a base of another branch (its kinds not registered here)
            skipped[base] = f"{type(err).__name__}: {str(err).splitlines()[0][:300]}"
            rows = [x for x in rows if x["base"] != base]
    return rows, skipped


def markdown(rows: list[dict], skipped: dict[str, str]) -> str:
    lines = ["| model | side R | frames the base reads | visual tokens | LLM tokens | FLOPs ×10^12 | "
             "train memory GB/GPU (est., batch 1) | activations GB |", "|---|---|---|---|---|---|---|---|"]
    for r in rows:
        reads = f"{r['video_size']}²" + (f" + HR {r['hr_size']}²" if r["hr_size"] else "")
        lines.append(f"| {r['model']} | {r['resolution']} | {reads} | {r['visual_tokens']} | {r['llm_tokens']} | "
                     f"{r['flops'] / 1e12:.2f} | {r['train_memory_gb']:.1f} | {r['activations_gb']:.1f} |")
    for base, err in skipped.items():
        lines.append(f"\n{base}: not profiled in this checkout ({err})")
    return "\n".join(lines)


def plot(rows: list[dict], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (a, b) = plt.subplots(1, 2, figsize=(10, 3.8))
    colors = {"LLaVA-1.5": "tab:red", "Qwen2.5-VL": "tab:green"}
    for model in dict.fromkeys(r["model"] for r in rows):
        rs = [r for r in rows if r["model"] == model]
        base = rs[0]["base"]
        style = "s--" if model.endswith("+ SPS") else "o-"
        label = (f"{base} at {BASES[base][2]}² + SPS (HR frame at R²)" if model.endswith("+ SPS")
                 else f"{base}, its own path at R²")
        x = [r["resolution"] for r in rs]
        a.plot(x, [r["flops"] / 1e12 for r in rs], style, color=colors.get(base), label=label)
        b.plot(x, [r["train_memory_gb"] for r in rs], style, color=colors.get(base), label=label)
    a.set(xlabel="resolution R (side, px)", ylabel="training forward FLOPs (×10^12)", title="(a) compute, 7B shapes")
    b.axhline(80, color="gray", ls=":", label="80 GB GPU")
    b.set(xlabel="resolution R (side, px)", ylabel="training memory per GPU (GB, est.)",
          title="(b) memory, batch 1, eager attention", yscale="log")
    for ax in (a, b):
        ax.legend(fontsize=7)
        ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def write_outputs(rows: list[dict], skipped: dict[str, str], out: Path) -> str:
    out.mkdir(parents=True, exist_ok=True)
    text = markdown(rows, skipped) + f"\n\nMemory method: {MEMORY_METHOD}\n"
    (out / "bases_cost.md").write_text(text)
    (out / "bases_cost.json").write_text(json.dumps({"rows": rows, "skipped": skipped}, indent=1))
    if rows:
        plot(rows, out / "bases_cost.png")
    return text
