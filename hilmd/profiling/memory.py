"""Training memory per device of a model on the meta device: weights, gradients and optimizer
states by dtype, and the bytes autograd saves for backward in one training forward pass
(``MEMORY_METHOD`` states the method). ``python -m hilmd.profile`` (``resolution``) and the sweep
preflight (``hilmd.sweeps.check``) both estimate with ``memory_estimate``."""

from __future__ import annotations

from collections.abc import Callable

import torch

from hilmd.runinfo import parameter_split

GIB = 2**30

MEMORY_METHOD = (
    "weights: frozen parameters in bf16 (2 B); trainable parameters in fp32 (4 B) with fp32 "
    "gradients (4 B) and AdamW's two fp32 moments (8 B), i.e. 16 B per trainable parameter "
    "(bf16-mixed training); activations: the bytes of every tensor autograd saves for backward "
    "during one bf16 training forward pass of HiLMD (saved_tensors_hooks on meta tensors, deduplicated by storage, "
    "parameters excluded), with eager attention (probabilities materialised, as in the 2023 "
    "MiniGPT-4 / LAVIS code the paper builds on). Not included: CUDA context and allocator "
    "overhead (about 0.5-1 GB), transient buffers of the backward pass."
)


def saved_activation_bytes(fn: Callable[[], object], exclude: list[torch.Tensor]) -> int:
    """Bytes of the distinct storages autograd saves for backward while ``fn`` runs."""
    excluded = {id(p.untyped_storage()) for p in exclude}
    storages: dict[int, torch.UntypedStorage] = {}

    def pack(t: torch.Tensor):
        s = t.untyped_storage()
        if id(s) not in excluded:
            storages.setdefault(id(s), s)
        return t

    with torch.autograd.graph.saved_tensors_hooks(pack, lambda t: t):
        fn()
    return sum(s.nbytes() for s in storages.values())


def memory_estimate(model, batch) -> dict[str, float]:
    """Training memory per device of ``model`` (on meta) on ``batch`` (meta tensors), ``MEMORY_METHOD``.
    The model is cast to bf16 in place."""
    trainable, frozen = parameter_split(model)
    model = model.to(torch.bfloat16).train()
    if getattr(model, "detector", None) is not None:
        model.detector.float()  # HiLMD runs its detector in fp32 (it casts H and the keys to float)
    x = {
        k: v.to(torch.bfloat16) if isinstance(v, torch.Tensor) and v.is_floating_point() else v
        for k, v in batch.items()
    }
    from hilmd.profiling.meta import meta_forward

    with meta_forward():
        act = saved_activation_bytes(lambda: model(x), list(model.parameters()))
    weights = frozen * 2 + trainable * 4
    states = trainable * (4 + 8)
    return {
        "weights_gb": weights / GIB,
        "grads_optimizer_gb": states / GIB,
        "activations_gb": act / GIB,
        "train_memory_gb": (weights + states + act) / GIB,
    }
