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


def test_gradient_checkpointing_gives_the_same_outputs_and_gradients():
    from hilmd.model.p_adapter import PAdapter

    def build(ckpt: bool):
        torch.manual_seed(1)
        vit = _vit()
        pa = {1: PAdapter(16, 8, 2)}
        with torch.no_grad():
            pa[1].alpha.fill_(0.5)
        return TemporalStream(vit, "clip", num_frames=5, st_adapter=True, st_adapter_dim=4, p_adapters=pa,
                              gradient_checkpointing=ckpt)

    x, spatial = torch.rand(2, 5, 3, 32, 32), torch.randn(2, 6, 8)
    grads = []
    for ckpt in (False, True):
        m = build(ckpt)
        # make the ST-Adapters non-trivial so that gradients flow through the frozen blocks
        with torch.no_grad():
            for a in m.st_adapters.values():
                a.conv.weight.normal_(0, 0.1)
        out = m(x, spatial)
        out.pow(2).mean().backward()
        grads.append((out.detach(), {n: p.grad.clone() for n, p in m.named_parameters() if p.grad is not None}))
    (o0, g0), (o1, g1) = grads
    torch.testing.assert_close(o0, o1)
    assert g0.keys() == g1.keys() and len(g0) > 0
    for k in g0:
        torch.testing.assert_close(g0[k], g1[k], rtol=1e-4, atol=1e-6)
