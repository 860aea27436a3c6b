"""The real ``HiLMD`` at any scale on the ``meta`` device, without a single weight file.

A config names its pretrained parts by path: ``${HILMD_VISION_PATH}`` (paper scale) or a stage-0
folder ``artifacts/tiny-v3/llm`` (tiny scale). :func:`without_weights` rewrites every such path of
``model.init_args`` into the random config of the same architecture -- the release's shapes, from
``ARCHITECTURES`` (keyed by the environment variable the path names) or, for a stage-0 folder,
from its ``config.json`` when it exists and from the stage-0 recipe (``hilmd.artifacts``) when it
does not -- and :func:`build_meta` builds the model through the public ``HiLMD`` constructor under
``torch.device("meta")``: every parameter has its real shape and no storage, so a 7B model is
built in a few seconds and counted, profiled or fed a batch of meta tensors.

The tokenizer of a rewritten LLM is a stand-in of the real one's size (``stand_in_tokenizer``: the
built-in BPE padded with unused entries), so that the embedding matrix, the LM head and the
``<image>`` / ``<bin_k>`` tokens get the ids and shapes the real tokenizer gives them.

What the rewrite keeps: the rules that depend on a path being set. ``projection.frozen: null``
(frozen iff pretrained) becomes the explicit value; a path the model refuses (beside an
``llm.kind`` or ``spatial.encoder`` whose spec says ``pretrained: False``) is left in place so
that the model raises its own error. A path of no known architecture raises :class:`UnknownWeights`
naming the key; add its architecture to ``ARCHITECTURES``.
"""

from __future__ import annotations

import contextlib
import copy
import json
import os
import re
import tempfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import torch

# -- the releases' shapes ---------------------------------------------------------------------------
# EVA-CLIP ViT-g/14 as BLIP-2 / MiniGPT-4 use it: LAVIS keeps 39 of its 40 blocks (the last is dropped).
EVA_VIT_G = dict(
    hidden_size=1408,
    num_hidden_layers=39,
    num_attention_heads=16,
    intermediate_size=6144,
    patch_size=14,
    image_size=224,
    layer_norm_eps=1e-6,
    hidden_act="gelu",
    qkv_bias=True,
)
# BLIP-2's Q-Former (BERT-base with cross-attention every other layer over the ViT-g tokens).
BLIP2_QFORMER = dict(
    hidden_size=768,
    num_hidden_layers=12,
    num_attention_heads=12,
    intermediate_size=3072,
    cross_attention_frequency=2,
    encoder_hidden_size=1408,
)
# Video-LLaMA's video Q-Former: 2 layers, cross-attention in each, over the image Q-Former's 768-d outputs.
VIDEO_QFORMER = dict(
    hidden_size=768,
    num_hidden_layers=2,
    num_attention_heads=12,
    intermediate_size=3072,
    cross_attention_frequency=1,
    encoder_hidden_size=768,
)
VICUNA_7B = dict(
    model_type="llama",
    hidden_size=4096,
    num_hidden_layers=32,
    num_attention_heads=32,
    num_key_value_heads=32,
    intermediate_size=11008,
    vocab_size=32000,
    max_position_embeddings=2048,
    rms_norm_eps=1e-6,
)
OPT_1_3B = dict(
    model_type="opt",
    hidden_size=2048,
    num_hidden_layers=24,
    num_attention_heads=32,
    ffn_dim=8192,
    vocab_size=50272,
    max_position_embeddings=2048,
    word_embed_proj_dim=2048,
    do_layer_norm_before=True,
)
# LLaVA-1.5-7B (llava-1.5-7b-hf's config.json): CLIP ViT-L/14 at 336² read at block -2 without CLS,
# the 2-layer GELU projector, Vicuna-1.5-7B (Llama-2-7B shapes, 4096 positions, vocabulary padded to
# 32064; the tokenizer's 32000 tokens + <image> 32000 + <pad> 32001).
LLAVA15_7B = dict(
    model_type="llava",
    image_token_index=32000,
    projector_hidden_act="gelu",
    vision_feature_layer=-2,
    vision_feature_select_strategy="default",
    tie_word_embeddings=False,
    text_config=dict(model_type="llama", hidden_size=4096, intermediate_size=11008, num_hidden_layers=32,
                     num_attention_heads=32, num_key_value_heads=32, max_position_embeddings=4096,
                     rms_norm_eps=1e-5, vocab_size=32064, pad_token_id=32001),
    vision_config=dict(model_type="clip_vision_model", hidden_size=1024, intermediate_size=4096,
                       num_hidden_layers=24, num_attention_heads=16, image_size=336, patch_size=14,
                       projection_dim=768),
)
# Qwen2.5-VL-7B-Instruct (its config.json): the 32-block ViT (1280 wide, window 112 px, full attention
# at blocks 7 / 15 / 23 / 31, temporal patch 2, 2x2 merger to 3584), the Qwen2.5-7B LLM with mRoPE
# sections [16, 24, 24]; vocabulary 152064 rows (the tokenizer's 151665 tokens).
QWEN2_5_VL_7B = dict(
    model_type="qwen2_5_vl",
    image_token_id=151655,
    video_token_id=151656,
    vision_start_token_id=151652,
    vision_end_token_id=151653,
    tie_word_embeddings=False,
    text_config=dict(hidden_size=3584, intermediate_size=18944, num_hidden_layers=28, num_attention_heads=28,
                     num_key_value_heads=4, max_position_embeddings=128000, rms_norm_eps=1e-6,
                     rope_theta=1000000.0, vocab_size=152064, sliding_window=32768, use_sliding_window=False,
                     max_window_layers=28, bos_token_id=151643, eos_token_id=151645,
                     rope_scaling={"type": "mrope", "mrope_section": [16, 24, 24]}),
    vision_config=dict(depth=32, hidden_size=1280, intermediate_size=3420, num_heads=16, out_hidden_size=3584,
                       patch_size=14, spatial_merge_size=2, temporal_patch_size=2, window_size=112,
                       fullatt_block_indexes=[7, 15, 23, 31], tokens_per_second=2, hidden_act="silu"),
)
# The HRS backbones of Table HRES, as ``hilmd.model.hrs_encoder.build_backbone`` builds them.
RESNET = dict(embedding_size=64, hidden_sizes=[256, 512, 1024, 2048], layer_type="bottleneck")
RESNET50 = RESNET | {"depths": [3, 4, 6, 3]}
RESNET101 = RESNET | {"depths": [3, 4, 23, 3]}
VIT_B = dict(
    hidden_size=768,
    num_hidden_layers=12,
    num_attention_heads=12,
    intermediate_size=3072,
    patch_size=16,
    image_size=224,
)
VIT_L = dict(
    hidden_size=1024,
    num_hidden_layers=24,
    num_attention_heads=16,
    intermediate_size=4096,
    patch_size=16,
    image_size=224,
)


@dataclass(frozen=True)
class Architecture:
    """What a weights path stands for: the settings group, the random config that replaces it."""

    name: str
    group: str  # vision | projection | llm | spatial
    config: dict
    extra: dict = field(default_factory=dict)  # further settings of the group (e.g. vision.kind)
    vocab: int | None = None  # an LLM's tokenizer size (``len(tokenizer)``), when the path also gives it
    encoder: str | None = None  # spatial: the encoder these weights are for
    config_key: str = "config"  # the group's field the config goes to


#: environment variable named in a weights path -> the architecture behind it
ARCHITECTURES: dict[str, Architecture] = {
    "HILMD_VISION_PATH": Architecture("EVA-CLIP ViT-g/14", "vision", EVA_VIT_G, {"kind": "blip2"}),
    "HILMD_QFORMER_PATH": Architecture("BLIP-2 Q-Former", "projection", BLIP2_QFORMER),
    "HILMD_INSTRUCTBLIP_QFORMER_PATH": Architecture("InstructBLIP Q-Former", "projection", BLIP2_QFORMER),
    "HILMD_VIDEO_QFORMER_PATH": Architecture(
        "Video-LLaMA video Q-Former", "projection", VIDEO_QFORMER, config_key="video_config"
    ),
    "HILMD_LLM_PATH": Architecture("Vicuna-7B", "llm", VICUNA_7B, vocab=32000),
    "HILMD_OPT_PATH": Architecture("OPT-1.3B", "llm", OPT_1_3B, vocab=50265),
    # a one-folder base: the whole release under llm (vision / projection take their parts from it);
    # the stand-in tokenizer's 32000 tokens get <image> at 32000, the config's image_token_index
    "HILMD_LLAVA15_PATH": Architecture("LLaVA-1.5-7B", "llm", LLAVA15_7B, vocab=32000),
    # Qwen2.5-VL: the stand-in tokenizer's 151665 tokens get Qwen's chat / vision tokens after them
    "HILMD_QWEN2_5_VL_PATH": Architecture("Qwen2.5-VL-7B-Instruct", "llm", QWEN2_5_VL_7B, vocab=151665),
    "HILMD_RESNET50_PATH": Architecture("ResNet-50", "spatial", RESNET50, encoder="resnet50"),
    "HILMD_RESNET101_PATH": Architecture("ResNet-101", "spatial", RESNET101, encoder="resnet101"),
    "HILMD_VIT_B_PATH": Architecture("ViT-B/16", "spatial", VIT_B, encoder="vit_b"),
    "HILMD_VIT_L_PATH": Architecture("ViT-L/16", "spatial", VIT_L, encoder="vit_l"),
}

#: the settings fields that hold a weights path, per group (a new part adds its field here)
WEIGHT_FIELDS = {
    "vision": ("pretrained",),
    "projection": ("pretrained", "video_pretrained", "proj_pretrained", "instruct_pretrained"),
    "llm": ("pretrained", "tokenizer"),
    "spatial": ("pretrained",),
}

_ENV = re.compile(r"\$\{?([A-Za-z_][A-Za-z0-9_]*)\}?")


class UnknownWeights(ValueError):
    """A weights path whose architecture this module does not know."""


# -- stage-0 folders ----------------------------------------------------------------------------------
def _stage0_architecture(path: str, group: str, field_name: str) -> Architecture | None:
    """A stage-0 folder (``artifacts/<version>/<part>``) -> its architecture, or None if not one."""
    parts = Path(path).parts
    if "artifacts" not in parts[:-1]:
        return None
    i = parts.index("artifacts")
    if len(parts) != i + 3:
        return None
    version, part = parts[i + 1], parts[i + 2]
    folder = Path(os.path.expanduser(path))
    from hilmd.artifacts import RECIPE_VERSION, Stage0Recipe

    if not folder.is_dir() and version != RECIPE_VERSION:
        raise UnknownWeights(
            f"{path}: stage 0 builds artifacts/{RECIPE_VERSION} (hilmd.artifacts.RECIPE_VERSION), "
            f"so {version}/ will never exist"
        )
    saved = json.loads((folder / "config.json").read_text()) if (folder / "config.json").is_file() else None
    recipe = Stage0Recipe()
    name = f"stage-0 {part} ({'config.json' if saved else 'recipe: not built yet'})"
    if part == "clip_vision":
        cfg = _strip(saved) if saved else dict(recipe.clip_vision)
        return Architecture(name, "vision", cfg, {"kind": "clip"})
    if part in ("llm", "tokenizer"):
        cfg = (
            _strip(saved)
            if saved
            else dict(recipe.llm) | {"model_type": "llama", "vocab_size": recipe.vocab_size}
        )
        if field_name == "tokenizer" and folder.is_dir():
            return None  # a real tokenizer on disk: read it
        return Architecture(name, "llm", cfg, vocab=cfg.get("vocab_size", recipe.vocab_size))
    if part == "llava15":  # stage 0's parts in LLaVA's format (hilmd.artifacts.build_llava15)
        if saved:
            cfg = _strip(saved)
        else:
            cfg = dict(model_type="llava", image_token_index=recipe.vocab_size, vision_feature_layer=-2,
                       vision_feature_select_strategy="default", tie_word_embeddings=recipe.llm["tie_word_embeddings"],
                       text_config=dict(recipe.llm) | {"model_type": "llama", "vocab_size": recipe.vocab_size + 1},
                       vision_config=dict(recipe.clip_vision) | {"model_type": "clip_vision_model"})
        return Architecture(name, "llm", cfg, vocab=cfg["image_token_index"])
    if part == "projection":  # a linear layer whose shape the model fixes: no config
        return Architecture(name, "projection", {}, config_key="")
    if part in ("resnet50", "vit_b"):
        cfg = _strip(saved) if saved else dict(getattr(recipe, part))
        return Architecture(name, "spatial", cfg, encoder=part)
    raise UnknownWeights(
        f"{path}: no stage-0 part {part!r} known (clip_vision, llm, tokenizer, projection, llava15, resnet50, vit_b)"
    )


def _strip(saved: dict) -> dict:
    """A saved ``config.json`` as config kwargs (bookkeeping keys dropped)."""
    drop = {"architectures", "transformers_version", "torch_dtype", "dtype", "_name_or_path", "auto_map"}
    return {k: v for k, v in saved.items() if k not in drop}


def architecture_of(path: str, group: str, field_name: str = "pretrained") -> Architecture | None:
    """The architecture behind ``path`` of ``model.init_args.<group>.<field_name>`` (None: not weights)."""
    m = _ENV.search(path)
    if m:
        arch = ARCHITECTURES.get(m.group(1))
        if arch is None:
            raise UnknownWeights(
                f"no known architecture for ${{{m.group(1)}}}; add it to hilmd.profiling.meta.ARCHITECTURES"
            )
        if arch.group != group:
            raise UnknownWeights(
                f"${{{m.group(1)}}} holds the {arch.name} ({arch.group}), not a {group} part"
            )
        return arch
    return _stage0_architecture(path, group, field_name)


# -- the tokenizer stand-in -------------------------------------------------------------------------
def stand_in_tokenizer(vocab_size: int, root: str | Path | None = None) -> str:
    """A folder with a tokenizer of exactly ``vocab_size`` tokens: the built-in BPE (so prompts get
    realistic lengths) with unused filler entries up to the size. Written once per size."""
    root = Path(root or Path(tempfile.gettempdir()) / f"hilmd-meta-tokenizers-{os.getuid()}")
    out = root / f"vocab-{vocab_size}"
    if (out / "tokenizer.json").is_file():
        return str(out)
    from tokenizers import Tokenizer
    from transformers import PreTrainedTokenizerFast

    from hilmd.model.tokenizer import SPECIAL, _build_json

    data = json.loads(_build_json(1024))
    vocab = data["model"]["vocab"]
    if vocab_size < len(vocab):
        raise ValueError(f"a stand-in tokenizer needs at least {len(vocab)} tokens, got {vocab_size}")
    for i in range(len(vocab), vocab_size):
        vocab[f"<unused_{i}>"] = i
    tok = PreTrainedTokenizerFast(tokenizer_object=Tokenizer.from_str(json.dumps(data)), **SPECIAL)
    assert len(tok) == vocab_size, (len(tok), vocab_size)
    root.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(dir=root))
    tok.save_pretrained(tmp)
    try:
        tmp.rename(out)
    except OSError:  # written meanwhile by another process
        pass
    return str(out)


# -- the rewrite ------------------------------------------------------------------------------------
@dataclass
class Rewrite:
    """One weights path replaced: ``key`` = its dotted settings key."""

    key: str
    path: str
    architecture: str


def without_weights(
    init_args: dict[str, Any], tokenizer_root: str | Path | None = None
) -> tuple[dict[str, Any], list[Rewrite]]:
    """``model.init_args`` with every weights path replaced by its architecture's random config."""
    args = copy.deepcopy(init_args)
    done: list[Rewrite] = []
    for group, names in WEIGHT_FIELDS.items():
        g = args.get(group)
        if not isinstance(g, dict):
            continue
        for name in names:
            path = g.get(name)
            if not path:
                continue
            key = f"model.init_args.{group}.{name}"
            try:
                arch = architecture_of(str(path), group, name)
            except UnknownWeights as err:
                raise UnknownWeights(f"{key}: {err}") from None
            if arch is None:
                continue
            if not _rewrite(g, group, name, arch, tokenizer_root):
                continue
            done.append(Rewrite(key, str(path), arch.name))
    return args, done


def _spec(group: str, g: dict):
    """The registry spec the settings group ``g`` names (its setting's default where unset)."""
    from hilmd.model import settings

    cls, field_name = {"llm": ("LLMSettings", "kind"), "spatial": ("SpatialSettings", "encoder")}[group]
    registry = settings.REGISTRY_FIELDS[(cls, field_name)]
    name = g.get(field_name, getattr(getattr(settings, cls), field_name))
    return registry.get(name) if name in registry else None   # (an unknown name: the model refuses it)


def _rewrite(g: dict, group: str, name: str, arch: Architecture, tokenizer_root) -> bool:
    """Replace ``g[name]`` in place; False where the path is left for the model to refuse."""
    if group == "llm":
        if name == "pretrained" and getattr(_spec("llm", g), "pretrained", True) is False:
            return False  # a kind trained from scratch: HiLMD says "llm.pretrained must be null"
        if name == "pretrained":
            g["config"] = dict(arch.config)
            g["pretrained"] = None
            if not g.get("tokenizer") and arch.vocab:  # the tokenizer came with the weights
                g["tokenizer"] = stand_in_tokenizer(arch.vocab, tokenizer_root)
        else:  # the tokenizer path of a known LLM
            g["tokenizer"] = stand_in_tokenizer(arch.vocab or arch.config["vocab_size"], tokenizer_root)
        return True
    if group == "spatial":
        if getattr(_spec("spatial", g), "pretrained", True) is False:
            return False  # an encoder that takes no weights: the model says so
        if arch.encoder != g.get("encoder"):
            raise UnknownWeights(
                f"model.init_args.spatial.pretrained: {arch.name} weights for spatial.encoder "
                f"{g.get('encoder')!r}"
            )
    if group == "projection" and name == "pretrained" and g.get("frozen") is None:
        g["frozen"] = True  # frozen iff pretrained, and it was (a type without a folder of its own ignores it)
    if arch.config_key:
        g[arch.config_key] = dict(arch.config)
    g.update(arch.extra)
    g[name] = None
    return True


def build_meta(
    init_args: dict[str, Any],
    class_path: str = "hilmd.model.HiLMD",
    rewrite: bool = True,
    attn: str | None = "eager",
    device: str | torch.device = "meta",
):
    """The model of ``model.init_args`` on the meta device (weights paths rewritten unless told not to).

    ``attn``: the attention implementation of every transformers part. ``eager`` (the default) is
    the one that runs on meta tensors -- SDPA's mask preparation asks ``.item()`` of the padding mask
    -- and the one of the 2023 LAVIS / MiniGPT-4 code (attention probabilities materialised);
    ``None`` keeps the model's own. ``device`` builds on another device instead (random weights).
    """
    import importlib

    from transformers import PreTrainedModel

    if rewrite:
        init_args, _ = without_weights(init_args)
    module, _, name = class_path.rpartition(".")
    cls = getattr(importlib.import_module(module), name)
    with torch.device(device):
        model = cls(**init_args)
    if attn is not None:
        for m in model.modules():
            if isinstance(m, PreTrainedModel):
                m.config._attn_implementation = attn
    return model


# -- a batch of the model's shapes --------------------------------------------------------------------
#: a ROLISP answer of typical length (DRAMA's captions: risk object, intention, suggestion)
EXAMPLE_ANSWER = (
    "There is a pedestrian crossing the road in front of the ego car. The ego car may move straight "
    "ahead. Please slow down."
)


def example_batch(
    model,
    batch_size: int = 1,
    hr_size: int | None = 1000,
    num_hr_frames: int = 1,
    answer: str = EXAMPLE_ANSWER,
    device: str | torch.device = "meta",
    dtype: torch.dtype = torch.float32,
    video_size: int | None = None,
    num_frames: int | None = None,
) -> dict:
    """A training batch for ``model`` (a built ``HiLMD``): ``num_frames`` random frames of
    ``video_size``² (default: the model's own), ``num_hr_frames`` HR frames of ``hr_size``², the
    prompt and ``answer`` through its own text processor (so the LLM reads exactly the tokens
    training gives it), one box per sample."""
    b = batch_size
    text = model.text_processor([answer] * b, [[0.4, 0.4, 0.6, 0.7]] * b)
    size = video_size or model.vision.image_size
    frames = num_frames or model.vision.input_frames
    g = torch.Generator().manual_seed(0)
    batch = {
        "video": torch.rand(b, frames, 3, size, size, generator=g),
        "box": torch.tensor([[0.4, 0.4, 0.6, 0.7]] * b),
        "has_box": torch.ones(b, dtype=torch.bool),
        "id": [f"example-{i}" for i in range(b)],
        "image_id": [f"example-{i}" for i in range(b)],
        "prompt": [model.text_processor.prompt] * b,      # the batch contract's list (InstructBLIP reads it)
        **text,
    }
    if model.spatial_encoder is not None:
        batch["hr"] = torch.rand(b, num_hr_frames, 3, hr_size, hr_size, generator=g)
    out = {}
    for k, v in batch.items():
        if isinstance(v, torch.Tensor):
            v = v.to(device=device, dtype=dtype if v.is_floating_point() else v.dtype)
        out[k] = v
    return out


@contextlib.contextmanager
def meta_forward():
    """A forward pass on meta tensors through transformers' mask preparation: its shortcuts that
    look at the padding mask's values (``padding_mask.all()``, to skip building a mask) are told
    "no" for a meta mask, so the mask is built -- the shapes and FLOPs of the general case."""
    from transformers import masking_utils as mu

    saved = {}
    for name in ("_ignore_causal_mask_sdpa", "_ignore_bidirectional_mask_sdpa"):
        fn = getattr(mu, name, None)
        if fn is None:
            continue

        def guarded(padding_mask, *args, _fn=fn, **kwargs):
            if isinstance(padding_mask, torch.Tensor) and padding_mask.is_meta:
                return False
            return _fn(padding_mask, *args, **kwargs)

        saved[name] = fn
        setattr(mu, name, guarded)
    try:
        yield
    finally:
        for name, fn in saved.items():
            setattr(mu, name, fn)
