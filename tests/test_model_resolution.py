"""The baseline of Fig. compare: the ViT fed frames larger than its own size (interpolated positions)."""

from __future__ import annotations

import torch
from transformers import CLIPVisionConfig, CLIPVisionModel

from hilmd.model.vision import TemporalStream


def _vit():
    torch.manual_seed(0)
    cfg = CLIPVisionConfig(hidden_size=16, intermediate_size=32, num_hidden_layers=2, num_attention_heads=2,
                           image_size=32, patch_size=8)
    return CLIPVisionModel(cfg).eval()


def test_native_size_is_unchanged_and_larger_frames_give_more_tokens():
    native = TemporalStream(_vit(), "clip", num_frames=5, st_adapter=True, st_adapter_dim=4)
    big = TemporalStream(_vit(), "clip", num_frames=5, st_adapter=True, st_adapter_dim=4, input_size=64)
    assert native.num_tokens == 5 * (4 * 4 + 1)
    assert big.num_tokens == 5 * (8 * 8 + 1)  # a 2x larger frame: 4x the patches
    with torch.no_grad():
        out = big(torch.rand(2, 5, 3, 64, 64))
        assert out.shape == (2, big.num_tokens, 16)
        assert torch.isfinite(out).all()
        # at its own size, input_size = image_size is the plain tower (no interpolation)
        same = TemporalStream(_vit(), "clip", num_frames=5, st_adapter=True, st_adapter_dim=4, input_size=32)
        x = torch.rand(1, 5, 3, 32, 32)
        assert torch.equal(same(x), native(x))
