"""Projection of visual tokens into the LLM's embedding space: Z_v = project(V^K) (paper §3.3).

Built by ``PROJECTIONS`` (``projection.type``); each kind says which of its weights train
(``trainable``) and which frozen submodules stay in eval mode (``frozen_modules``):

* ``linear`` -- MiniGPT-4-style single linear layer over every visual token.
* ``qformer`` -- BLIP-2's Q-Former (transformers ``Blip2QFormerModel``) + linear: ``num_query_tokens``
  learned queries cross-attend all tokens of all frames (a learned frame embedding is added so that
  the Q-Former can tell frames apart), and a linear layer maps them to the LLM width. MiniGPT-4:
  the pretrained Q-Former *and its query tokens* are frozen, the linear layer (``llama_proj``)
  trains. With ``instruction_aware`` (InstructBLIP) the Q-Former is an
  ``InstructBlipQFormerModel``: the instruction, tokenized by the Q-Former's own tokenizer and
  embedded by its own BERT embeddings, joins the queries in its self-attention.
* ``video_qformer`` -- Video-LLaMA: the image Q-Former (frozen, with its query tokens) on every
  frame apart, a learned frame position embedding, then a video Q-Former (2 layers,
  cross-attention in every layer) whose own query tokens read all frames' queries, then
  ``llama_proj``.

``projection.pretrained`` is the Q-Former folder (the Q-Former types only); ``proj_pretrained`` an
aligned linear map to the LLM given apart (stage 0's ``projection/`` for ``linear``; over a folder's
own for the Q-Former types). A pretrained Q-Former folder (``python -m hilmd.checkpoints convert``) holds the transformers
model (``config.json``, ``model.safetensors``) and ``hilmd_projection.safetensors`` beside it: the
``query_tokens`` a ``Blip2QFormerModel`` folder cannot hold, and, where the release has one, the
linear map to its LLM (``proj.weight``, ``proj.bias``: MiniGPT-4's ``llama_proj``, BLIP-2's
``language_projection``). The Video-LLaMA folder adds ``frame_position_embedding``.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Protocol

import torch
from torch import nn

from .registry import ConfigReader, Registry, hf_config

EXTRA_FILE = "hilmd_projection.safetensors"


class Projection(Protocol):
    """What ``HiLMD`` may call on a projection."""

    num_tokens: int            # N_v, the visual tokens it hands the LLM per sample
    instruction_aware: bool    # it reads the prompt text (``prompts`` in forward)

    def __call__(self, v: torch.Tensor, prompts: Sequence[str] | None = None) -> torch.Tensor: ...

    def trainable(self, name: str) -> bool: ...           # a parameter name inside the projection

    def frozen_modules(self) -> list[nn.Module]: ...      # kept in eval mode in training


@dataclass
class ProjectionInputs:
    """What a projection factory is given (paths already resolved)."""

    settings: object           # ProjectionSettings
    vision_dim: int            # C, the ViT width
    num_frames: int            # frames the temporal stream hands over (1: image only)
    tokens_per_frame: int
    llm_dim: int
    pretrained: str | None
    video_pretrained: str | None
    proj_pretrained: str | None = None
    instruct_pretrained: str | None = None
    release: object | None = None   # a one-folder base's parts (hilmd.model.bases.Release): llava_mlp's projector


@dataclass(frozen=True)
class ProjectionSpec:
    """One ``projection.type``: ``build(ProjectionInputs)`` -> a ``Projection``. ``config``: what reads
    ``projection.config`` (the preflight's unknown-key check; None: the type reads no config).
    ``reads``: the path settings of ``ProjectionSettings`` it reads; ``HiLMD`` resolves those (and
    ``instruct_pretrained`` when ``instruction_aware``) and hands it None for the others, so an unset
    ``$VAR`` in a path the type never reads is no error."""

    build: Callable[[ProjectionInputs], nn.Module]
    config: ConfigReader | None = None
    reads: tuple[str, ...] = ("pretrained", "proj_pretrained")

    def __call__(self, *args, **kwargs):
        """The entry called as the bare factory it was before it was a spec (``REG.get(name)(...)``)."""
        return self.build(*args, **kwargs)


PROJECTIONS: Registry[ProjectionSpec] = Registry("projection.type", ProjectionSpec)


def load_extra(folder: str | Path, required: Sequence[str], optional: Sequence[str] = ()) -> dict[str, torch.Tensor]:
    """The tensors of ``<folder>/hilmd_projection.safetensors`` that a Q-Former folder carries."""
    from safetensors.torch import load_file

    file = Path(folder) / EXTRA_FILE
    if not file.is_file():
        raise FileNotFoundError(
            f"{file}: missing. A transformers Q-Former folder holds no query tokens; write the folder with "
            "`python -m hilmd.checkpoints convert --base ...` (docs/checkpoints.md)")
    state = load_file(str(file))
    missing = [k for k in required if k not in state]
    if missing:
        raise KeyError(f"{file}: no tensor {', '.join(missing)} (holds {sorted(state)})")
    unknown = sorted(set(state) - set(required) - set(optional))
    if unknown:
        raise KeyError(f"{file}: unexpected tensors {unknown} (expected {list(required) + list(optional)})")
    return state


def _copy(param: torch.Tensor, value: torch.Tensor, file: str, key: str) -> None:
    if tuple(value.shape) != tuple(param.shape):
        raise ValueError(f"{file}: {key} has shape {tuple(value.shape)}, this model needs {tuple(param.shape)}")
    with torch.no_grad():
        param.copy_(value.to(param.dtype))


def load_linear(layer: nn.Linear, path: str | Path) -> None:
    """``projection.proj_pretrained`` -> ``layer``: an aligned linear map to the LLM.

    ``path``: a folder with ``model.safetensors`` (keys ``weight``, ``bias``; stage 0 writes it) or
    a ``.safetensors`` / ``.pth`` file; a MiniGPT-4 checkpoint (``{"model": {"llama_proj.weight": ...}}``)
    works as it is.
    """
    path = Path(path)
    file = path / "model.safetensors" if path.is_dir() else path
    if not file.is_file():
        raise FileNotFoundError(f"projection.proj_pretrained: no {file}")
    if file.suffix == ".safetensors":
        from safetensors.torch import load_file

        state = load_file(str(file))
    else:
        state = torch.load(file, map_location="cpu", weights_only=True)
        state = state.get("model", state)
    for prefix in ("", "llama_proj.", "proj."):
        if f"{prefix}weight" in state and f"{prefix}bias" in state:
            w, b = state[f"{prefix}weight"], state[f"{prefix}bias"]
            break
    else:
        raise KeyError(f"{file}: no weight/bias (or llama_proj.weight/bias) among {sorted(state)[:8]}")
    if tuple(w.shape) != tuple(layer.weight.shape):
        raise ValueError(f"{file}: projection weight {tuple(w.shape)} does not fit this model's "
                         f"{tuple(layer.weight.shape)} (input width -> LLM width)")
    with torch.no_grad():
        layer.weight.copy_(w)
        layer.bias.copy_(b)


# =============================================================================================
# linear (MiniGPT-4's llama_proj over every token)
# =============================================================================================
class LinearProjection(nn.Module):
    instruction_aware = False

    def __init__(self, vision_dim: int, llm_dim: int, num_tokens: int):
        super().__init__()
        self.proj = nn.Linear(vision_dim, llm_dim)
        self.num_tokens = num_tokens

    def load_pretrained(self, path: str | Path) -> None:
        """Start from an aligned projection (MiniGPT-4's ``llama_proj``; stage 0's ``projection/``);
        the layer keeps training (MiniGPT-4 fine-tunes its projection). See ``load_linear``."""
        load_linear(self.proj, path)

    def trainable(self, name: str) -> bool:
        return True

    def frozen_modules(self) -> list[nn.Module]:
        return []

    def forward(self, v: torch.Tensor, prompts: Sequence[str] | None = None) -> torch.Tensor:
        assert v.shape[1] == self.num_tokens, (v.shape, self.num_tokens)
        return self.proj(v)


def _linear(x: ProjectionInputs) -> nn.Module:
    if x.settings.instruction_aware:
        raise ValueError("projection.instruction_aware needs projection.type: qformer")
    if x.pretrained:
        raise ValueError("projection.type linear has no Q-Former to load: projection.pretrained must be null "
                         "(the linear layer's own weights are projection.proj_pretrained)")
    proj = LinearProjection(x.vision_dim, x.llm_dim, x.num_frames * x.tokens_per_frame)
    if x.proj_pretrained:
        proj.load_pretrained(x.proj_pretrained)
    return proj


PROJECTIONS.register("linear", ProjectionSpec(_linear))


# =============================================================================================
# Q-Former (BLIP-2, MiniGPT-4, InstructBLIP)
# =============================================================================================
class QFormerProjection(nn.Module):
    """``qformer``: a Q-Former reads all frames' tokens; its queries, mapped to the LLM, are Z_v.

    ``tokenizer`` (InstructBLIP only): the Q-Former's own tokenizer for the instruction.
    ``frozen``: the Q-Former and its query tokens stay as loaded (MiniGPT-4, Video-LLaMA's image
    Q-Former); the frame embedding and the linear map to the LLM train.
    """

    def __init__(self, qformer: nn.Module, vision_dim: int, llm_dim: int | None, num_query_tokens: int,
                 num_frames: int, instruction_aware: bool = False, tokenizer=None, frozen: bool = False,
                 max_instruction_tokens: int = 128):
        super().__init__()
        cfg = qformer.config
        if cfg.encoder_hidden_size != vision_dim:
            raise ValueError(f"Q-Former encoder_hidden_size {cfg.encoder_hidden_size} != ViT width {vision_dim}")
        if instruction_aware and (tokenizer is None or not hasattr(qformer, "embeddings")
                                  or not hasattr(qformer.embeddings, "word_embeddings")):
            raise ValueError("an instruction-aware Q-Former needs an InstructBlipQFormerModel and its tokenizer")
        self.qformer = qformer
        self.query_tokens = nn.Parameter(torch.randn(1, num_query_tokens, cfg.hidden_size) * 0.02)
        self.frame_embed = nn.Parameter(torch.zeros(num_frames, vision_dim)) if num_frames > 1 else None
        # llm_dim None: the queries go on to another module (Video-LLaMA's video Q-Former), not to the LLM
        self.proj = nn.Linear(cfg.hidden_size, llm_dim) if llm_dim is not None else nn.Identity()
        self.num_frames = num_frames
        self.num_tokens = num_query_tokens
        self.instruction_aware = bool(instruction_aware)
        self.tokenizer = tokenizer
        self.max_instruction_tokens = int(max_instruction_tokens)
        self.frozen = bool(frozen)

    def load_extra(self, folder: str | Path, load_proj: bool = True) -> None:
        """query_tokens (and the release's linear map to its LLM) from ``hilmd_projection.safetensors``."""
        file = str(Path(folder) / EXTRA_FILE)
        state = load_extra(folder, ["query_tokens"], ["proj.weight", "proj.bias"])
        _copy(self.query_tokens, state["query_tokens"], file, "query_tokens")
        if load_proj and "proj.weight" in state and isinstance(self.proj, nn.Linear):
            for key in ("weight", "bias"):
                try:
                    _copy(getattr(self.proj, key), state[f"proj.{key}"], file, f"proj.{key}")
                except ValueError as e:
                    raise ValueError(f"{e}: the release's projection belongs to another LLM width; set "
                                     "projection.load_proj: false to start it at random") from None

    def trainable(self, name: str) -> bool:
        if name.startswith("qformer.") or name == "query_tokens":
            return not self.frozen
        return True

    def frozen_modules(self) -> list[nn.Module]:
        return [self.qformer] if self.frozen else []

    def _instruction(self, prompts: Sequence[str] | None, device) -> tuple[torch.Tensor, torch.Tensor]:
        if prompts is None:
            raise ValueError("the instruction-aware Q-Former needs the batch's prompts")
        tok = self.tokenizer(list(prompts), padding="longest", truncation=True,
                             max_length=self.max_instruction_tokens, return_tensors="pt")
        return tok["input_ids"].to(device), tok["attention_mask"].to(device)

    def forward(self, v: torch.Tensor, prompts: Sequence[str] | None = None) -> torch.Tensor:
        """v: B x (L * n) x C visual tokens; prompts: the instruction texts (InstructBLIP) -> B x Q x D_t."""
        b, n, c = v.shape
        if self.frame_embed is not None:
            assert n % self.num_frames == 0, (n, self.num_frames)
            v = (v.view(b, self.num_frames, n // self.num_frames, c) + self.frame_embed[None, :, None]).view(b, n, c)
        queries = self.query_tokens.expand(b, -1, -1)
        if self.instruction_aware:
            ids, mask = self._instruction(prompts, v.device)
            ones = torch.ones(b, self.num_tokens, dtype=mask.dtype, device=v.device)
            out = self.qformer(input_ids=ids, attention_mask=torch.cat([ones, mask], dim=1), query_embeds=queries,
                               encoder_hidden_states=v).last_hidden_state
        else:
            out = self.qformer(query_embeds=queries, query_length=self.num_tokens,
                               encoder_hidden_states=v).last_hidden_state
        return self.proj(out[:, : self.num_tokens])


def build_qformer(vision_dim: int, config: dict | None = None, pretrained: str | None = None,
                  instruction_aware: bool = False, vocab_size: int | None = None):
    """A ``Blip2QFormerModel`` (or, instruction-aware, an ``InstructBlipQFormerModel``)."""
    if instruction_aware:
        from transformers import InstructBlipQFormerConfig as Config
        from transformers import InstructBlipQFormerModel as Model
    else:
        from transformers import Blip2QFormerConfig as Config
        from transformers import Blip2QFormerModel as Model
    if pretrained:
        return Model.from_pretrained(pretrained)
    kw = {"encoder_hidden_size": vision_dim} | dict(config or {})
    kw.pop("use_qformer_text_input", None)
    if instruction_aware and vocab_size is not None:
        kw.setdefault("vocab_size", vocab_size)
    return Model(Config(**kw))


def _qformer_tokenizer(pretrained: str | None):
    """InstructBLIP's Q-Former tokenizer: the converted folder's; random Q-Formers use the built-in one."""
    if pretrained:
        from transformers import AutoTokenizer

        return AutoTokenizer.from_pretrained(pretrained)
    from .tokenizer import builtin_tokenizer

    return builtin_tokenizer()


def _frozen(settings) -> bool:
    return settings.frozen if settings.frozen is not None else bool(settings.pretrained)


def _qformer(x: ProjectionInputs) -> nn.Module:
    s = x.settings
    # InstructBLIP's instruction-aware Q-Former is another release than BLIP-2's: its own folder
    folder = x.instruct_pretrained if s.instruction_aware else x.pretrained
    tokenizer = _qformer_tokenizer(folder) if s.instruction_aware else None
    qformer = build_qformer(x.vision_dim, s.config, folder, s.instruction_aware,
                            vocab_size=len(tokenizer) if tokenizer is not None else None)
    frozen = s.frozen if s.frozen is not None else bool(folder)
    proj = QFormerProjection(qformer, x.vision_dim, x.llm_dim, s.num_query_tokens, x.num_frames,
                             s.instruction_aware, tokenizer, frozen=frozen)
    if folder:
        proj.load_extra(folder, load_proj=s.load_proj)
    if x.proj_pretrained:                      # an aligned map given apart wins over the folder's
        load_linear(proj.proj, x.proj_pretrained)
    return proj


PROJECTIONS.register("qformer", ProjectionSpec(_qformer, hf_config("Blip2QFormerConfig")))


# =============================================================================================
# Video-LLaMA's video Q-Former
# =============================================================================================
class VideoQFormerProjection(nn.Module):
    """``video_qformer`` (Video-LLaMA): image Q-Former per frame -> + frame position -> video Q-Former."""

    instruction_aware = False

    def __init__(self, image_qformer: QFormerProjection, video_qformer: nn.Module, llm_dim: int,
                 num_video_query_tokens: int, num_frames: int, max_frames: int = 32):
        super().__init__()
        if image_qformer.frame_embed is not None:
            raise ValueError("the image Q-Former of video_qformer reads one frame at a time")
        width = image_qformer.qformer.config.hidden_size
        if video_qformer.config.encoder_hidden_size != width:
            raise ValueError(f"video Q-Former encoder_hidden_size {video_qformer.config.encoder_hidden_size} "
                             f"!= image Q-Former width {width}")
        if num_frames > max_frames:
            raise ValueError(f"{num_frames} frames, the frame position embedding has {max_frames}")
        self.image_qformer = image_qformer
        self.frame_position = nn.Embedding(max_frames, width)
        self.video_qformer = video_qformer
        vw = video_qformer.config.hidden_size
        self.video_query_tokens = nn.Parameter(torch.randn(1, num_video_query_tokens, vw) * 0.02)
        self.proj = nn.Linear(vw, llm_dim)
        self.num_frames = num_frames
        self.num_tokens = num_video_query_tokens

    def load_video(self, folder: str | Path) -> None:
        """The video Q-Former's query tokens, frame positions and ``llama_proj`` (Video-LLaMA's checkpoint)."""
        file = str(Path(folder) / EXTRA_FILE)
        state = load_extra(folder, ["query_tokens", "frame_position_embedding", "proj.weight", "proj.bias"])
        _copy(self.video_query_tokens, state["query_tokens"], file, "query_tokens")
        pos = state["frame_position_embedding"]
        if pos.ndim == 2 and pos.shape[1] == self.frame_position.embedding_dim and pos.shape[0] != self.frame_position.num_embeddings:
            if pos.shape[0] < self.num_frames:
                raise ValueError(f"{file}: frame_position_embedding has {pos.shape[0]} positions, the clip {self.num_frames} frames")
            self.frame_position = nn.Embedding(pos.shape[0], pos.shape[1])     # the release's table size (32)
        _copy(self.frame_position.weight, pos, file, "frame_position_embedding")
        _copy(self.proj.weight, state["proj.weight"], file, "proj.weight")
        _copy(self.proj.bias, state["proj.bias"], file, "proj.bias")

    def trainable(self, name: str) -> bool:
        if name.startswith("image_qformer."):
            return self.image_qformer.trainable(name[len("image_qformer."):])
        return True

    def frozen_modules(self) -> list[nn.Module]:
        return self.image_qformer.frozen_modules()

    def forward(self, v: torch.Tensor, prompts: Sequence[str] | None = None) -> torch.Tensor:
        b, n, c = v.shape
        t = self.num_frames
        assert n % t == 0, (n, t)
        frames = v.reshape(b * t, n // t, c)
        iq = self.image_qformer.qformer(
            query_embeds=self.image_qformer.query_tokens.expand(b * t, -1, -1),
            query_length=self.image_qformer.num_tokens, encoder_hidden_states=frames,
        ).last_hidden_state[:, : self.image_qformer.num_tokens]                  # BT x Q x D
        q = iq.reshape(b, t, iq.shape[1], iq.shape[2])
        q = q + self.frame_position(torch.arange(t, device=v.device))[None, :, None]
        q = q.reshape(b, t * iq.shape[1], iq.shape[2])
        out = self.video_qformer(query_embeds=self.video_query_tokens.expand(b, -1, -1), query_length=self.num_tokens,
                                 encoder_hidden_states=q).last_hidden_state[:, : self.num_tokens]
        return self.proj(out)


def _video_qformer(x: ProjectionInputs) -> nn.Module:
    s = x.settings
    if s.instruction_aware:
        raise ValueError("projection.instruction_aware needs projection.type: qformer")
    qformer = build_qformer(x.vision_dim, s.config, x.pretrained)
    image = QFormerProjection(qformer, x.vision_dim, None, s.num_query_tokens, 1, frozen=_frozen(s))
    if x.pretrained:
        image.load_extra(x.pretrained, load_proj=False)
    width = qformer.config.hidden_size
    video_cfg = {"num_hidden_layers": 2, "cross_attention_frequency": 1, "hidden_size": width} | dict(s.video_config or {})
    video_cfg["encoder_hidden_size"] = width
    video = build_qformer(width, video_cfg, x.video_pretrained)
    out = VideoQFormerProjection(image, video, x.llm_dim, s.num_video_query_tokens, x.num_frames)
    if x.video_pretrained:
        out.load_video(x.video_pretrained)
    if x.proj_pretrained:
        load_linear(out.proj, x.proj_pretrained)
    return out


PROJECTIONS.register("video_qformer", ProjectionSpec(
    _video_qformer, hf_config("Blip2QFormerConfig"), reads=("pretrained", "proj_pretrained", "video_pretrained")))
