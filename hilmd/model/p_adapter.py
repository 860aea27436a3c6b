"""P-Adapter (paper Eq. 2): inject the HRS encoder's multi-scale tokens I into the ViT stream.

    V^{k+1} = V^k + alpha * Cross-Attn(LN(V^k), LN(I))

The queries are all tokens of every frame of the temporal stream (CLS included); keys and values
are the spatial tokens I of the clip's HR frame(s), shared by the clip's L frames. ``alpha`` is a
learnable scalar initialised to 0, so at initialisation the pre-trained ViT is unchanged
(LLaMA-Adapter's zero gating). ``gated=False`` is Table alpha's "w/o alpha": the cross-attention
output is added ungated (no alpha parameter is created).
"""

from __future__ import annotations

import torch
from torch import nn


class PAdapter(nn.Module):
    def __init__(self, dim: int, spatial_dim: int, num_heads: int = 8, gated: bool = True):
        super().__init__()
        if dim % num_heads:
            raise ValueError(f"P-Adapter: dim {dim} is not divisible by num_heads {num_heads}")
        self.norm_v = nn.LayerNorm(dim)
        self.norm_i = nn.LayerNorm(spatial_dim)
        self.attn = nn.MultiheadAttention(dim, num_heads, kdim=spatial_dim, vdim=spatial_dim, batch_first=True)
        self.alpha = nn.Parameter(torch.zeros(())) if gated else None

    def forward(self, v: torch.Tensor, spatial: torch.Tensor) -> torch.Tensor:
        """v: (B*L) x N x C frame tokens; spatial: B x N_sp x D_s tokens I. Returns v's shape."""
        bl, _, c = v.shape
        b, _, d = spatial.shape
        if bl % b:
            raise ValueError(f"P-Adapter: {bl} frames do not split into {b} clips")
        assert d == self.norm_i.normalized_shape[0], (d, self.norm_i.normalized_shape)
        assert c == self.norm_v.normalized_shape[0], (c, self.norm_v.normalized_shape)
        # Every query attends to its own clip's keys independently, so the L frames of a clip can
        # share one attention call: queries B x (L*N) x C against B x N_sp keys. This is the same
        # result as repeating I for each frame, with the K/V projections computed once per clip.
        n = v.shape[1]
        kv = self.norm_i(spatial)                                           # B x N_sp x D_s
        q = self.norm_v(v).reshape(b, (bl // b) * n, c)                     # B x (L*N) x C
        out, _ = self.attn(q, kv, kv, need_weights=False)
        out = out.reshape(bl, n, c)
        if self.alpha is None:
            return v + out
        return v + self.alpha * out


def p_adapter_blocks(num_blocks: int, num_adapters: int) -> list[int]:
    """Place N adapters uniformly over the ViT's blocks, the last block always among them.

    12 blocks: N=1 -> [11], N=2 -> [5, 11], N=3 -> [3, 7, 11], N=4 -> [2, 5, 8, 11].
    """
    if not 0 <= num_adapters <= num_blocks:
        raise ValueError(f"num_p_adapters must be in [0, {num_blocks}], got {num_adapters}")
    return [round((j + 1) * num_blocks / num_adapters) - 1 for j in range(num_adapters)]
