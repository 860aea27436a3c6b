"""LLaVA-1.5 as a base (``LlavaForConditionalGeneration``, e.g. the ``llava-1.5-7b-hf`` folder), as shipped.

One ``from_pretrained(folder)`` (``llm.kind: llava``, ``llm.pretrained``) gives the three parts:

* ``vision.kind: llava`` -- its CLIP tower read as ``LlavaModel.get_image_features`` reads it: the
  hidden state after block ``vision_feature_layer`` (the release: -2, the second-to-last block's
  output, before any final LayerNorm) with ``vision_feature_select_strategy`` "default" dropping CLS,
  so a 336² frame gives 24 x 24 = 576 tokens. The blocks after the feature layer never reach the
  features, so adapters may sit only on the blocks before it (``LlavaVisionTower.encoder.layers``
  lists exactly those). LLaVA has no temporal path: ST-Adapters over the frames, as in HiLM-D.
* ``projection.type: llava_mlp`` -- its ``multi_modal_projector`` (Linear, GELU, Linear) on every
  visual token; it trains (LLaVA-1.5 fine-tunes it) unless ``projection.frozen: true``.
* ``llm.kind: llava`` -- its Llama (``model.language_model`` with ``lm_head``) as a causal LM, and
  the folder's tokenizer, whose ``<image>`` token must be the config's ``image_token_index``.

With ``llm.pretrained``, ``llm.config`` (if set) is what the row expects of the folder's config,
checked key by key (the rows of sweeps/modern-bases.yaml name ``model_type`` and the feature
selection). Random (smoke): ``llm.config`` is the release's config as a dict (``text_config``,
``vision_config``, optional top-level keys); ``text_config.vocab_size`` defaults to the tokenizer's
size and ``image_token_index`` to its ``<image>`` id. The chat template: ``prompt.template: llava15``
(``hilmd.text.CHAT_TEMPLATES``).
"""

from __future__ import annotations

from types import SimpleNamespace

import torch
from torch import nn
from transformers.modeling_outputs import BaseModelOutput

from ..llm import LANGUAGE_MODELS, LanguageModel, build_tokenizer
from ..paths import local_path
from ..projection import PROJECTIONS, ProjectionInputs
from ..vision import VISION_TOWERS, VisionTower
from .release import BASES, BaseSpec, Release, require_release

BASE = "llava"
IMAGE_TOKEN = "<image>"


class LlavaVisionTower(nn.Module):
    """LLaVA's vision tower with its feature selection: ``forward(pixel_values).last_hidden_state`` is
    ``hidden_states[vision_feature_layer]``, CLS dropped unless the strategy is "full"."""

    def __init__(self, tower: nn.Module, feature_layer: int, select_strategy: str):
        super().__init__()
        if not isinstance(feature_layer, int):
            raise ValueError(f"llava: vision_feature_layer {feature_layer!r}: only one layer (an int) is supported")
        if select_strategy not in ("default", "full"):
            raise ValueError(f"llava: vision_feature_select_strategy must be default | full, got {select_strategy!r}")
        self.tower = tower
        n = len(tower.encoder.layers)
        index = feature_layer if feature_layer >= 0 else n + 1 + feature_layer   # into hidden_states (n + 1)
        if not 1 <= index <= n:
            raise ValueError(f"llava: vision_feature_layer {feature_layer} outside the tower's {n} blocks")
        self.feature_layer = feature_layer
        self.num_blocks = index            # hidden_states[index] is block index - 1's output
        self.keeps_cls = select_strategy == "full"

    @property
    def config(self):
        return self.tower.config

    @property
    def encoder(self):
        """The blocks that reach the features (the adapters' places)."""
        return SimpleNamespace(layers=self.tower.encoder.layers[: self.num_blocks])

    def forward(self, pixel_values: torch.Tensor, interpolate_pos_encoding: bool = False) -> BaseModelOutput:
        out = self.tower(pixel_values=pixel_values, output_hidden_states=True,
                         interpolate_pos_encoding=interpolate_pos_encoding)
        h = out.hidden_states[self.feature_layer]
        return BaseModelOutput(last_hidden_state=h if self.keeps_cls else h[:, 1:])


def _vision_from_release(release: Release | None) -> nn.Module:
    return require_release(release, BASE, "vision.kind").take("vision", BASE, "vision.kind llava")


VISION_TOWERS.register(BASE, VisionTower(None, final_norm_on_tokens=False, from_release=_vision_from_release))


class LlavaProjection(nn.Module):
    """The release's ``multi_modal_projector`` on every visual token (of every frame)."""

    instruction_aware = False

    def __init__(self, projector: nn.Module, num_tokens: int, frozen: bool):
        super().__init__()
        self.mlp = projector
        self.num_tokens = num_tokens
        self.frozen = frozen

    def trainable(self, name: str) -> bool:
        return not self.frozen

    def frozen_modules(self) -> list[nn.Module]:
        return [self.mlp] if self.frozen else []

    def forward(self, v: torch.Tensor, prompts=None) -> torch.Tensor:
        return self.mlp(v)


@PROJECTIONS.register("llava_mlp")
def _llava_mlp(x: ProjectionInputs) -> nn.Module:
    s = x.settings
    for key in ("pretrained", "proj_pretrained"):
        if getattr(x, key):
            raise ValueError(f"projection.type llava_mlp takes the release's multi_modal_projector: "
                             f"projection.{key} must be null, got {getattr(x, key)!r}")
    if s.instruction_aware:
        raise ValueError("projection.type llava_mlp does not read the prompt: instruction_aware must be false")
    mlp = require_release(x.release, BASE, "projection.type").take("projection", BASE, "projection.type llava_mlp")
    if mlp.linear_1.in_features != x.vision_dim or mlp.linear_2.out_features != x.llm_dim:
        raise ValueError(f"llava_mlp: the projector maps {mlp.linear_1.in_features} -> {mlp.linear_2.out_features}, "
                         f"the tower gives {x.vision_dim} and the LLM takes {x.llm_dim}")
    return LlavaProjection(mlp, x.num_frames * x.tokens_per_frame, bool(s.frozen))


def _causal_lm(model: nn.Module) -> nn.Module:
    """The release's Llama and ``lm_head`` as a transformers causal LM (the same modules, no copy)."""
    from transformers import AutoModelForCausalLM

    with torch.device("meta"):
        causal = AutoModelForCausalLM.from_config(model.config.text_config)
    causal.model = model.model.language_model
    causal.lm_head = model.lm_head
    return causal


EXPECTED_ONLY = ("vision_feature_layer", "vision_feature_select_strategy")


def expect_config(folder: str, saved: dict, expected: dict, where: str = "llm.config") -> None:
    """With a folder, ``llm.config`` is what the row expects of the folder's config (e.g.
    ``{model_type: llava, vision_feature_layer: -2}``): every key it names must have that value."""
    for key, want in expected.items():
        have = saved.get(key, "<missing>")
        if isinstance(want, dict) and isinstance(have, dict):
            expect_config(folder, have, want, f"{where}.{key}")
        elif have != want:
            raise ValueError(f"{folder}: config.json has {key} = {have!r}, {where} expects {want!r} "
                             "(another release than the row's?)")


def load_release(s) -> tuple[nn.Module, object, str]:
    """-> (LlavaForConditionalGeneration, tokenizer, source) from ``llm.pretrained`` or ``llm.config``."""
    from transformers import LlavaConfig, LlavaForConditionalGeneration

    folder = local_path(s.pretrained)
    dtype = getattr(torch, s.dtype) if s.dtype else None
    if folder:
        expect_config(folder, LlavaConfig.from_pretrained(folder).to_dict(), s.config or {})
        tokenizer = build_tokenizer(local_path(s.tokenizer) or folder)
        model = LlavaForConditionalGeneration.from_pretrained(folder, dtype=dtype)
        source = folder
    elif s.config and set(s.config) - {"model_type", *EXPECTED_ONLY}:
        tokenizer = build_tokenizer(local_path(s.tokenizer))
        if IMAGE_TOKEN not in tokenizer.get_vocab():
            tokenizer.add_special_tokens({"additional_special_tokens": [IMAGE_TOKEN]},
                                         replace_extra_special_tokens=False)
        cfg = dict(s.config)
        if "text_config" not in cfg or "vision_config" not in cfg:
            raise ValueError("llm.kind llava: llm.config is the release's config as a dict, with text_config and "
                             f"vision_config (got keys {sorted(cfg)})")
        if cfg.pop("model_type", BASE) != BASE:
            raise ValueError(f"llm.kind llava: llm.config names model_type {s.config['model_type']!r}")
        text = {"model_type": "llama", "vocab_size": len(tokenizer), **cfg.pop("text_config")}
        vision = {"model_type": "clip_vision_model", **cfg.pop("vision_config")}
        cfg.setdefault("image_token_index", tokenizer.convert_tokens_to_ids(IMAGE_TOKEN))
        model = LlavaForConditionalGeneration(LlavaConfig(text_config=text, vision_config=vision, **cfg))
        if dtype is not None:
            model = model.to(dtype)
        source = "random config"
    else:
        raise ValueError("llm.kind llava: neither llm.pretrained (the release folder, e.g. llava-1.5-7b-hf) nor "
                         "llm.config (the release's config as a dict) is set")
    if type(model.model.vision_tower).__name__ != "CLIPVisionModel":
        raise ValueError(f"{source}: llava expects a CLIPVisionModel tower, got {type(model.model.vision_tower).__name__}")
    vocab = tokenizer.get_vocab()
    want = model.config.image_token_index
    if IMAGE_TOKEN in vocab and vocab[IMAGE_TOKEN] != want:
        raise ValueError(f"{source}: the tokenizer's {IMAGE_TOKEN} is id {vocab[IMAGE_TOKEN]}, the config's "
                         f"image_token_index is {want}")
    if IMAGE_TOKEN not in vocab and len(tokenizer) != want:
        raise ValueError(f"{source}: the tokenizer has no {IMAGE_TOKEN} and would add it as id {len(tokenizer)}, "
                         f"the config's image_token_index is {want}")
    return model, tokenizer, source


@LANGUAGE_MODELS.register(BASE)
def _llava_lm(s) -> LanguageModel:
    model, tokenizer, source = load_release(s)
    cfg = model.config
    lm = LanguageModel(_causal_lm(model), tokenizer, s.training, s.lora_r, s.lora_alpha, s.lora_dropout,
                       s.lora_target_modules)
    # llm.dtype is the LLM's: the tower and the projector run in float32, as the other bases' ViTs and
    # projections do (the adapters beside them are float32; a trained projector is updated in float32)
    tower = LlavaVisionTower(model.model.vision_tower.float(), cfg.vision_feature_layer,
                             cfg.vision_feature_select_strategy)
    lm.release = Release(BASE, source, cfg, {"vision": tower, "projection": model.model.multi_modal_projector.float()})
    lm.release_config = cfg
    return lm


# the base as a whole (hilmd.model.bases.BASES): its parts, and a random release at the smoke sizes
_SMOKE_TEXT = {"model_type": "llama", "hidden_size": 32, "intermediate_size": 64, "num_hidden_layers": 2,
               "num_attention_heads": 2, "num_key_value_heads": 2, "max_position_embeddings": 512}
_SMOKE_VISION = {"model_type": "clip_vision_model", "hidden_size": 32, "intermediate_size": 64,
                 "num_hidden_layers": 4, "num_attention_heads": 2, "image_size": 32, "patch_size": 8}
BASES.register(BASE, BaseSpec(
    parts={"llm": {"kind": BASE}, "vision": {"kind": BASE}, "projection": {"type": "llava_mlp"},
           "prompt": {"template": "llava15"}},
    smoke={"llm": {"pretrained": None, "config": {"text_config": _SMOKE_TEXT, "vision_config": _SMOKE_VISION}},
           "vision": {"pretrained": None, "pool_tokens": 4}}))
