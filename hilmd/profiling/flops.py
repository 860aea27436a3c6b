"""FLOP counting that also counts attention, on real, meta or fake tensors.

`torch.utils.flop_counter.FlopCounterMode` counts matmuls and convolutions, and the fused
attention kernels of CUDA (flash / efficient / cuDNN). On the CPU, however,
`F.scaled_dot_product_attention` (which transformers 5 uses by default: ``attn_implementation
="sdpa"``) dispatches to ``aten._scaled_dot_product_flash_attention_for_cpu``, which PyTorch's
counter does not know and silently counts as 0. Tracing a transformers 5 CLIP / BLIP-2 vision
layer and a Llama layer on the CPU shows exactly that op (and its ``_backward``) for attention;
under ``FakeTensorMode`` with CPU fake tensors the same op is dispatched. On the ``meta`` device
SDPA falls back to its math decomposition (``bmm`` + ``_safe_softmax``), which the stock counter
already counts. This module registers formulas for the CPU ops so that the three cases agree.

Convention
----------
``counting="flops"`` (default) reports FLOPs with 2 per multiply-add, the convention of PyTorch's
counter: a ``(M, K) @ (K, N)`` matmul is ``2·M·K·N``; attention is ``2·B·H·Lq·Lk·D`` for
``Q·Kᵀ`` plus ``2·B·H·Lq·Lk·Dv`` for ``A·V`` (softmax, scaling and masking are not counted, and a
causal mask is not discounted: the dense product is counted, as the ``bmm`` path computes it).
``counting="macs"`` reports multiply-accumulates, exactly half of that (every counted op is a
sum of products), which is what fvcore / thop / ptflops call "FLOPs".

Use::

    with count_flops(counting="macs") as fc:
        model(x)
    fc.total            # int
    fc.by_module()      # {"Global": n, "vision": n, "vision.encoder.layers.0": n, ...}
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from typing import Literal

import torch
from torch.utils.flop_counter import FlopCounterMode, sdpa_backward_flop_count, sdpa_flop_count

aten = torch.ops.aten

Counting = Literal["flops", "macs"]

__all__ = ["ATTENTION_FORMULAS", "FlopCount", "count_flops", "flops_of", "module_total", "Counting"]


def _sdpa_forward(query_shape, key_shape, value_shape, *args, out_shape=None, **kwargs) -> int:
    """2·B·H·Lq·Lk·D (Q·Kᵀ) + 2·B·H·Lq·Lk·Dv (A·V); grouped-query attention broadcasts K/V heads."""
    return sdpa_flop_count(tuple(query_shape), tuple(key_shape), tuple(value_shape))


def _sdpa_cpu_backward(grad_out_shape, query_shape, key_shape, value_shape, *args, out_shape=None, **kwargs):
    """``_scaled_dot_product_flash_attention_for_cpu_backward(grad_out, q, k, v, out, lse, ...)``."""
    return sdpa_backward_flop_count(
        tuple(grad_out_shape), tuple(query_shape), tuple(key_shape), tuple(value_shape)
    )


def _sdpa_math(query_shape, key_shape, value_shape, *args, out_shape=None, **kwargs) -> int:
    return sdpa_flop_count(tuple(query_shape), tuple(key_shape), tuple(value_shape))


def _build_formulas() -> dict:
    formulas = {}
    for name, fn in [
        ("_scaled_dot_product_flash_attention_for_cpu", _sdpa_forward),
        ("_scaled_dot_product_flash_attention_for_cpu_backward", _sdpa_cpu_backward),
        # Registered so that, should a build route SDPA through them without decomposing, they
        # are counted rather than skipped (both are otherwise decomposed into bmm, and counted).
        ("_scaled_dot_product_attention_math", _sdpa_math),
        ("_scaled_dot_product_fused_attention_overrideable", _sdpa_forward),
    ]:
        packet = getattr(aten, name, None)
        if packet is not None:
            formulas[packet] = fn
    return formulas


#: extra entries for ``FlopCounterMode(custom_mapping=...)``
ATTENTION_FORMULAS = _build_formulas()


@dataclass
class FlopCount:
    """Result of a :func:`count_flops` block; filled in when the block exits."""

    counting: Counting = "flops"
    raw: dict[str, dict] = field(default_factory=dict)  # module -> {op packet: FLOPs (2 per MAC)}

    @property
    def divisor(self) -> int:
        return 2 if self.counting == "macs" else 1

    @property
    def total(self) -> int:
        return sum(self.raw.get("Global", {}).values()) // self.divisor

    def by_module(self) -> dict[str, int]:
        return {k: sum(v.values()) // self.divisor for k, v in self.raw.items()}

    def by_op(self, module: str = "Global") -> dict[str, int]:
        return {str(k): v // self.divisor for k, v in self.raw.get(module, {}).items()}

    def of(self, prefix: str) -> int:
        """Total under module path ``prefix`` (as FlopCounterMode names it: the root module's class
        name first when the model was called as a module)."""
        return sum(self.raw.get(prefix, {}).values()) // self.divisor


#: the module types a hook-based counter (thop, ptflops: ``nn.Linear`` / ``nn.Conv`` hooks) sees
WEIGHT_MODULES = (torch.nn.Linear, torch.nn.Conv1d, torch.nn.Conv2d, torch.nn.Conv3d)


def module_total(fc: FlopCount, model: torch.nn.Module, keep=None) -> int:
    """What a hook-based counter reports: the FLOPs (or MACs) run *inside* the ``forward`` of the
    model's ``nn.Linear`` / ``nn.Conv`` modules, nothing else -- no attention matmuls, and no
    projection computed functionally with a module's weight (``F.linear(x, self.qkv.weight)``,
    ``nn.MultiheadAttention``'s in- and out-projections). ``keep(name, module)`` drops modules
    more (e.g. a Linear the original code calls functionally). ``model`` is the module that was
    called inside the :func:`count_flops` block."""
    root = type(model).__name__
    mods = fc.by_module()
    total = 0
    for name, mod in model.named_modules():
        if name and isinstance(mod, WEIGHT_MODULES) and (keep is None or keep(name, mod)):
            total += mods.get(f"{root}.{name}", 0)
    return total


@contextmanager
def count_flops(counting: Counting = "flops") -> Iterator[FlopCount]:
    """Count the FLOPs (or MACs) of everything run inside the block, attention included."""
    if counting not in ("flops", "macs"):
        raise ValueError(f"counting must be 'flops' or 'macs', got {counting!r}")
    result = FlopCount(counting=counting)
    mode = FlopCounterMode(display=False, custom_mapping=ATTENTION_FORMULAS)
    with mode:
        yield result
    result.raw = {k: dict(v) for k, v in mode.flop_counts.items()}


def flops_of(fn, *args, counting: Counting = "flops", **kwargs) -> int:
    """FLOPs (or MACs) of ``fn(*args, **kwargs)``."""
    with count_flops(counting) as fc:
        fn(*args, **kwargs)
    return fc.total
