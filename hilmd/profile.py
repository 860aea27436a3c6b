"""FLOPs and training memory against input resolution at the paper's model sizes (Fig. compare).

    python -m hilmd.profile --resolutions 224 336 400 448 672 1000 [--json] [--out results/profile]
    python -m hilmd.profile --params

Every model is built on the ``meta`` device from configs: no weights, no memory, seconds. The
parts are the project's own modules (``hilmd.model``: ``TemporalStream`` with ``STAdapter`` /
``PAdapter``, ``HRSEncoder`` with the ResNet-50 backbone, ``QFormerProjection``, the query-aware
detector) around transformers' ``Blip2VisionModel`` (EVA-CLIP ViT-g/14 of MiniGPT-4),
``Blip2QFormerModel`` and ``LlamaForCausalLM`` (Vicuna-7B shapes).

Two models, one forward pass each (batch 1, L = 5 frames, ``text_tokens`` prompt+answer tokens):

* ``baseline`` at resolution R: the ST-Adapter model (temporal stream without the spatial stream)
  fed the 5-frame video at R² (the ViT's position embeddings are built for the (R // 14)² grid,
  which is what interpolating them costs in FLOPs and memory: the same shapes), Q-Former, LLM and
  the query-aware detector on the visual tokens Z_v.
* ``hilmd`` at R: the 5 x 224² video through the same stream, one HR frame at R² through the
  ResNet-50 HRS encoder, 3 P-Adapters, the LLM and the query-aware detector on I.

Training memory (GB = 2^30 bytes) is an estimate with the method stated in ``MEMORY_METHOD``.
"""

from __future__ import annotations

import argparse
import csv
import json
import sys
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import torch
from torch import nn

from hilmd.flops import Counting, count_flops

# -- the paper's numbers (Fig. compare, Table training, §3.2) -------------------------------------
PAPER_FLOPS_1E10 = {"baseline": {224: 156.9, 1000: 2040.2}}
PAPER_GROWTH = {"baseline": 13.0, "hilmd": 1.05}  # FLOPs at 1000² / FLOPs at 224²
PAPER_OOM = {"gpu_gb": 32.0, "baseline_fits_up_to": 400, "hilmd_fits_up_to": 1000}
PAPER_PARAMS_M = {"spatial_stream_adapters": 1.36, "trainable_frozen_llm": 106.8, "trainable_lora_llm": 115.7}

GIB = 2**30

MEMORY_METHOD = (
    "weights: frozen parameters in bf16 (2 B); trainable parameters in fp32 (4 B) with fp32 "
    "gradients (4 B) and AdamW's two fp32 moments (8 B), i.e. 16 B per trainable parameter "
    "(bf16-mixed training); activations: the bytes of every tensor autograd saves for backward "
    "during one bf16 forward pass (saved_tensors_hooks on meta tensors, deduplicated by storage, "
    "parameters excluded), with eager attention (probabilities materialised, as in the 2023 "
    "MiniGPT-4 / LAVIS code the paper builds on). Not included: CUDA context and allocator "
    "overhead (about 0.5-1 GB), transient buffers of the backward pass."
)


# -- paper-size configuration --------------------------------------------------------------------
@dataclass
class PaperSize:
    """Shapes of the paper's setting (MiniGPT-4 backbone, §4.1). Only shapes matter here."""

    frames: int = 5
    video_size: int = 224
    text_tokens: int = 64  # prompt + answer tokens beside the visual tokens (a ROLISP caption is ~40)
    vit: dict = field(
        default_factory=lambda: dict(
            hidden_size=1408,
            num_hidden_layers=39,
            num_attention_heads=16,
            intermediate_size=6144,
            patch_size=14,
            image_size=224,
            qkv_bias=True,
            layer_norm_eps=1e-6,
        )
    )
    qformer: dict = field(
        default_factory=lambda: dict(
            hidden_size=768,
            num_hidden_layers=12,
            num_attention_heads=12,
            intermediate_size=3072,
            cross_attention_frequency=2,
        )
    )
    num_query_tokens: int = 32
    llm: dict = field(
        default_factory=lambda: dict(
            hidden_size=4096,
            num_hidden_layers=32,
            num_attention_heads=32,
            num_key_value_heads=32,
            intermediate_size=11008,
            vocab_size=32000,
            max_position_embeddings=2048,
        )
    )
    hrs_encoder: str = "resnet50"
    hrs_dim: int = 256
    num_scales: int = 3
    num_p_adapters: int = 3
    p_adapter_heads: int = 8
    st_adapter_dim: int = 384
    lora_r: int = 8
    lora_alpha: int = 16
    lora_target_modules: tuple[str, ...] = ("q_proj", "v_proj")


# -- building the models on meta -----------------------------------------------------------------
class ProfiledModel(nn.Module):
    """The forward pass of one training step (no data, no tokenizer): what the profile counts."""

    def __init__(
        self, size: PaperSize, kind: str, resolution: int, attn: str = "eager", training: str = "frozen"
    ):
        super().__init__()
        from hilmd.model.detector import QueryAwareDetector
        from hilmd.model.llm import LanguageModel, build_causal_lm
        from hilmd.model.projection import QFormerProjection, build_qformer
        from hilmd.model.vision import TemporalStream, build_vit

        if kind not in ("baseline", "hilmd"):
            raise ValueError(kind)
        self.kind, self.size, self.resolution = kind, size, resolution
        video_size = resolution if kind == "baseline" else size.video_size
        vit = build_vit("blip2", size.vit | {"image_size": video_size})
        self.spatial = None
        p_adapters = None
        if kind == "hilmd":
            from hilmd.model.hrs_encoder import HRSEncoder, build_backbone
            from hilmd.model.p_adapter import PAdapter, p_adapter_blocks

            self.spatial = HRSEncoder(
                build_backbone(size.hrs_encoder), num_scales=size.num_scales, dim=size.hrs_dim
            )
            blocks = p_adapter_blocks(size.vit["num_hidden_layers"], size.num_p_adapters)
            p_adapters = {
                b: PAdapter(size.vit["hidden_size"], size.hrs_dim, size.p_adapter_heads) for b in blocks
            }
        self.temporal = TemporalStream(
            vit,
            "blip2",
            size.frames,
            st_adapter=True,
            st_adapter_dim=size.st_adapter_dim,
            p_adapters=p_adapters,
        )
        qformer = build_qformer(size.vit["hidden_size"], size.qformer)
        self.projection = QFormerProjection(
            qformer, size.vit["hidden_size"], size.llm["hidden_size"], size.num_query_tokens, size.frames
        )
        self.llm = LanguageModel(
            build_causal_lm(size.llm | {"model_type": "llama"}),
            tokenizer=None,
            training=training,
            lora_r=size.lora_r,
            lora_alpha=size.lora_alpha,
            lora_target_modules=list(size.lora_target_modules),
        )
        self.llm.apply_training_mode()
        # the detector reads I (its 3 scales) in HiLM-D, the visual tokens Z_v in the baseline (§4.2)
        feature_dims = [size.hrs_dim] * size.num_scales if kind == "hilmd" else [size.llm["hidden_size"]]
        self.detector = QueryAwareDetector(size.llm["hidden_size"], feature_dims)
        for m in (self.temporal.vit, self.projection.qformer, self.llm.model):
            m.config._attn_implementation = attn
        self.set_trainable()

    # which parameters train, as ``HiLMD._param_group`` declares it at paper size (checked by a
    # test): ViT, pretrained Q-Former and LLM frozen (LoRA adapters train); the ST- and P-Adapters,
    # the HRS encoder, the frame embedding and linear projection, and the detector train.
    def set_trainable(self) -> None:
        lora = [p for n, p in self.llm.named_parameters() if "lora_" in n]
        for p in self.parameters():
            p.requires_grad_(False)
        for p in lora:
            p.requires_grad_(True)
        trainable = [
            self.temporal.st_adapters,
            self.temporal.p_adapters,
            self.spatial,
            self.projection,
            self.detector,
        ]
        for m in trainable:
            if m is not None:
                m.requires_grad_(True)
        self.projection.qformer.requires_grad_(False)  # pretrained (MiniGPT-4) Q-Former and its queries: frozen
        self.projection.query_tokens.requires_grad_(False)

    def inputs(self, device="meta", dtype=torch.float32) -> dict:
        s = self.size
        video_size = self.resolution if self.kind == "baseline" else s.video_size
        x = {
            "video": torch.rand(1, s.frames, 3, video_size, video_size, device=device, dtype=dtype),
            "text": torch.randint(0, s.llm["vocab_size"], (1, s.text_tokens), device=device),
        }
        if self.kind == "hilmd":
            x["hr"] = torch.rand(1, 1, 3, self.resolution, self.resolution, device=device, dtype=dtype)
        return x

    def forward(self, video, text, hr=None):
        scales = self.spatial(hr) if self.spatial is not None else None
        spatial = torch.cat(scales, dim=1) if scales is not None else None
        v = self.temporal(video, spatial)
        z_v = self.projection(v)
        z_t = self.llm.embed(text)
        embeds = torch.cat([z_v, z_t], dim=1)
        # batch 1, nothing padded: a ready 4D causal mask, because building one from a 2D mask (or
        # checking position ids for packed sequences) calls .item(), which meta tensors cannot
        n = embeds.shape[1]
        causal = torch.full(
            (1, 1, n, n), torch.finfo(embeds.dtype).min, dtype=embeds.dtype, device=embeds.device
        )
        out = self.llm.model(
            inputs_embeds=embeds, attention_mask=causal.triu(1), output_hidden_states=True, use_cache=False
        )
        logits = out.logits[:, z_v.shape[1] : -1]
        loss = nn.functional.cross_entropy(logits.flatten(0, 1).float(), text[:, 1:].flatten())
        h = out.hidden_states[-1][:, -1]
        det = self.detector(h, scales if scales is not None else [z_v])
        loss = loss + det["boxes"].float().abs().mean() + det["logits"].float().logsumexp(-1).mean()
        return loss


def build(
    kind: str, resolution: int, size: PaperSize | None = None, attn: str = "eager", training: str = "frozen"
) -> ProfiledModel:
    with torch.device("meta"):
        return ProfiledModel(size or PaperSize(), kind, resolution, attn, training).eval()


# -- measuring -----------------------------------------------------------------------------------
def count_forward_flops(model: ProfiledModel, counting: Counting = "flops") -> tuple[int, dict[str, int]]:
    x = model.inputs()
    # grad mode on (nothing is run backward): under no_grad, views of trainable parameters confuse
    # the module tracker of FlopCounterMode ("Expected gradient function to be set")
    with count_flops(counting) as fc:
        model(**x)
    mods = fc.by_module()
    parts = {}
    for name, _ in model.named_children():
        # the outermost module paths under the child that ran (the LLM runs as ``llm.model``)
        keys = [k for k in mods if k == f"ProfiledModel.{name}" or k.startswith(f"ProfiledModel.{name}.")]
        outer = [k for k in keys if not any(k != o and k.startswith(o + ".") for o in keys)]
        parts[name] = sum(mods[k] for k in outer)
    return fc.total, parts


def saved_activation_bytes(fn: Callable[[], torch.Tensor], exclude: list[torch.Tensor]) -> int:
    """Bytes of the distinct storages autograd saves for backward while ``fn`` runs."""
    excluded = {id(p.untyped_storage()) for p in exclude}
    storages: dict[int, torch.UntypedStorage] = {}

    def pack(t: torch.Tensor):
        s = t.untyped_storage()
        if id(s) not in excluded:
            storages.setdefault(id(s), s)
        return t

    with torch.autograd.graph.saved_tensors_hooks(pack, lambda t: t):
        fn()
    return sum(s.nbytes() for s in storages.values())


def memory_estimate(model: ProfiledModel) -> dict[str, float]:
    trainable = sum(p.numel() for p in model.parameters() if p.requires_grad)
    frozen = sum(p.numel() for p in model.parameters() if not p.requires_grad)
    model = model.to(torch.bfloat16)
    x = model.inputs(dtype=torch.bfloat16)
    act = saved_activation_bytes(lambda: model(**x), list(model.parameters()))
    weights = frozen * 2 + trainable * 4
    states = trainable * (4 + 8)
    return {
        "weights_gb": weights / GIB,
        "grads_optimizer_gb": states / GIB,
        "activations_gb": act / GIB,
        "train_memory_gb": (weights + states + act) / GIB,
    }


def profile(
    resolutions: list[int], counting: Counting = "flops", size: PaperSize | None = None
) -> list[dict]:
    rows = []
    for kind in ("baseline", "hilmd"):
        for r in resolutions:
            model = build(kind, r, size)
            flops, parts = count_forward_flops(model, counting)
            mem = memory_estimate(model)
            rows.append(
                {
                    "model": kind,
                    "resolution": int(r),
                    "flops": float(flops),
                    "train_memory_gb": round(mem["train_memory_gb"], 3),
                    "parts": parts,
                    **{k: round(v, 3) for k, v in mem.items() if k != "train_memory_gb"},
                }
            )
    return rows


# -- parameter counts ----------------------------------------------------------------------------
def build_hilmd(size: PaperSize | None = None, encoder: str | None = None, training: str = "frozen"):
    """The project's ``hilmd.model.HiLMD`` itself at paper size on meta (its own trainable declaration).

    The Q-Former is marked frozen (``projection.frozen: true``), as it is when loaded from MiniGPT-4.
    """
    from hilmd.model import HiLMD
    from hilmd.model.settings import LLMSettings, ProjectionSettings, SpatialSettings, VisionSettings

    size = size or PaperSize()
    with torch.device("meta"):
        return HiLMD(
            vision=VisionSettings(
                kind="blip2", config=size.vit, num_frames=size.frames, st_adapter_dim=size.st_adapter_dim
            ),
            spatial=SpatialSettings(
                encoder=encoder or size.hrs_encoder,
                dim=size.hrs_dim,
                num_scales=size.num_scales,
                num_p_adapters=size.num_p_adapters,
                num_heads=size.p_adapter_heads,
            ),
            projection=ProjectionSettings(
                type="qformer", config=size.qformer, frozen=True, num_query_tokens=size.num_query_tokens
            ),
            llm=LLMSettings(
                config=size.llm | {"model_type": "llama"},
                training=training,
                lora_r=size.lora_r,
                lora_alpha=size.lora_alpha,
                lora_target_modules=list(size.lora_target_modules),
            ),
        )


def parameter_counts(size: PaperSize | None = None) -> dict[str, dict[str, int]]:
    """Trainable parameters per part of ``HiLMD`` at paper size, for both HRS encoders and LLM modes."""
    size = size or PaperSize()
    out: dict[str, dict[str, int]] = {}
    for encoder in ("hrs_resnet", "resnet50"):
        for training in ("frozen", "lora"):
            counts = build_hilmd(size, encoder, training).parameter_counts()
            out[f"{encoder}, LLM {training}"] = {k: v["trainable"] for k, v in counts.items()}
    frozen = build_hilmd(size, "resnet50").parameter_counts()
    out["frozen parts (total)"] = {k: v["total"] - v["trainable"] for k, v in frozen.items()}
    h, layers = size.llm["hidden_size"], size.llm["num_hidden_layers"]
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


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m hilmd.profile", description=__doc__.split("\n")[0])
    p.add_argument("--resolutions", type=int, nargs="+", default=[224, 336, 400, 448, 672, 1000])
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
        "--text-tokens",
        type=int,
        default=PaperSize.text_tokens,
        help="prompt + answer tokens beside the 32 visual tokens",
    )
    p.add_argument(
        "--hrs-encoder",
        default=PaperSize.hrs_encoder,
        choices=["resnet50", "resnet101", "hrs_resnet"],
        help="HRS encoder of the hilmd rows (Table HRES: ResNet-50)",
    )
    args = p.parse_args(argv)
    size = PaperSize(text_tokens=args.text_tokens, hrs_encoder=args.hrs_encoder)
    if args.params:
        print(params_table(parameter_counts(size)))
        return 0
    rows = profile(args.resolutions, args.counting, size)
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
