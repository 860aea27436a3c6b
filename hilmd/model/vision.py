"""Temporal reasoning stream (paper §3.1): a frozen CLIP-ViT with ST-Adapters and P-Adapters.

The ViT is a transformers ``CLIPVisionModel`` (``kind: clip``) or BLIP-2's EVA-CLIP vision model
``Blip2VisionModel`` (``kind: blip2``, MiniGPT-4's ViT-g/14), random from a config or
``from_pretrained(local_path)``. We do not copy its code: the adapters are attached to its encoder
layers with forward hooks, and the adapters themselves live in ``ModuleDict``s of this module (so
their parameter names, counts and checkpoints are clean and the ViT's own weights stay untouched):

* ST-Adapter (Eq. 1, ``st_adapter.py``): a forward *pre*-hook on block k rewrites the block's input
  ``x <- x + ST(x)``, i.e. on the residual stream before the block's first LayerNorm.
* P-Adapter (Eq. 2, ``p_adapter.py``): a forward hook on block k rewrites the block's output
  ``V^{k+1} <- V^{k+1} + alpha CrossAttn(LN(V^{k+1}), LN(I))`` with the spatial tokens I.

Video input B x L x 3 x S x S becomes B*L images; with ``st_adapter: false`` (image-only
baselines, "w/o ST") only the last frame is used, unless ``video: true`` keeps every frame without
adapters (Video-LLaMA, whose frames meet only in its video Q-Former). The output is V^K for every frame, optionally
pooled to ``pool_tokens`` tokens per frame (adaptive average pooling of the patch grid; ``null``
keeps CLS + all patches), flattened over frames: B x (L' * tokens_per_frame) x C.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import torch
import torch.nn.functional as F
import torch.utils.checkpoint
from torch import nn

from .p_adapter import PAdapter
from .registry import ConfigReader, Registry, hf_config
from .st_adapter import STAdapter

CLIP_MEAN = (0.48145466, 0.4578275, 0.40821073)
CLIP_STD = (0.26862954, 0.26130258, 0.27577711)


def _encoder_layers(vit: nn.Module) -> nn.ModuleList:
    return vit.encoder.layers


def _hidden_size(vit: nn.Module) -> int:
    return vit.config.hidden_size


@dataclass(frozen=True)
class VisionTower:
    """A ViT the temporal stream can carry (``vision.kind``).

    ``build(config, pretrained)``: a random tower of ``vision.config`` kwargs or ``from_pretrained``
    of a local directory. ``final_norm_on_tokens``: whether its ``last_hidden_state`` still needs the
    tower's ``post_layernorm`` (CLIP applies it to CLS only; BLIP-2's vision model, i.e. BLIP-2 /
    MiniGPT-4's ``ln_vision``, to every token). The hook points: ``blocks(vit)``, the transformer
    blocks the ST- / P-Adapters hook (in order); ``hidden_size(vit)``, their width C. The tower also
    has ``config.image_size`` / ``config.patch_size`` and takes ``pixel_values`` (and
    ``interpolate_pos_encoding``). ``config``: what reads ``vision.config`` (the preflight's check).

    ``from_release``: the tower is a part of a one-folder base (``hilmd.model.bases``) and is taken
    from the release its LLM kind read (``build`` is then None). Such a tower may hand over its
    tokens without CLS (attribute ``keeps_cls = False``) and list in ``blocks`` only the blocks that
    reach its features (LLaVA's feature layer -2). ``stream``: a tower that is no batch of frames
    through its blocks (Qwen2.5-VL's packed, windowed video tower) brings its own stream, built with
    TemporalStream's arguments (None: TemporalStream)."""

    build: Callable[[dict | None, str | None], nn.Module] | None
    final_norm_on_tokens: bool = False
    config: ConfigReader | None = None
    blocks: Callable[[nn.Module], nn.ModuleList] = _encoder_layers
    hidden_size: Callable[[nn.Module], int] = _hidden_size
    from_release: Callable[[object], nn.Module] | None = None
    stream: Callable[..., nn.Module] | None = None


VISION_TOWERS: Registry[VisionTower] = Registry("vision.kind", VisionTower)


def _clip(config: dict | None, pretrained: str | None) -> nn.Module:
    from transformers import CLIPVisionConfig, CLIPVisionModel

    if pretrained:
        return CLIPVisionModel.from_pretrained(pretrained)
    return CLIPVisionModel(CLIPVisionConfig(**(config or {})))


def _blip2(config: dict | None, pretrained: str | None) -> nn.Module:
    from transformers import Blip2VisionConfig, Blip2VisionModel

    if pretrained:
        return Blip2VisionModel.from_pretrained(pretrained)
    return Blip2VisionModel(Blip2VisionConfig(**(config or {})))


VISION_TOWERS.register("clip", VisionTower(_clip, final_norm_on_tokens=True, config=hf_config("CLIPVisionConfig")))
VISION_TOWERS.register("blip2", VisionTower(   # EVA-CLIP ViT-g/14
    _blip2, final_norm_on_tokens=False, config=hf_config("Blip2VisionConfig")))


def build_vit(kind: str, config: dict | None = None, pretrained: str | None = None, release=None) -> nn.Module:
    """The tower ``vision.kind`` names; ``release``: the one-folder base the LLM kind read (or None)."""
    entry = VISION_TOWERS.get(kind)
    if entry.from_release is not None:
        if pretrained:   # (vision.config is not read: a scale overlay's tower size does not apply)
            raise ValueError(f"vision.kind {kind}: the tower comes from the release folder the LLM kind reads "
                             f"(llm.pretrained); vision.pretrained must be null, got {pretrained!r}")
        return entry.from_release(release)
    return entry.build(config, pretrained)


def _checkpointed(forward):
    def run(*args, **kwargs):
        if torch.is_grad_enabled():
            return torch.utils.checkpoint.checkpoint(forward, *args, use_reentrant=False, **kwargs)
        return forward(*args, **kwargs)

    return run


class TemporalStream(nn.Module):
    def __init__(
        self,
        vit: nn.Module,
        kind: str,
        num_frames: int,
        st_adapter: bool = True,
        st_adapter_blocks: list[int] | None = None,
        st_adapter_dim: int = 384,
        st_kernel_t: int = 3,
        p_adapters: dict[int, PAdapter] | None = None,
        pool_tokens: int | None = None,
        input_size: int | None = None,
        gradient_checkpointing: bool = False,
        video: bool | None = None,
    ):
        super().__init__()
        self.vit = vit
        self.kind = kind
        tower = VISION_TOWERS.get(kind)
        self.final_norm = tower.final_norm_on_tokens
        self.has_cls = getattr(vit, "keeps_cls", True)   # LLaVA's tower drops CLS itself
        cfg = vit.config
        self.dim = tower.hidden_size(vit)
        # input_size: the frame size the ViT runs at; another size than the tower's own interpolates
        # its position embeddings (the baseline fed a higher-resolution video, Fig. compare).
        self.image_size = int(input_size or cfg.image_size)
        self.interpolate = self.image_size != cfg.image_size
        self.grid = self.image_size // cfg.patch_size
        layers = tower.blocks(vit)
        n_blocks = len(layers)
        # video: every frame through the tower; null follows st_adapter (no ST-Adapters: the last frame,
        # the image-only baselines); true without ST-Adapters is Video-LLaMA (frames apart in the ViT).
        self.video = bool(st_adapter) if video is None else bool(video)
        if st_adapter and not self.video:
            raise ValueError("vision.video: false (the last frame only) leaves ST-Adapters nothing to mix over time")
        self.num_frames = num_frames if self.video else 1
        self.input_frames = num_frames
        self.st_adapters = None
        if st_adapter:
            blocks = list(range(n_blocks)) if st_adapter_blocks is None else list(st_adapter_blocks)
            bad = [b for b in blocks if not 0 <= b < n_blocks]
            if bad:
                raise ValueError(f"st_adapter_blocks {bad} outside the ViT's {n_blocks} blocks")
            self.st_adapters = nn.ModuleDict(
                {str(b): STAdapter(self.dim, st_adapter_dim, st_kernel_t) for b in sorted(set(blocks))}
            )
        self.p_adapters = None
        if p_adapters:
            bad = [b for b in p_adapters if not 0 <= b < n_blocks]
            if bad:
                raise ValueError(f"P-Adapter blocks {bad} outside the ViT's {n_blocks} blocks")
            self.p_adapters = nn.ModuleDict({str(b): m for b, m in sorted(p_adapters.items())})
        if pool_tokens is not None:
            side = int(round(pool_tokens**0.5))
            if side * side != pool_tokens or side > self.grid:
                raise ValueError(f"pool_tokens must be a square <= {self.grid ** 2}, got {pool_tokens}")
        self.pool_tokens = pool_tokens
        self.tokens_per_frame = pool_tokens if pool_tokens is not None else self.grid**2 + int(self.has_cls)
        self.num_tokens = self.num_frames * self.tokens_per_frame
        self.register_buffer("mean", torch.tensor(CLIP_MEAN).view(1, 3, 1, 1), persistent=False)
        self.register_buffer("std", torch.tensor(CLIP_STD).view(1, 3, 1, 1), persistent=False)
        self._spatial: torch.Tensor | None = None
        if gradient_checkpointing:
            # Recompute each frozen ViT block in the backward pass instead of storing its activations.
            # The blocks' forward is wrapped; the adapters run in the module hooks, outside the
            # checkpoint, so they keep their activations and see I as usual. (transformers' own
            # switch acts only in training mode, and the frozen ViT stays in eval mode.)
            for layer in layers:
                layer.forward = _checkpointed(layer.forward)
        for b in range(n_blocks):
            if self.st_adapters is not None and str(b) in self.st_adapters:
                layers[b].register_forward_pre_hook(self._st_hook(str(b)), with_kwargs=True)
            if self.p_adapters is not None and str(b) in self.p_adapters:
                layers[b].register_forward_hook(self._p_hook(str(b)))

    # -- hooks: the adapters act on the HF layers' inputs / outputs -------------------------------
    def _st_hook(self, key: str):
        def hook(module, args, kwargs):
            if args:
                x = self.st_adapters[key](args[0], self.num_frames)
                return (x, *args[1:]), kwargs
            kwargs = dict(kwargs)
            kwargs["hidden_states"] = self.st_adapters[key](kwargs["hidden_states"], self.num_frames)
            return args, kwargs

        return hook

    def _p_hook(self, key: str):
        def hook(module, args, output):
            if self._spatial is None:
                raise RuntimeError("P-Adapters are built but no spatial tokens I were given")
            if isinstance(output, tuple):
                return (self.p_adapters[key](output[0], self._spatial), *output[1:])
            return self.p_adapters[key](output, self._spatial)

        return hook

    # -- forward ----------------------------------------------------------------------------------
    def forward(self, video: torch.Tensor, spatial: torch.Tensor | None = None) -> torch.Tensor:
        """video: B x L x 3 x S x S in [0, 1]; spatial: B x N_sp x D_s or None -> B x N_v x C."""
        if video.ndim != 5 or video.shape[2] != 3:
            raise ValueError(f"video must be B x L x 3 x S x S, got {tuple(video.shape)}")
        b, n_frames = video.shape[:2]
        if n_frames != self.input_frames:
            raise ValueError(f"the model is built for {self.input_frames} frames, the batch has {n_frames}")
        if tuple(video.shape[-2:]) != (self.image_size, self.image_size):
            raise ValueError(f"the ViT takes {self.image_size}^2 frames, the batch has {tuple(video.shape[-2:])}")
        if self.p_adapters is not None and spatial is None:
            raise ValueError("P-Adapters need the spatial tokens I")
        frames = video if self.video else video[:, -1:]   # image only ("w/o ST"): the last frame
        x = (frames.flatten(0, 1) - self.mean) / self.std
        self._spatial = spatial
        try:
            kw = {"interpolate_pos_encoding": True} if self.interpolate else {}
            out = self.vit(pixel_values=x, **kw).last_hidden_state            # BL x (1 + G^2) x C
        finally:
            self._spatial = None
        if self.final_norm:   # CLIPVisionModel applies its final LayerNorm to CLS only
            out = self.vit.post_layernorm(out)
        if self.pool_tokens is not None:
            g = self.grid
            side = int(round(self.pool_tokens**0.5))
            grid = (out[:, 1:] if self.has_cls else out).transpose(1, 2).reshape(out.shape[0], self.dim, g, g)
            out = F.adaptive_avg_pool2d(grid, side).flatten(2).transpose(1, 2)
        assert out.shape[1] == self.tokens_per_frame, (out.shape, self.tokens_per_frame)
        return out.reshape(b, self.num_tokens, self.dim)
