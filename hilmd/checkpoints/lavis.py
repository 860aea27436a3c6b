"""The LAVIS layouts (BLIP-2's EVA ViT-g and Q-Former, as MiniGPT-4 and Video-LLaMA load them) mapped
onto transformers' ``Blip2VisionModel`` and ``Blip2QFormerModel``.

Names live in the *model namespace* of the release: the EVA file's keys get the ``visual_encoder.``
prefix LAVIS gives them when it builds the model, the training checkpoints' keys are used as they
are (``Qformer.bert.*``, ``query_tokens``, ``ln_vision.*``, ``llama_proj.*``, ``video_Qformer.bert.*``).
Files are merged in the order the release loads them (EVA ViT, then BLIP-2's stage-1 file, then the
MiniGPT-4 / Video-LLaMA checkpoint), each with ``strict=False``, so a key in a later file replaces
the same key from an earlier one -- as in the release.

EVA ViT (``lavis/models/eva_vit.py``) -> ``Blip2VisionModel``:

====================================  ==================================================
``cls_token``, ``pos_embed``          ``embeddings.class_embedding``, ``.position_embedding``
``patch_embed.proj.{weight,bias}``    ``embeddings.patch_embedding.{weight,bias}``
``blocks.i.norm1`` / ``norm2``        ``encoder.layers.i.layer_norm1`` / ``layer_norm2``
``blocks.i.attn.qkv.weight``          ``encoder.layers.i.self_attn.qkv.weight``
``blocks.i.attn.{q_bias,v_bias}``     ``encoder.layers.i.self_attn.qkv.bias`` = [q_bias, 0, v_bias]
``blocks.i.attn.proj``                ``encoder.layers.i.self_attn.projection``
``blocks.i.mlp.fc1`` / ``fc2``        ``encoder.layers.i.mlp.fc1`` / ``fc2``
``ln_vision`` (BLIP-2, after the ViT) ``post_layernorm``
====================================  ==================================================

LAVIS's ``create_eva_vit_g`` builds 39 blocks (BLIP-2 takes the second-last layer's features) and
loads the 40-block file with ``strict=False``: block 39 is ignored, by design. One
``layer_norm_eps`` covers the blocks and ``post_layernorm`` in transformers; it is set to the blocks'
1e-6, while LAVIS's ``ln_vision`` uses 1e-5 (see ``LN_VISION_EPS``; the same choice as the
Hugging Face BLIP-2 releases).

Q-Former (``lavis/models/blip2_models/Qformer.py``, prefix ``Qformer.bert.``) -> ``Blip2QFormerModel``:
the prefix dropped, ``embeddings.LayerNorm`` -> ``layernorm`` (it normalises the query tokens),
``.self.`` -> ``.attention.`` inside ``attention`` and ``crossattention``, ``intermediate_query`` /
``output_query`` kept; the text path the queries never use (``embeddings.word_embeddings``,
``embeddings.position_embeddings``, each layer's ``intermediate`` / ``output``, the LM head ``cls``)
is left out, as MiniGPT-4 and Video-LLaMA drop it.
"""

from __future__ import annotations

import json
import re
from collections.abc import Callable
from pathlib import Path

import torch

from .common import CheckpointError, Namespace, Part, Report, Rule, Source, build_state, expected_state

VIT = "visual_encoder."
LN_VISION_EPS = 1e-5  # BLIP-2's ln_vision: torch's LayerNorm default
VIT_EPS = 1e-6  # LAVIS's EVA blocks: partial(nn.LayerNorm, eps=1e-6)
EVA_G_LAYERS = 39  # lavis create_eva_vit_g(depth=39)
EVA_HEAD_DIM = 88  # lavis create_eva_vit_g(num_heads=1408 // 88)
BERT_HEAD_DIM = 64  # bert-base: 768 / 12
BERT_LN_EPS = 1e-12


def merge(sources: list[Source], prefixes: dict[str, str]) -> tuple[Namespace, list[str]]:
    """The release's model namespace: each file's keys (with ``prefixes[role]`` put in front), later
    files replacing earlier ones. Returns the names and a line per replaced key group."""
    names: Namespace = {}
    replaced: dict[tuple[str, str], int] = {}
    for src in sources:
        prefix = prefixes.get(src.role, "")
        for key, tensor in src.state.items():
            name = prefix + key
            if name in names:
                pair = (names[name][0].name, src.name)
                replaced[pair] = replaced.get(pair, 0) + 1
            names[name] = (src, tensor)
    notes = [f"{n} tensor(s) of {a} replaced by those of {b} (the release loads {b} after {a})"
             for (a, b), n in replaced.items()]
    return names, notes


def block_indices(names: Namespace, prefix: str) -> list[int]:
    pat = re.compile(re.escape(prefix) + r"(\d+)\.")
    return sorted({int(m.group(1)) for k in names if (m := pat.match(k))})


def _tensor(names: Namespace, key: str, file_hint: str) -> torch.Tensor:
    if key not in names:
        raise CheckpointError(f"{file_hint}: no {key}")
    return names[key][1]


# -- EVA ViT ------------------------------------------------------------------------------------------


def vision_config(names: Namespace, eva_file: str, num_layers: int | None = None, num_heads: int | None = None):
    """``Blip2VisionConfig`` of the EVA ViT in ``names`` (widths from the tensors' shapes)."""
    from transformers import Blip2VisionConfig

    cls = _tensor(names, VIT + "cls_token", eva_file)
    pos = _tensor(names, VIT + "pos_embed", eva_file)
    patch = _tensor(names, VIT + "patch_embed.proj.weight", eva_file)
    width, p = cls.shape[-1], patch.shape[-1]
    grid = round((pos.shape[1] - 1) ** 0.5)
    if grid * grid + 1 != pos.shape[1]:
        raise CheckpointError(f"{eva_file}: pos_embed {tuple(pos.shape)} is not 1 + a square grid of patches")
    blocks = block_indices(names, VIT + "blocks.")
    if not blocks:
        raise CheckpointError(f"{eva_file}: no blocks.N.* tensors")
    layers = EVA_G_LAYERS if num_layers is None else num_layers
    if len(blocks) < layers:
        raise CheckpointError(f"{eva_file}: {len(blocks)} blocks, fewer than the {layers} the model builds "
                              f"(--vit-layers)")
    if num_heads is None:
        if width % EVA_HEAD_DIM:
            raise CheckpointError(f"{eva_file}: width {width} is not a multiple of EVA's head size "
                                  f"{EVA_HEAD_DIM}; give the number of heads (--vit-heads)")
        num_heads = width // EVA_HEAD_DIM
    fc1 = _tensor(names, VIT + "blocks.0.mlp.fc1.weight", eva_file)
    return Blip2VisionConfig(
        hidden_size=width, intermediate_size=fc1.shape[0], num_hidden_layers=layers,
        num_attention_heads=num_heads, image_size=grid * p, patch_size=p, hidden_act="gelu",
        layer_norm_eps=VIT_EPS, qkv_bias=True, attention_dropout=0.0,
    )


def _qkv_bias(q: torch.Tensor, v: torch.Tensor) -> torch.Tensor:
    return torch.cat([q, torch.zeros_like(v), v])


_VIT_LAYER = {
    "layer_norm1": "norm1", "layer_norm2": "norm2", "self_attn.qkv": "attn.qkv",
    "self_attn.projection": "attn.proj", "mlp.fc1": "mlp.fc1", "mlp.fc2": "mlp.fc2",
}
_VIT_TOP = {
    "embeddings.class_embedding": VIT + "cls_token",
    "embeddings.position_embedding": VIT + "pos_embed",
    "embeddings.patch_embedding.weight": VIT + "patch_embed.proj.weight",
    "embeddings.patch_embedding.bias": VIT + "patch_embed.proj.bias",
    "post_layernorm.weight": "ln_vision.weight",
    "post_layernorm.bias": "ln_vision.bias",
}


def vision_rule(dst: str) -> Rule | None:
    """The source of one ``Blip2VisionModel`` tensor."""
    if dst in _VIT_TOP:
        return Rule((_VIT_TOP[dst],))
    m = re.fullmatch(r"encoder\.layers\.(\d+)\.(.+)\.(weight|bias)", dst)
    if m is None:
        return None
    i, module, kind = m.groups()
    block = f"{VIT}blocks.{i}."
    if module == "self_attn.qkv" and kind == "bias":
        return Rule((block + "attn.q_bias", block + "attn.v_bias"), _qkv_bias)
    if module not in _VIT_LAYER:
        return None
    return Rule((f"{block}{_VIT_LAYER[module]}.{kind}",))


def vit_block_reason(layers: int) -> tuple[str, str, str]:
    return ("vision", VIT.replace(".", r"\.") + r"blocks\.(?!(?:" + "|".join(map(str, range(layers))) + r")\.)\d+\.",
            f"EVA ViT blocks {layers}+: the model keeps {layers} (LAVIS's create_eva_vit_g builds 39 of "
            f"EVA-g's 40, BLIP-2 uses the second-last layer) and loads the file with strict=False")


# -- Q-Former ----------------------------------------------------------------------------------------


def qformer_config(names: Namespace, prefix: str, query_key: str, file_hint: str,
                   cross_attention_frequency: int, num_heads: int | None = None):
    """``Blip2QFormerConfig`` of the LAVIS Q-Former under ``prefix`` (``Qformer.bert.``)."""
    from transformers import Blip2QFormerConfig

    query = _tensor(names, query_key, file_hint)
    width = query.shape[-1]
    layers = block_indices(names, prefix + "encoder.layer.")
    if not layers or layers != list(range(len(layers))):
        raise CheckpointError(f"{file_hint}: no {prefix}encoder.layer.0..N-1 tensors (found layers {layers[:6]})")
    cross = [i for i in layers if f"{prefix}encoder.layer.{i}.crossattention.self.key.weight" in names]
    if not cross:
        raise CheckpointError(f"{file_hint}: no {prefix}encoder.layer.N.crossattention.* (not a Q-Former)")
    freq = _frequency(len(layers), cross, cross_attention_frequency)
    if freq is None:
        raise CheckpointError(f"{file_hint}: cross-attention in layers {cross} of {len(layers)}: not every "
                              f"k-th layer, which Blip2QFormerModel needs")
    enc = names[f"{prefix}encoder.layer.{cross[0]}.crossattention.self.key.weight"][1].shape[1]
    inter = _tensor(names, f"{prefix}encoder.layer.0.intermediate_query.dense.weight", file_hint).shape[0]
    if num_heads is None:
        if width % BERT_HEAD_DIM:
            raise CheckpointError(f"{file_hint}: Q-Former width {width} is not a multiple of BERT's head size "
                                  f"{BERT_HEAD_DIM}; give the number of heads (--qformer-heads)")
        num_heads = width // BERT_HEAD_DIM
    return Blip2QFormerConfig(
        hidden_size=width, num_hidden_layers=len(layers), num_attention_heads=num_heads,
        intermediate_size=inter, hidden_act="gelu", layer_norm_eps=BERT_LN_EPS,
        cross_attention_frequency=freq, encoder_hidden_size=enc, use_qformer_text_input=False,
    )


def _frequency(n: int, cross: list[int], preferred: int) -> int | None:
    """The k with cross-attention exactly in the layers i % k == 0 (the release's own k first)."""
    for k in [preferred, *range(1, n + 1)]:
        if cross == [i for i in range(n) if i % k == 0]:
            return k
    return None


def qformer_rule(prefix: str):
    """The source of one ``Blip2QFormerModel`` tensor, for a LAVIS Q-Former under ``prefix``."""
    def rule(dst: str) -> Rule | None:
        if dst.startswith("layernorm."):
            return Rule((prefix + "embeddings.LayerNorm." + dst.split(".", 1)[1],))
        m = re.fullmatch(r"encoder\.layer\.(\d+)\.(attention|crossattention)\.attention\.(.+)", dst)
        if m:
            return Rule((f"{prefix}encoder.layer.{m[1]}.{m[2]}.self.{m[3]}",))
        if dst.startswith("encoder.layer."):
            return Rule((prefix + dst,))
        return None
    return rule


def qformer_text_reason(group: str, prefix: str, who: str) -> tuple[str, str, str]:
    p = re.escape(prefix)
    cls = re.escape(prefix[: -len("bert.")] + "cls.") if prefix.endswith("bert.") else "(?!)"
    return (group, rf"(?:{p}embeddings\.(?:word_embeddings|position_embeddings|position_ids)"
                   rf"|{p}encoder\.layer\.\d+\.(?:intermediate|output)\.|{p}pooler\.|{cls})",
            f"Q-Former text path (word/position embeddings, text FFN, LM head): {who} drops it")


# -- which release file is this? ------------------------------------------------------------------------

KINDS = {
    "eva_vit": ("LAVIS's EVA ViT-g state dict (eva_vit_g.pth)", "--eva-vit"),
    "blip2_stage1": ("BLIP-2's stage-1 Q-Former checkpoint (blip2_pretrained*.pth)", "--qformer"),
    "minigpt4": ("a MiniGPT-4 checkpoint (llama_proj.*)", "--base minigpt4 --minigpt4"),
    "video_llama": ("a Video-LLaMA vision-language checkpoint (video_Qformer.*)", "--base video_llama --video-llama"),
    "video_llama_audio": ("a Video-LLaMA audio-branch checkpoint (audio_Qformer.* only)", "nothing: HiLM-D uses the "
                          "vision-language branch (e.g. finetune-vicuna7b-v2.pth)"),
    "hf": ("a Hugging Face state dict (vision_model.* / qformer.*)", "--base blip2|instructblip --hf FOLDER"),
    "unknown": ("not a checkpoint of any supported base", "nothing"),
}


def kind_of(state: dict) -> str:
    def has(prefix):
        return any(k.startswith(prefix) for k in state)

    if has("video_Qformer.") or "video_query_tokens" in state:
        return "video_llama"
    if has("audio_Qformer."):
        return "video_llama_audio"
    if "llama_proj.weight" in state:
        return "minigpt4"
    if has("Qformer.bert."):
        return "blip2_stage1"
    if "cls_token" in state and has("blocks.0.attn."):
        return "eva_vit"
    if has("vision_model.") or has("qformer."):
        return "hf"
    return "unknown"


def expect_kind(src: Source, kind: str) -> None:
    """A clear error when a file given for one role is another release's file."""
    got = kind_of(src.state)
    if got != kind:
        what, where = KINDS[got]
        raise CheckpointError(
            f"{src.role} {src.path}: expected {KINDS[kind][0]}, but this is {what} "
            f"(keys {sorted(src.state)[:4]}); it belongs to {where}"
        )


def home_of(sources: dict[str, Source], owner: Callable[[str], str]) -> Callable[[str], str]:
    """``home(key)``: 'FILE: KEY-IN-FILE' for a missing source key (``owner(key)`` -> role)."""
    def home(key: str) -> str:
        role = owner(key)
        src = sources[role]
        inner = key[len(VIT):] if role == "--eva-vit" and key.startswith(VIT) else key
        return f"{src.path}: {inner}"
    return home


STAGE1_HEADS = ("qformer", r"(?:vision_proj|text_proj|itm_head)\.|temp$",
                "BLIP-2 stage-1 contrastive and matching heads (ITC / ITM)")
STAGE2_LLM = ("qformer", r"(?:t5_proj|opt_proj|t5_model|opt_model)\.",
              "BLIP-2 stage-2 LLM and its projection")


def projection_state(group: str, names: Namespace, spec: dict[str, tuple[str, tuple]], report, used, home):
    """``hilmd_projection.safetensors``: output name -> (source key, expected shape)."""
    expected = {dst: torch.Size(shape) for dst, (_, shape) in spec.items()}
    return build_state(group, expected, lambda d: Rule((spec[d][0],)), names, report, used, home)


def llm_hidden_size(llm: str | None, proj_out: int, proj_file: str) -> dict:
    """Checks a recorded ``--llm`` folder against the projection's output width."""
    if llm is None:
        return {}
    folder = Path(llm)
    cfg_file = folder / "config.json"
    if not cfg_file.is_file():
        raise CheckpointError(f"--llm {folder}: no config.json (a Hugging Face causal LM folder is expected)")
    cfg = json.loads(cfg_file.read_text())
    hidden = cfg.get("hidden_size", cfg.get("text_config", {}).get("hidden_size"))
    if hidden != proj_out:
        raise CheckpointError(f"--llm {cfg_file}: hidden_size {hidden}, but {proj_file}'s llama_proj maps to "
                              f"{proj_out} (e.g. a 13B LLM with a 7B checkpoint)")
    return {"llm": {"path": str(folder.resolve()), "model_type": cfg.get("model_type"), "hidden_size": hidden,
                    "copied": False}}


def image_tower(eva_vit: Source, qformer: Source, release: Source, kind: str, flag: str, own: tuple[str, ...],
                vit_layers: int | None, vit_heads: int | None, qformer_heads: int | None):
    """BLIP-2's image tower as MiniGPT-4 and Video-LLaMA both build it: the EVA ViT file, BLIP-2's
    stage-1 Q-Former file and the release's own checkpoint (``kind``, given as ``flag``; its keys
    start with ``own``, the rest are the Q-Former file's) merged in LAVIS's load order, then the ViT
    (``vision/``) and the image Q-Former's config and state.
    Returns (report, names, home, used, vision, qcfg, qstate)."""

    def owner(key: str) -> str:   # the flag that names the file a key comes from
        return "--eva-vit" if key.startswith(VIT) else flag if key.startswith(own) else "--qformer"

    from transformers import Blip2QFormerModel, Blip2VisionModel

    expect_kind(eva_vit, "eva_vit")
    expect_kind(qformer, "blip2_stage1")
    expect_kind(release, kind)
    report = Report()
    names, notes = merge([eva_vit, qformer, release], {"--eva-vit": VIT})
    report.notes += notes
    home = home_of({"--eva-vit": eva_vit, "--qformer": qformer, flag: release}, owner)
    used: set[str] = set()
    eva_file, qformer_file = str(eva_vit.path), str(qformer.path)

    vcfg = vision_config(names, eva_file, vit_layers, vit_heads)
    vstate = build_state("vision", expected_state(Blip2VisionModel, vcfg), vision_rule, names, report, used, home)
    qcfg = qformer_config(names, "Qformer.bert.", "query_tokens", qformer_file, 2, qformer_heads)
    if qcfg.encoder_hidden_size != vcfg.hidden_size:
        raise CheckpointError(f"{qformer_file}: the Q-Former's cross-attention reads {qcfg.encoder_hidden_size}-wide "
                              f"features, the ViT in {eva_file} is {vcfg.hidden_size} wide")
    qstate = build_state("qformer", expected_state(Blip2QFormerModel, qcfg), qformer_rule("Qformer.bert."),
                         names, report, used, home)
    report.notes.append(
        f"vision: {vcfg.num_hidden_layers} of the file's {len(block_indices(names, VIT + 'blocks.'))} EVA blocks kept; "
        f"post_layernorm (BLIP-2's ln_vision) runs with the blocks' eps {VIT_EPS:g} instead of ln_vision's "
        f"{LN_VISION_EPS:g}: transformers has one layer_norm_eps for both (as in the Hugging Face BLIP-2 releases)")
    vision = Part("vision", Blip2VisionModel, vcfg, vstate)
    return report, names, home, used, vision, qcfg, qstate
