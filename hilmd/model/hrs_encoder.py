"""High-resolution spatial (HRS) encoder: multi-scale tokens I = [I_1, I_2, I_3] (paper §3.2).

The paper's encoder is a ResNet-style CNN: a 7x7 stride-2 stem (+ 3x3 max-pool), then four
residual stages 64 -> 128 -> 256 -> 512 whose first block has a stride-2 3x3 convolution that
doubles the channels and halves the map. Stages 2, 3, 4 give I_1, I_2, I_3 at 1/8, 1/16, 1/32 of
the HR frame. Each scale is projected to a common width ``dim`` by a 1x1 convolution, a learned
scale embedding is added (so that tokens of different scales stay distinguishable once
concatenated), and the maps are flattened: I_i is B x (H_i W_i) x dim, I is their concatenation.

Backbones share one small interface (timm's ``features_only`` in spirit): ``forward(x)`` returns
the feature maps at strides ``(8, 16, 32)`` and ``channels`` names their widths.

* ``HRSResNet`` — the paper's CNN (ours, random init; BatchNorm).
* ``HFResNetBackbone`` — transformers ``ResNetModel`` (ResNet-50/101 of Table HRES), stages 2-4.
* ``HFViTBackbone`` — transformers ``ViTModel`` (ViT-B/L of Table HRES). A plain ViT has one
  grid at stride 16 (its patch size p); we feed three scales ViTDet-style by resampling that
  grid: bilinear x(p/8) upsampling for stride 8, the grid itself for stride p=16, average pooling
  for stride 32. The ViT therefore brings no extra detail at 1/8 -- which is the point of the
  comparison (no vision-specific prior).
* ``PatchEmbedBackbone`` — "w/o HRES" (Table eachmodule): the HR frame still enters, but only as
  linear patch embeddings (one strided conv per scale, kernel = stride), with no convolutional
  hierarchy or inductive bias beyond the patching.

``num_scales`` k in 1..3 keeps the k finest scales (Table multiscale: I_1; I_1, I_2; all three).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import torch
import torch.nn.functional as F
from torch import nn

from .registry import ConfigReader, Registry, config_keys, hf_config

STRIDES = (8, 16, 32)
IMAGENET_MEAN = (0.485, 0.456, 0.406)
IMAGENET_STD = (0.229, 0.224, 0.225)


class BasicBlock(nn.Module):
    def __init__(self, cin: int, cout: int, stride: int):
        super().__init__()
        self.conv1 = nn.Conv2d(cin, cout, 3, stride, 1, bias=False)
        self.bn1 = nn.BatchNorm2d(cout)
        self.conv2 = nn.Conv2d(cout, cout, 3, 1, 1, bias=False)
        self.bn2 = nn.BatchNorm2d(cout)
        self.shortcut = None
        if stride != 1 or cin != cout:
            self.shortcut = nn.Sequential(nn.Conv2d(cin, cout, 1, stride, bias=False), nn.BatchNorm2d(cout))

    def forward(self, x):
        y = F.relu(self.bn1(self.conv1(x)))
        y = self.bn2(self.conv2(y))
        return F.relu(y + (x if self.shortcut is None else self.shortcut(x)))


class HRSResNet(nn.Module):
    """The paper's CNN: 7x7 stem, four residual stages (64, 128, 256, 512), outputs at 1/8..1/32."""

    def __init__(self, widths: tuple[int, ...] = (64, 128, 256, 512), depths: tuple[int, ...] = (2, 2, 2, 2)):
        super().__init__()
        if len(widths) != 4 or len(depths) != 4:
            raise ValueError(f"HRSResNet needs four stages, got widths={widths} depths={depths}")
        self.stem = nn.Sequential(
            nn.Conv2d(3, widths[0], 7, 2, 3, bias=False), nn.BatchNorm2d(widths[0]), nn.ReLU(inplace=True),
            nn.MaxPool2d(3, 2, 1),
        )
        stages, cin = [], widths[0]
        for i, (w, d) in enumerate(zip(widths, depths)):
            blocks = [BasicBlock(cin, w, 1 if i == 0 else 2)] + [BasicBlock(w, w, 1) for _ in range(d - 1)]
            stages.append(nn.Sequential(*blocks))
            cin = w
        self.stages = nn.ModuleList(stages)
        self.channels = tuple(widths[1:])

    def forward(self, x: torch.Tensor) -> list[torch.Tensor]:
        x = self.stem(x)                     # 1/4
        feats = []
        for i, stage in enumerate(self.stages):
            x = stage(x)                     # 1/4, 1/8, 1/16, 1/32
            if i >= 1:
                feats.append(x)
        return feats


class HFResNetBackbone(nn.Module):
    """transformers ``ResNetModel``; its stages 2, 3, 4 are the maps at 1/8, 1/16, 1/32."""

    def __init__(self, model):
        super().__init__()
        self.model = model
        self.channels = tuple(model.config.hidden_sizes[1:])

    def forward(self, x):
        hidden = self.model(pixel_values=x, output_hidden_states=True).hidden_states
        return list(hidden[-3:])


class HFViTBackbone(nn.Module):
    """transformers ``ViTModel``: one stride-p grid resampled to strides 8, 16, 32 (ViTDet-like)."""

    def __init__(self, model):
        super().__init__()
        self.model = model
        self.patch = model.config.patch_size
        self.channels = (model.config.hidden_size,) * 3

    def forward(self, x):
        h, w = x.shape[-2:]
        tokens = self.model(pixel_values=x, interpolate_pos_encoding=True).last_hidden_state[:, 1:]
        gh, gw = h // self.patch, w // self.patch
        assert tokens.shape[1] == gh * gw, (tokens.shape, gh, gw)
        grid = tokens.transpose(1, 2).reshape(x.shape[0], -1, gh, gw)
        return [_resample(grid, (max(h // s, 1), max(w // s, 1))) for s in STRIDES]


class PatchEmbedBackbone(nn.Module):
    """"w/o HRES": linear patch embeddings of the HR frame at strides 8, 16, 32, no CNN hierarchy."""

    def __init__(self, dim: int = 64):
        super().__init__()
        self.embeds = nn.ModuleList(nn.Conv2d(3, dim, s, s) for s in STRIDES)
        self.channels = (dim,) * 3

    def forward(self, x):
        return [e(x) for e in self.embeds]


def _resample(x: torch.Tensor, size: tuple[int, int]) -> torch.Tensor:
    if tuple(x.shape[-2:]) == size:
        return x
    if size[0] > x.shape[-2]:
        return F.interpolate(x, size=size, mode="bilinear", align_corners=False)
    return F.adaptive_avg_pool2d(x, size)


class HRSEncoder(nn.Module):
    """Backbone + per-scale 1x1 projection + scale embedding -> list of I_i (B x N_i x dim)."""

    def __init__(self, backbone: nn.Module, num_scales: int = 3, dim: int = 256,
                 mean=IMAGENET_MEAN, std=IMAGENET_STD):
        super().__init__()
        if not 1 <= num_scales <= 3:
            raise ValueError(f"num_scales must be 1, 2 or 3, got {num_scales}")
        self.backbone = backbone
        self.num_scales = num_scales
        self.dim = dim
        self.proj = nn.ModuleList(nn.Conv2d(c, dim, 1) for c in backbone.channels[:num_scales])
        self.scale_embed = nn.Parameter(torch.zeros(num_scales, dim))
        nn.init.normal_(self.scale_embed, std=0.02)
        self.register_buffer("mean", torch.tensor(mean).view(1, 3, 1, 1), persistent=False)
        self.register_buffer("std", torch.tensor(std).view(1, 3, 1, 1), persistent=False)
        self.grid_shapes: list[tuple[int, int]] = []   # (H_i, W_i) of each scale in the last forward

    def token_positions(self, device=None) -> list[torch.Tensor]:
        """Centres (x, y) in [0, 1] of the tokens of each scale of the last forward, N_i x 2."""
        if not self.grid_shapes:
            raise RuntimeError("token_positions() is known after a forward pass")
        return [grid_centres(h, w, device) for h, w in self.grid_shapes]

    def forward(self, hr: torch.Tensor) -> list[torch.Tensor]:
        """hr: B x K x 3 x H x W in [0, 1]. K HR frames are encoded and averaged per scale."""
        if hr.ndim != 5 or hr.shape[2] != 3:
            raise ValueError(f"hr must be B x K x 3 x H x W, got {tuple(hr.shape)}")
        b, k = hr.shape[:2]
        x = (hr.flatten(0, 1) - self.mean) / self.std
        feats = self.backbone(x)[: self.num_scales]
        scales = []
        self.grid_shapes = [tuple(f.shape[-2:]) for f in feats]
        for i, (f, proj) in enumerate(zip(feats, self.proj)):
            t = proj(f)
            pos = sincos_position(t.shape[-2], t.shape[-1], self.dim, t.device, t.dtype)  # dim x H_i x W_i
            t = (t + pos).flatten(2).transpose(1, 2)                       # BK x N_i x dim
            t = t.view(b, k, t.shape[1], self.dim).mean(dim=1)            # average the K HR frames
            scales.append(t + self.scale_embed[i])
        return scales


def _centres(n: int, device=None) -> torch.Tensor:
    """The centres of n equal cells of [0, 1]."""
    return (torch.arange(n, device=device, dtype=torch.float32) + 0.5) / n


def grid_centres(h: int, w: int, device=None) -> torch.Tensor:
    """(x, y) of the cell centres of an h x w grid in [0, 1], row-major (the flattening order), hw x 2."""
    ys, xs = _centres(h, device), _centres(w, device)
    return torch.stack([xs[None, :].expand(h, w), ys[:, None].expand(h, w)], dim=-1).reshape(h * w, 2)


def sincos_position(h: int, w: int, dim: int, device=None, dtype=None) -> torch.Tensor:
    """Fixed 2-D sine-cosine position code (dim x h x w) of each cell's centre in [0, 1]^2.

    The paper flattens the maps into tokens I; flattening drops where a token was, and both
    consumers of I -- the P-Adapters' and the detector's cross-attention -- are permutation-
    invariant over their keys. Without a position code the detector could only pool *what* is in
    the frame, never *where* (measured: boxes collapse to the mean box). As in DETR, the code is
    added to the keys' features; normalised coordinates make it the same at every resolution.
    """
    if dim % 4:
        raise ValueError(f"the position code needs dim divisible by 4, got {dim}")
    n = dim // 4
    freq = torch.exp(torch.arange(n, device=device, dtype=torch.float32) * (-math.log(1000.0) / max(n - 1, 1)))
    ys, xs = _centres(h, device), _centres(w, device)
    ay = 2 * math.pi * ys[:, None] * freq[None] * 4                       # h x n
    ax = 2 * math.pi * xs[:, None] * freq[None] * 4                       # w x n
    code = torch.cat([
        ay.sin()[:, None, :].expand(h, w, n), ay.cos()[:, None, :].expand(h, w, n),
        ax.sin()[None, :, :].expand(h, w, n), ax.cos()[None, :, :].expand(h, w, n),
    ], dim=-1)                                                             # h x w x dim
    return code.permute(2, 0, 1).to(dtype)


@dataclass(frozen=True)
class BackboneSpec:
    """One ``spatial.encoder`` (Table HRES): ``build(config, pretrained)`` -> a multi-scale backbone.

    ``build`` gets ``spatial.config`` (a dict, ``{}`` when unset) and ``spatial.pretrained`` (a local
    directory for ``from_pretrained``, or None). The module it returns has ``channels`` (the width
    of each map) and ``forward(x) -> [maps]`` at ``strides`` of the input, finest first.
    ``config``: what reads ``spatial.config`` (the preflight refuses a key it does not define);
    ``pretrained``: whether it takes weights (``build_backbone`` refuses a path otherwise)."""

    build: Callable[[dict, str | None], nn.Module]
    config: ConfigReader | None = None
    pretrained: bool = True
    strides: tuple[int, ...] = STRIDES

    def __call__(self, *args, **kwargs):
        """The entry called as the bare factory it was before it was a spec (``REG.get(name)(...)``)."""
        return self.build(*args, **kwargs)


BACKBONES: Registry[BackboneSpec] = Registry("spatial.encoder", BackboneSpec)


def _hrs_resnet(config: dict, pretrained: str | None) -> nn.Module:
    return HRSResNet(tuple(config.get("widths", (64, 128, 256, 512))), tuple(config.get("depths", (2, 2, 2, 2))))


def _hf_resnet(depths: list[int]) -> Callable[[dict, str | None], nn.Module]:
    def build(config: dict, pretrained: str | None) -> nn.Module:
        from transformers import ResNetConfig, ResNetModel

        if pretrained:
            return HFResNetBackbone(ResNetModel.from_pretrained(pretrained))
        kw = {"depths": depths, "layer_type": "bottleneck", "hidden_sizes": [256, 512, 1024, 2048]} | config
        return HFResNetBackbone(ResNetModel(ResNetConfig(**kw)))

    return build


def _hf_vit(size: dict) -> Callable[[dict, str | None], nn.Module]:
    def build(config: dict, pretrained: str | None) -> nn.Module:
        from transformers import ViTConfig, ViTModel

        if pretrained:
            return HFViTBackbone(ViTModel.from_pretrained(pretrained, add_pooling_layer=False))
        kw = size | {"patch_size": 16, "image_size": 224} | config
        return HFViTBackbone(ViTModel(ViTConfig(**kw), add_pooling_layer=False))

    return build


def _patch_embed(config: dict, pretrained: str | None) -> nn.Module:   # "w/o HRES"
    return PatchEmbedBackbone(int(config.get("dim", 64)))


BACKBONES.register("hrs_resnet", BackboneSpec(   # the paper's CNN, trained from scratch
    _hrs_resnet, config_keys("HRSResNet", ("widths", "depths")), pretrained=False))
BACKBONES.register("resnet50", BackboneSpec(_hf_resnet([3, 4, 6, 3]), hf_config("ResNetConfig")))
BACKBONES.register("resnet101", BackboneSpec(_hf_resnet([3, 4, 23, 3]), hf_config("ResNetConfig")))
BACKBONES.register("vit_b", BackboneSpec(_hf_vit(
    {"hidden_size": 768, "num_hidden_layers": 12, "num_attention_heads": 12, "intermediate_size": 3072}),
    hf_config("ViTConfig")))
BACKBONES.register("vit_l", BackboneSpec(_hf_vit(
    {"hidden_size": 1024, "num_hidden_layers": 24, "num_attention_heads": 16, "intermediate_size": 4096}),
    hf_config("ViTConfig")))
BACKBONES.register("none", BackboneSpec(   # "w/o HRES": linear patch embeddings
    _patch_embed, config_keys("PatchEmbedBackbone", ("dim",)), pretrained=False))


def build_backbone(encoder: str, config: dict | None = None, pretrained: str | None = None) -> nn.Module:
    """``spatial.encoder`` -> a multi-scale backbone (``BACKBONES``)."""
    spec = BACKBONES.get(encoder)
    if pretrained and not spec.pretrained:
        raise ValueError(f"spatial.encoder {encoder} is trained from scratch; it has no pretrained weights "
                         f"(spatial.pretrained must be null; encoders that take weights: "
                         f"{BACKBONES.listing(lambda e: e.pretrained)})")
    return spec.build(dict(config or {}), pretrained)
