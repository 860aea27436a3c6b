"""ST-Adapter (paper Eq. 1): spatio-temporal reasoning inside a frozen image ViT.

    ST-Adapter(V') = V' + f(DWConv3D(V' W_down)) W_up

``V'`` is a block's input reshaped to ``L x H_v x W_v x D_v`` (L frames of an H_v x W_v patch
grid). The form follows the official ST-Adapter code (Pan et al., NeurIPS 2022) as fixed in
DESIGN §5: Linear C->r, a depth-wise Conv3d with kernel (3, 1, 1) over time, Linear r->C, *no*
activation (``f`` is the identity), and the conv weight and every bias initialised to zero, so the
adapter's output starts at exactly zero and the adapted ViT starts as the pre-trained one.

It acts on patch tokens only (the CLS token passes through) and is applied on the residual stream
*before* a block's first LayerNorm, i.e. ``x <- x + adapter(x)`` and then the block.
"""

from __future__ import annotations

import torch
from torch import nn


class STAdapter(nn.Module):
    def __init__(self, dim: int, bottleneck: int, kernel_t: int = 3):
        super().__init__()
        if kernel_t % 2 != 1:
            raise ValueError(f"kernel_t must be odd so that time keeps its length, got {kernel_t}")
        self.down = nn.Linear(dim, bottleneck)
        self.conv = nn.Conv3d(
            bottleneck, bottleneck, kernel_size=(kernel_t, 1, 1), padding=(kernel_t // 2, 0, 0),
            groups=bottleneck,
        )
        self.up = nn.Linear(bottleneck, dim)
        nn.init.zeros_(self.conv.weight)
        nn.init.zeros_(self.conv.bias)
        nn.init.zeros_(self.down.bias)
        nn.init.zeros_(self.up.bias)

    def forward(self, x: torch.Tensor, num_frames: int, has_cls: bool = True) -> torch.Tensor:
        """x: (B*L) x N x C tokens of L consecutive frames per clip; returns the same shape."""
        bl, n, c = x.shape
        if bl % num_frames:
            raise ValueError(f"{bl} frames in the batch is not a multiple of num_frames={num_frames}")
        b, t = bl // num_frames, num_frames
        start = 1 if has_cls else 0
        patches = x[:, start:]
        hw = n - start
        side = int(round(hw**0.5))
        if side * side != hw:
            raise ValueError(f"ST-Adapter needs a square patch grid, got {hw} patch tokens")
        h = self.down(patches)                                            # BL x HW x r
        r = h.shape[-1]
        h = h.view(b, t, side, side, r).permute(0, 4, 1, 2, 3)           # B x r x L x H x W
        h = self.conv(h)
        h = h.permute(0, 2, 3, 4, 1).reshape(bl, hw, r)                  # BL x HW x r
        patches = patches + self.up(h)
        if start:
            return torch.cat([x[:, :start], patches], dim=1)
        return patches
