"""hilmd.model.optim: AdamW's groups (two learning rates, no decay on vectors) and the schedule built
from torch's LinearLR + transformers' cosine-with-min-lr, step by step equal to the closed form the
model used before (warmup (s+1)/W, cosine from 1 to min_lr_ratio over the T - W steps after it,
the floor past T)."""

from __future__ import annotations

import math

import pytest
import torch

from hilmd.model.optim import build_scheduler, configure, param_groups
from hilmd.model.settings import OptimSettings


def closed_form(o: OptimSettings, total: int):
    warm, floor, cosine = o.warmup_steps, o.min_lr_ratio, o.scheduler == "cosine"

    def factor(step: int) -> float:
        if warm and step < warm:
            return (step + 1) / warm
        if not cosine:
            return 1.0
        t = min(max(step - warm, 0) / max(total - warm, 1), 1.0)
        return floor + (1 - floor) * 0.5 * (1 + math.cos(math.pi * t))

    return factor


SCHEDULES = [dict(), dict(warmup_steps=3), dict(warmup_steps=1), dict(warmup_steps=3, min_lr_ratio=0.1),
             dict(min_lr_ratio=0.25), dict(scheduler="constant", warmup_steps=4), dict(warmup_steps=12),
             dict(warmup_steps=20)]


@pytest.mark.parametrize("kw", SCHEDULES, ids=[str(k) for k in SCHEDULES])
def test_schedule_equals_the_closed_form_step_by_step(kw):
    o, total, bases = OptimSettings(**kw), 10, (1e-3, 4e-3)
    opt = torch.optim.AdamW([{"params": [torch.nn.Parameter(torch.zeros(2))], "lr": lr} for lr in bases])
    sched = build_scheduler(opt, o, total)
    want = closed_form(o, total)
    for step in range(25):        # past T: the floor holds (transformers' cosine alone would rise)
        for group, base in zip(opt.param_groups, bases):
            assert group["lr"] == pytest.approx(base * want(step), rel=1e-12, abs=1e-18), step
        opt.step()
        sched.step()


def test_constant_without_warmup_has_no_scheduler_and_bad_settings_are_named():
    opt = torch.optim.AdamW([torch.nn.Parameter(torch.zeros(1))])
    assert build_scheduler(opt, OptimSettings(scheduler="constant"), 10) is None
    with pytest.raises(ValueError, match="optim.scheduler must be cosine | constant, got 'linear'"):
        build_scheduler(opt, OptimSettings(scheduler="linear"), 10)
    with pytest.raises(ValueError, match="min_lr_ratio"):
        build_scheduler(opt, OptimSettings(min_lr_ratio=1.5), 10)


def test_groups_two_learning_rates_and_no_decay_on_vectors():
    w, b, s = (torch.nn.Parameter(torch.zeros(*shape)) for shape in ((3, 2), (3,), (4, 4)))
    o = OptimSettings(lr_mllm=1e-4, lr_spatial=4e-4, weight_decay=0.05)
    groups = param_groups({"mllm": [("w", w), ("b", b)], "spatial": [("s", s)]}, o)
    got = {g["name"]: (g["lr"], g["weight_decay"], [id(p) for p in g["params"]]) for g in groups}
    assert got == {"mllm": (1e-4, 0.05, [id(w)]), "mllm_no_decay": (1e-4, 0.0, [id(b)]),
                   "spatial": (4e-4, 0.05, [id(s)])}
    with pytest.raises(ValueError, match="nothing to train"):
        param_groups({"mllm": [], "spatial": []}, o)
    asked = []
    out = configure({"mllm": [("w", w)]}, OptimSettings(max_steps=None), lambda: asked.append(1) or 7)
    assert asked == [1] and out["lr_scheduler"]["interval"] == "step"
    out = configure({"mllm": [("w", w)]}, OptimSettings(scheduler="constant"), lambda: 1 / 0)
    assert set(out) == {"optimizer"}


def test_hilmd_configures_through_the_module():
    from model_helpers import tiny_model

    model = tiny_model(optim={"max_steps": 10, "warmup_steps": 2})
    out = model.configure_optimizers()
    names = {g["name"] for g in out["optimizer"].param_groups}
    assert {"mllm", "spatial"} <= names
    n_trainable = sum(p.numel() for p in model.parameters() if p.requires_grad)
    assert sum(p.numel() for g in out["optimizer"].param_groups for p in g["params"]) == n_trainable
