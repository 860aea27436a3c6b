"""A tiny cell's training step against the machine's own peak: time and multiply-adds per part.

    python -m diagnostics.step_profile                       # the tiny cell (HiLM-D w/o ST, batch 8), 5 steps
    python -m diagnostics.step_profile --scale smoke         # the smoke model: seconds (the test)
        [--steps 5] [--video] [--json results/step_profile.json]

The model is ``hilmd.model.HiLMD`` of ``configs/hilmd.yaml`` + ``configs/data/drama.yaml`` +
``configs/scale/<scale>.yaml`` with random weights (``hilmd.profiling.meta.build_meta`` on the CPU:
the stage-0 parts' shapes without their files), trained fp32 on a batch of the scale's size
(``example_batch``: the scale's frames and HR frame, a ROLISP answer) with the AdamW of HiLMD's two
learning rates -- the arithmetic of one step of a sweep cell, without the data loader. ``--video``:
the video row (``sweeps/rows/trends/video.yaml``, ST-Adapters) instead of ``ours.yaml`` (``HiLM-D w/o
ST``, the ablations' base).

Printed and (``--json``) written:

* per part (the model's direct children, plus ``other``: what runs in ``HiLMD.forward`` itself and the
  loss): the forward's multiply-adds (``hilmd.profiling.flops.count_flops``, attention included; counted
  apart from the timed steps) and time (module hooks, the median step); the backward's multiply-adds
  in total only (a forward and backward counted together, less the forward): torch's module tracker
  attributes a backward op to every part whose backward it saw start and not end, and a part whose
  inputs need no gradient (a trainable encoder reading the frames, a part called with keyword
  arguments) never ends, so per-part backward counts would be wrong;
* per phase (forward, backward, optimizer): the median and min time over ``--steps`` steps after one
  warm-up step;
* the machine's own fp32 rates measured in the same process right after: a 1024³ matmul and a 3×3
  convolution (best of a few runs, G MAC/s), the step's rate (total MACs over the median step's
  forward + backward time) and its fraction of the machine's peak (the larger of the two rates); the
  step's process CPU time too, and the fraction of peak per CPU second (all threads; a shared machine
  moves it less than the wall time, but more than one thread's spinning waits count in it).

The kernels are the process's: run it under the kernel pin (``hilmd.machine``) to time what a pinned
cell runs; the record says which (``machine``).
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import torch  # noqa: E402

from diagnostics.paper_step import optimizer  # noqa: E402  (the real step's AdamW groups, as paper_step times them)
from hilmd.env import setup_environment  # noqa: E402

REPO = Path(__file__).resolve().parents[1]


def config_args(scale: str, video: bool) -> list[str]:
    args = ["fit", "--config", "configs/hilmd.yaml", "--config", "configs/data/drama.yaml",
            "--config", f"configs/scale/{scale}.yaml"]
    # the rows of sweeps/rows/trends/: ours.yaml (HiLM-D w/o ST) or video.yaml (ST-Adapters)
    args.append(f"--model.init_args.vision.st_adapter={'true' if video else 'false'}")
    return args


def build(scale: str, video: bool):
    """-> (model with random weights, a training batch of the scale's size, the data settings)."""
    from hilmd.profiling.meta import build_meta, example_batch
    from hilmd.sweeps.check import resolve

    config = resolve(config_args(scale, video), REPO)
    init_args = dict(config["model"]["init_args"])
    torch.manual_seed(0)
    model = build_meta(init_args, config["model"]["class_path"], attn=None, device="cpu")
    model.train()
    d = config["data"]["init_args"]
    batch = example_batch(model, d["batch_size"], hr_size=d["hr_size"], num_hr_frames=d.get("num_hr_frames") or 1,
                          video_size=d["video_size"], num_frames=d["num_frames"], device="cpu")
    return model, batch, d


def parts_of(model) -> list[str]:
    return [name for name, _ in model.named_children()]


def count_macs(model, batch) -> dict:
    """MACs of one step: the forward per part (``other``: the rest) and in total; the backward in total
    (a forward and backward counted together, less the forward)."""
    from hilmd.profiling.flops import count_flops

    root = type(model).__name__
    with count_flops("macs") as fwd:
        model(batch)
    with count_flops("macs") as step:
        losses, _ = model(batch)
        losses["loss"].backward()
    model.zero_grad(set_to_none=True)
    mods = fwd.by_module()
    parts = {name: mods.get(f"{root}.{name}", 0) for name in parts_of(model)}
    parts["other"] = fwd.total - sum(parts.values())
    return {"forward": {"total": fwd.total, "parts": parts}, "backward": {"total": step.total - fwd.total}}


class ForwardTimer:
    """Wall time of each direct child's forward (pre / post hooks; a part called twice adds up)."""

    def __init__(self, model):
        self.times: dict[str, float] = {}
        self._start: dict[str, float] = {}
        self.handles = []
        for name, mod in model.named_children():
            self.handles.append(mod.register_forward_pre_hook(self._pre(name)))
            self.handles.append(mod.register_forward_hook(self._post(name)))

    def _pre(self, name):
        def hook(mod, args):
            self._start[name] = time.perf_counter()
        return hook

    def _post(self, name):
        def hook(mod, args, out):
            self.times[name] = self.times.get(name, 0.0) + time.perf_counter() - self._start.pop(name)
        return hook

    def reset(self) -> dict[str, float]:
        out, self.times = self.times, {}
        return out

    def remove(self) -> None:
        for h in self.handles:
            h.remove()


def best_rate(fn, macs: int, repeats: int = 5) -> tuple[float, float]:
    """G MAC/s of ``fn`` (``macs`` multiply-adds a call), the best of ``repeats`` after a warm-up: per
    wall second, and per process CPU second."""
    fn()
    best = best_cpu = float("inf")
    for _ in range(repeats):
        c, t = time.process_time(), time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t)
        best_cpu = min(best_cpu, time.process_time() - c)
    return macs / best / 1e9, macs / max(best_cpu, 1e-9) / 1e9


def machine_rates(size: int = 1024) -> dict:
    """The process's fp32 matmul (``size``³) and 3×3 convolution (batch 8, 64 -> 64 channels, 56²) rates."""
    g = torch.Generator().manual_seed(0)
    a, b = torch.randn(size, size, generator=g), torch.randn(size, size, generator=g)
    x, w = torch.randn(8, 64, 56, 56, generator=g), torch.randn(64, 64, 3, 3, generator=g)
    with torch.no_grad():
        mm, mm_cpu = best_rate(lambda: a @ b, size**3)
        conv, conv_cpu = best_rate(lambda: torch.nn.functional.conv2d(x, w, padding=1), 8 * 64 * 56 * 56 * 64 * 9)
    return {"matmul_gmacs": mm, "conv_gmacs": conv, "matmul_gmacs_per_cpu_s": mm_cpu, "conv_gmacs_per_cpu_s": conv_cpu,
            "matmul_size": size,
            "conv_shape": "8x64x56x56 * 64x64x3x3 (padding 1)"}


def profile(scale: str = "tiny", steps: int = 5, video: bool = False) -> dict:
    setup_environment()
    from hilmd.machine import machine_record

    model, batch, data = build(scale, video)
    opt = optimizer(model)
    macs = count_macs(model, batch)
    timer = ForwardTimer(model)
    phases: dict[str, list[float]] = {"forward": [], "backward": [], "optimizer": []}
    part_times: list[dict[str, float]] = []
    cpu: list[float] = []
    for i in range(steps + 1):   # step 0 warms up
        c0 = time.process_time()
        t0 = time.perf_counter()
        losses, _ = model(batch)
        t1 = time.perf_counter()
        losses["loss"].backward()
        t2 = time.perf_counter()
        c2 = time.process_time()
        opt.step()
        opt.zero_grad(set_to_none=True)
        t3 = time.perf_counter()
        fwd_parts = timer.reset()
        if i:
            phases["forward"].append(t1 - t0)
            phases["backward"].append(t2 - t1)
            phases["optimizer"].append(t3 - t2)
            cpu.append(c2 - c0)
            part_times.append(fwd_parts)
    timer.remove()
    rates = machine_rates()
    step_s = [f + b for f, b in zip(phases["forward"], phases["backward"])]
    med = statistics.median(step_s)
    total = macs["forward"]["total"] + macs["backward"]["total"]
    peak = max(rates["matmul_gmacs"], rates["conv_gmacs"])
    step_rate = total / med / 1e9
    parts = parts_of(model) + ["other"]
    return {
        "scale": scale, "row": "video (ST-Adapters)" if video else "HiLM-D w/o ST", "batch_size": data["batch_size"],
        "steps": steps, "threads": torch.get_num_threads(), "machine": machine_record(),
        "parameters": {"trainable": sum(p.numel() for p in model.parameters() if p.requires_grad),
                       "total": sum(p.numel() for p in model.parameters())},
        "macs": {"forward": macs["forward"]["total"], "backward": macs["backward"]["total"], "total": total},
        "parts": {p: {"forward_macs": macs["forward"]["parts"][p],
                      "forward_s": statistics.median(t.get(p, 0.0) for t in part_times) if p != "other" else None}
                  for p in parts},
        "phases_s": {k: {"median": statistics.median(v), "min": min(v)} for k, v in phases.items()},
        "step_s": {"median": med, "min": min(step_s)},
        # CPU seconds of the process (all its threads) over forward + backward: less moved by other load
        "step_cpu_s": {"median": statistics.median(cpu), "min": min(cpu)},
        "rates": rates,
        "step_gmacs": step_rate,
        "fraction_of_peak": step_rate / peak,
        # the same per process CPU second (a shared machine: what the process got, not the wall clock;
        # with more than one thread, OpenMP's waiting threads spin and count too)
        "fraction_of_peak_cpu": (total / statistics.median(cpu) / 1e9)
        / max(rates["matmul_gmacs_per_cpu_s"], rates["conv_gmacs_per_cpu_s"]),
    }


def show(rec: dict) -> str:
    g = 1e9
    lines = [f"{rec['row']} at scale {rec['scale']}, batch {rec['batch_size']}, {rec['threads']} threads, "
             f"{rec['machine']['class']}; {rec['parameters']['total'] / 1e6:.2f}M parameters "
             f"({rec['parameters']['trainable'] / 1e6:.2f}M trainable)",
             "", "| part | forward G MAC | forward s (median) |", "|---|---|---|"]
    for name, p in rec["parts"].items():
        t = "–" if p["forward_s"] is None else f"{p['forward_s']:.3f}"
        lines.append(f"| {name} | {p['forward_macs'] / g:.4g} | {t} |")
    m = rec["macs"]
    lines.append(f"| **forward** | {m['forward'] / g:.4g} | {rec['phases_s']['forward']['median']:.3f} |")
    lines.append(f"| **backward** | {m['backward'] / g:.4g} | ({rec['phases_s']['backward']['median']:.3f}) |")
    ph = rec["phases_s"]
    r = rec["rates"]
    lines += ["", "phases over {} steps (median / min s): ".format(rec["steps"]) + ", ".join(
                  f"{k} {v['median']:.3f} / {v['min']:.3f}" for k, v in ph.items()),
              f"step (forward + backward): {m['total'] / g:.4g} G MAC in {rec['step_s']['median']:.3f} s (median; min "
              f"{rec['step_s']['min']:.3f}) = {rec['step_gmacs']:.3g} G MAC/s; process CPU time "
              f"{rec['step_cpu_s']['median']:.3f} s (min {rec['step_cpu_s']['min']:.3f})",
              f"machine, same process: fp32 matmul {r['matmul_size']}³ {r['matmul_gmacs']:.1f} G MAC/s, conv 3×3 "
              f"{r['conv_gmacs']:.1f} G MAC/s -> the step runs at {100 * rec['fraction_of_peak']:.3g} % of the peak",
              f"per process CPU second: matmul {r['matmul_gmacs_per_cpu_s']:.1f}, conv {r['conv_gmacs_per_cpu_s']:.1f}, "
              f"the step {m['total'] / g / rec['step_cpu_s']['median']:.3g} G MAC -> "
              f"{100 * rec['fraction_of_peak_cpu']:.3g} % of the peak"]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--scale", default="tiny", choices=["tiny", "smoke"])
    p.add_argument("--steps", type=int, default=5)
    p.add_argument("--video", action="store_true", help="the video row (ST-Adapters) instead of HiLM-D w/o ST")
    p.add_argument("--json", type=Path, default=None, help="write the record here")
    a = p.parse_args(argv)
    if a.steps < 1:
        p.error("--steps must be >= 1")
    rec = profile(a.scale, a.steps, a.video)
    print(show(rec))
    if a.json:
        a.json.parent.mkdir(parents=True, exist_ok=True)
        a.json.write_text(json.dumps(rec, indent=1, default=str) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
