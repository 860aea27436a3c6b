"""FLOPs and training memory against input resolution: the real HiLMD at paper size (Fig. compare).

    python -m hilmd.profile --resolutions 224 336 400 448 672 1000 [--counting flops|macs]
        [--hrs-encoder NAME (hilmd.model.hrs_encoder.BACKBONES)] [--text full|visual] [--json] [--out results/profile]
    python -m hilmd.profile --params
    python -m hilmd.profile --reading        # which counting reproduces the paper's numbers
    python -m hilmd.profile --bases          # LLaVA-1.5 / Qwen2.5-VL at 7B vs + SPS (profiling/bases.py)

The model is ``hilmd.model.HiLMD`` itself, from ``configs/hilmd.yaml`` + ``configs/data/drama.yaml``
+ ``configs/scale/paper.yaml`` resolved by the CLI's parser, built on the ``meta`` device by
``hilmd.profiling.meta`` (the weights paths become the releases' configs: EVA-CLIP ViT-g/14, BLIP-2's
Q-Former, Vicuna-7B), and fed one training batch of the paper's shapes (``hilmd.profiling.meta.example_batch``:
batch 1, L = 5 frames, the prompt and a ROLISP answer through the model's own text processor):
``HiLMD.forward``, i.e. the caption loss and the detector's, exactly as training runs it.

Two rows of ``sweeps/resolution.yaml`` at every resolution R:

* ``baseline`` at R: ST-Adapters, no spatial stream, the 5-frame video at R² (``vision.input_size:
  R``: the ViT's position embeddings interpolated to the (R // 14)² grid), the detector on Z_v;
* ``hilmd`` at R: the 5 x 224² video, one R² HR frame through the HRS encoder (the config's, the
  paper's CNN; ``--hrs-encoder`` for Table HRES's), 3 P-Adapters, the detector on I.

Training memory (GB = 2^30 bytes) is an estimate with the method stated in ``MEMORY_METHOD``.
"""

from __future__ import annotations

import csv
import json
import re
from pathlib import Path

from hilmd.profiling.flops import Counting, count_flops, module_total
from hilmd.profiling.memory import GIB, MEMORY_METHOD, memory_estimate, saved_activation_bytes  # noqa: F401 (importable here as before)

# -- the paper's numbers (Fig. compare, Table training, §3.2) -------------------------------------
PAPER_FLOPS_1E10 = {"baseline": {224: 156.9, 1000: 2040.2}}
PAPER_GROWTH = {"baseline": 13.0, "hilmd": 1.05}  # FLOPs at 1000² / FLOPs at 224²
PAPER_OOM = {"gpu_gb": 32.0, "baseline_fits_up_to": 400, "hilmd_fits_up_to": 1000}
PAPER_PARAMS_M = {"spatial_stream_adapters": 1.36, "trainable_frozen_llm": 106.8, "trainable_lora_llm": 115.7}


# -- the real model at paper size ------------------------------------------------------------------------
REPO = Path(__file__).resolve().parents[2]  # the configs are the checkout's (not $HILMD_HOME's)
PAPER_CONFIGS = ("configs/hilmd.yaml", "configs/data/drama.yaml", "configs/scale/paper.yaml")
VIDEO_SIZE = 224
#: ``--text visual``: the LLM reads the visual tokens, a bos and a one-word answer only
VISUAL_ONLY = {"prompt": {"text": "", "template": "{image}{prompt}"}, "answer": "Stop."}


def row_overrides(
    kind: str, resolution: int, hrs_encoder: str | None = None, training: str = "frozen"
) -> list[str]:
    """The command-line overrides of ``sweeps/rows/resolution/<kind>-<R>.yaml`` at any R."""
    if kind == "baseline":
        out = [
            "--model.init_args.vision.st_adapter=true",
            "--model.init_args.spatial.enabled=false",
            f"--data.init_args.video_size={resolution}",
            f"--model.init_args.vision.input_size={resolution}",
        ]
    elif kind == "hilmd":
        out = [
            "--model.init_args.vision.st_adapter=true",
            "--model.init_args.spatial.enabled=true",
            f"--data.init_args.video_size={VIDEO_SIZE}",
            f"--data.init_args.hr_size={resolution}",
        ]
        if hrs_encoder:
            out += [f"--model.init_args.spatial.encoder={hrs_encoder}"]
            from hilmd.model.settings import SpatialSettings

            if hrs_encoder != SpatialSettings.encoder:  # the config's spatial.config is its encoder's (the paper
                out += ["--model.init_args.spatial.config={}"]  # CNN's widths / depths); =null does not parse
    else:
        raise ValueError(f"kind must be baseline | hilmd, got {kind!r}")
    return out + [f"--model.init_args.llm.training={training}"]


def paper_config(
    kind: str,
    resolution: int,
    hrs_encoder: str | None = None,
    training: str = "frozen",
    root: Path | None = None,
) -> dict:
    """The resolved config of the row (``hilmd.cli fit`` would run it with these files and overrides)."""
    from hilmd.sweeps.resolve import resolve

    args = ["fit"] + [w for f in PAPER_CONFIGS for w in ("--config", f)]
    return resolve(args + row_overrides(kind, resolution, hrs_encoder, training), root or REPO)


def build(
    kind: str,
    resolution: int,
    hrs_encoder: str | None = None,
    training: str = "frozen",
    text: str = "full",
    attn: str = "eager",
    batch_size: int = 1,
    device: str = "meta",
):
    """-> (HiLMD at paper size on ``device``, one training batch of the row's shapes)."""
    from hilmd.profiling.meta import EXAMPLE_ANSWER, build_meta, example_batch

    config = paper_config(kind, resolution, hrs_encoder, training)
    init_args = dict(config["model"]["init_args"])
    answer = EXAMPLE_ANSWER
    if text == "visual":
        init_args["prompt"] = {**(init_args.get("prompt") or {}), **VISUAL_ONLY["prompt"]}
        answer = VISUAL_ONLY["answer"]
    elif text != "full":
        raise ValueError(f"text must be full | visual, got {text!r}")
    model = build_meta(init_args, config["model"]["class_path"], attn=attn, device=device)
    d = config["data"]["init_args"]
    batch = example_batch(
        model,
        batch_size,
        hr_size=d["hr_size"],
        num_hr_frames=d.get("num_hr_frames") or 1,
        answer=answer,
        video_size=d["video_size"],
        num_frames=d["num_frames"],
        device=device,
    )
    return model, batch


def llm_tokens(model, batch) -> int:
    """Tokens the LLM reads (visual placeholders included)."""
    return int(batch["input_ids"].shape[1])


# -- measuring -----------------------------------------------------------------------------------
#: the modules of the LAVIS / MiniGPT-4 code that its hook-based counter cannot see: EVA-CLIP's
#: attention computes qkv as ``F.linear(x, self.qkv.weight, qkv_bias)`` (the bias is the
#: concatenation of q_bias, zeros, v_bias), where transformers' Blip2 port calls the ``nn.Linear``
PAPER_FUNCTIONAL = re.compile(r"^vision\.vit\.encoder\.layers\.\d+\.self_attn\.qkv$")

COUNTINGS = {
    "all": "every matmul and convolution, attention included (hilmd.profiling.flops)",
    "modules": "nn.Linear / nn.Conv modules only (thop-style hooks: no attention matmuls, no functional projections)",
    "paper": "'modules' on the 2023 code: also without EVA-CLIP's qkv projection (F.linear in LAVIS's eva_vit.py)",
}


def count_forward_flops(model, batch, counting: Counting = "flops") -> tuple[int, dict[str, int]]:
    """FLOPs (or MACs) of one training forward pass, in total and per part; ``parts`` also holds the
    totals of the three ``COUNTINGS`` (``count_all``, ``count_modules``, ``count_paper``)."""
    # grad mode on (nothing is run backward): under no_grad, views of trainable parameters confuse
    # the module tracker of FlopCounterMode ("Expected gradient function to be set")
    from hilmd.profiling.meta import meta_forward

    model.train()
    with count_flops(counting) as fc, meta_forward():
        model(batch)
    root = type(model).__name__
    of = fc.of
    mods = fc.by_module()
    st = sum(v for k, v in mods.items() if re.fullmatch(rf"{root}\.vision\.st_adapters\.\d+", k))
    pa = sum(v for k, v in mods.items() if re.fullmatch(rf"{root}\.vision\.p_adapters\.\d+", k))
    parts = {
        "hrs_encoder": of(f"{root}.spatial_encoder"),
        "vit": of(f"{root}.vision") - st - pa,
        "st_adapters": st,
        "p_adapters": pa,
        "projection": of(f"{root}.projection"),
        "llm": of(f"{root}.llm"),
        "detector": of(f"{root}.detector"),
    }
    parts["count_all"] = fc.total
    parts["count_modules"] = module_total(fc, model)
    parts["count_paper"] = module_total(fc, model, keep=lambda name, m: not PAPER_FUNCTIONAL.match(name))
    return fc.total, parts


def profile(
    resolutions: list[int], counting: Counting = "flops", hrs_encoder: str | None = None, text: str = "full"
) -> list[dict]:
    rows = []
    for kind in ("baseline", "hilmd"):
        for r in resolutions:
            model, batch = build(kind, r, hrs_encoder, text=text)
            flops, parts = count_forward_flops(model, batch, counting)
            mem = memory_estimate(model, batch)
            rows.append(
                {
                    "model": kind,
                    "resolution": int(r),
                    "flops": float(flops),
                    "train_memory_gb": round(mem["train_memory_gb"], 3),
                    "llm_tokens": llm_tokens(model, batch),
                    "parts": parts,
                    **{k: round(v, 3) for k, v in mem.items() if k != "train_memory_gb"},
                }
            )
    return rows


# -- the paper's counting ----------------------------------------------------------------------------
def reading(counting: Counting = "macs") -> list[dict]:
    """The baseline at 224² and 1000² and HiLM-D's growth under each counting x text setting, beside the
    paper's 156.9 / 2040.2 (13x) and 1.05x."""
    out = []
    for text in ("full", "visual"):
        counts = {}
        for kind, r in (("baseline", 224), ("baseline", 1000), ("hilmd", 224), ("hilmd", 1000)):
            model, batch = build(kind, r, text=text)
            _, parts = count_forward_flops(model, batch, counting)
            counts[kind, r] = parts
            tokens = llm_tokens(model, batch)
        for c in COUNTINGS:
            k = f"count_{c}"
            lo, hi = counts["baseline", 224][k] / 1e10, counts["baseline", 1000][k] / 1e10
            out.append(
                {
                    "counting": c,
                    "text": text,
                    "llm_tokens": tokens,
                    "baseline_224": round(lo, 1),
                    "baseline_1000": round(hi, 1),
                    "baseline_growth": round(hi / lo, 2),
                    "hilmd_growth": round(counts["hilmd", 1000][k] / counts["hilmd", 224][k], 3),
                }
            )
    return out


def reading_table(rows: list[dict]) -> str:
    p = PAPER_FLOPS_1E10["baseline"]
    lines = [
        "| counting | LLM tokens | baseline 224² | baseline 1000² | growth | HiLM-D growth |",
        "|---|---|---|---|---|---|",
        f"| paper | ? | {p[224]} | {p[1000]} | {PAPER_GROWTH['baseline']}× | {PAPER_GROWTH['hilmd']}× |",
    ]
    for r in rows:
        lines.append(
            f"| {r['counting']} | {r['llm_tokens']} | {r['baseline_224']} | {r['baseline_1000']} | "
            f"{r['baseline_growth']}× | {r['hilmd_growth']}× |"
        )
    return "\n".join(lines) + "\n\n" + "\n".join(f"{k}: {v}" for k, v in COUNTINGS.items())


# -- parameter counts ----------------------------------------------------------------------------
def parameter_counts() -> dict[str, dict[str, int]]:
    """Trainable parameters per part of ``HiLMD`` at paper size, for both HRS encoders and LLM modes."""
    out: dict[str, dict[str, int]] = {}
    frozen_model = None
    for encoder in ("hrs_resnet", "resnet50"):
        for training in ("frozen", "lora"):
            model, _ = build("hilmd", 1000, encoder, training)
            counts = model.parameter_counts()
            out[f"{encoder}, LLM {training}"] = {k: v["trainable"] for k, v in counts.items()}
            if encoder == "resnet50" and training == "frozen":
                frozen_model = counts
    out["frozen parts (total)"] = {k: v["total"] - v["trainable"] for k, v in frozen_model.items()}
    from hilmd.profiling.meta import VICUNA_7B

    h, layers = VICUNA_7B["hidden_size"], VICUNA_7B["num_hidden_layers"]
    out["LoRA alternatives"] = {
        "r=16 q,v": layers * 16 * 2 * (h + h),
        "r=8 q,k,v,o": layers * 8 * 4 * (h + h),
        "r=64 q,v": layers * 64 * 2 * (h + h),
    }
    return out


def params_table(counts: dict[str, dict[str, int]]) -> str:
    parts = sorted({k for v in counts.values() for k in v}, key=lambda k: (k == "all", k))
    cols = list(counts)
    lines = ["| part | " + " | ".join(cols) + " |", "|---" * (len(cols) + 1) + "|"]
    for part in parts:
        cells = [f"{counts[c][part] / 1e6:.2f}M" if part in counts[c] else "" for c in cols]
        lines.append(f"| {part} | " + " | ".join(cells) + " |")
    lines.append(
        f"\npaper: {PAPER_PARAMS_M['spatial_stream_adapters']}M trainable (§3.2, spatial stream's "
        f"lightweight modules); Table training: Frozen {PAPER_PARAMS_M['trainable_frozen_llm']}M, "
        f"LoRA {PAPER_PARAMS_M['trainable_lora_llm']}M trainable"
    )
    return "\n".join(lines)


# -- output --------------------------------------------------------------------------------------
def _e10(x: float, counting: str) -> float:
    return x / 1e10


def markdown_table(rows: list[dict], counting: str) -> str:
    unit = "MACs" if counting == "macs" else "FLOPs"
    base = {
        row["model"]: row["flops"] for row in rows if row["resolution"] == min(r["resolution"] for r in rows)
    }
    lines = [
        f"| model | resolution | {unit} ×10^10 | growth vs lowest | paper ×10^10 (multiply-adds) | train memory GB (est.) | fits 32 GB | activations GB |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        paper = PAPER_FLOPS_1E10.get(r["model"], {}).get(r["resolution"])
        lines.append(
            f"| {r['model']} | {r['resolution']}² | {_e10(r['flops'], counting):.1f} | "
            f"{r['flops'] / base[r['model']]:.2f}× | {'' if paper is None else paper} | "
            f"{r['train_memory_gb']:.1f} | {'yes' if r['train_memory_gb'] <= PAPER_OOM['gpu_gb'] else 'no (OOM)'} | "
            f"{r['activations_gb']:.1f} |"
        )
    return "\n".join(lines)


def plot(rows: list[dict], counting: str, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    # one unit beside the paper's: multiply-adds (its "FLOPs" are multiply-adds, docs/profile.md), in G MACs
    per_mac = 2.0 if counting == "flops" else 1.0
    fig, (a, b) = plt.subplots(1, 2, figsize=(10, 3.8))
    for kind, color in (("baseline", "tab:red"), ("hilmd", "tab:blue")):
        rs = [r for r in rows if r["model"] == kind]
        x = [r["resolution"] for r in rs]
        a.plot(x, [r["flops"] / per_mac / 1e9 for r in rs], "o-", color=color, label=f"{kind} (ours, measured)")
        a.plot(
            x,
            [r["parts"]["count_paper"] / per_mac / 1e9 for r in rs],
            "^:",
            color=color,
            label=f"{kind} (ours, the paper's counting: MACs of nn.Linear / nn.Conv calls)",
        )
        b.plot(x, [r["train_memory_gb"] for r in rs], "o-", color=color, label=f"{kind} (estimate)")
    px = sorted(PAPER_FLOPS_1E10["baseline"])
    a.plot(
        px,
        [PAPER_FLOPS_1E10["baseline"][k] * 10 for k in px],   # x 1e10 MACs -> G MACs
        "s--",
        color="tab:red",
        alpha=0.5,
        label="baseline (paper)",
    )
    lo = PAPER_FLOPS_1E10["baseline"][224] * 10
    a.plot(
        [224, 1000],
        [lo, lo * PAPER_GROWTH["hilmd"]],
        "s--",
        color="tab:blue",
        alpha=0.5,
        label="HiLM-D (paper: 1.05×)",
    )
    a.set(xlabel="input resolution (side, px)", ylabel="multiply-adds (G MACs)", title="(a) compute vs resolution")
    b.axhline(PAPER_OOM["gpu_gb"], color="gray", ls=":", label="32 GB V100")
    b.axvline(
        PAPER_OOM["baseline_fits_up_to"],
        color="tab:red",
        ls=":",
        alpha=0.5,
        label="paper: baseline OOM beyond 400²",
    )
    b.set(xlabel="input resolution (side, px)", ylabel="training memory (GB)", title="(b) memory vs resolution")
    for ax in (a, b):
        ax.legend(fontsize=7)
        ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def write_outputs(rows: list[dict], counting: str, out: Path) -> None:
    out.mkdir(parents=True, exist_ok=True)
    (out / "resolution_cost.md").write_text(
        markdown_table(rows, counting) + f"\n\nCounting: {counting}. Memory method: {MEMORY_METHOD}\n"
    )
    with open(out / "resolution_cost.csv", "w", newline="") as f:
        fields = [
            "model",
            "resolution",
            "flops",
            "train_memory_gb",
            "weights_gb",
            "grads_optimizer_gb",
            "activations_gb",
        ]
        w = csv.DictWriter(f, fieldnames=fields, extrasaction="ignore")
        w.writeheader()
        w.writerows(rows)
    (out / "resolution_cost.json").write_text(json.dumps({"rows": rows, "counting": counting}, indent=1))
    plot(rows, counting, out / "resolution_cost.png")
