"""Eq. 2's clip-shared attention equals the per-frame formulation (each frame attends to its clip's I)."""

from __future__ import annotations

import torch

from hilmd.model.p_adapter import PAdapter


def test_shared_keys_equal_per_frame_attention():
    torch.manual_seed(0)
    pa = PAdapter(dim=16, spatial_dim=8, num_heads=2).eval()
    with torch.no_grad():
        pa.alpha.fill_(0.7)
    b, frames, n, n_sp = 3, 5, 7, 11
    v, spatial = torch.randn(b * frames, n, 16), torch.randn(b, n_sp, 8)
    with torch.no_grad():
        out = pa(v, spatial)
        kv = pa.norm_i(spatial).repeat_interleave(frames, dim=0)  # the naive form: I repeated per frame
        ref, _ = pa.attn(pa.norm_v(v), kv, kv, need_weights=False)
        ref = v + pa.alpha * ref
    torch.testing.assert_close(out, ref, rtol=1e-5, atol=1e-6)
    # frames of different clips never see each other's I
    spatial2 = spatial.clone()
    spatial2[1] = torch.randn(n_sp, 8)  # (a constant shift would vanish in the LayerNorm)
    with torch.no_grad():
        out2 = pa(v, spatial2)
    assert torch.equal(out2[:frames], out[:frames]) and torch.equal(out2[2 * frames :], out[2 * frames :])
    assert not torch.allclose(out2[frames : 2 * frames], out[frames : 2 * frames])
