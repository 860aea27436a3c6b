"""Profiling at real model sizes without weights: the model on the meta device (``meta``), FLOPs /
multiply-adds by module (``flops``), training memory per device (``memory``), and compute and memory
against resolution (``resolution``, ``python -m hilmd.profile``)."""
