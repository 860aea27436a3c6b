"""One training step of the full HiLMD at the paper's shapes, random weights: time and peak memory per phase.

    python -m diagnostics.paper_step                         # CPU: OPT-1.3B shapes for Vicuna-7B, 1000² HR frame
    python -m diagnostics.paper_step --device cuda           # GPU: Vicuna-7B shapes, HR frame at 224² and 1000²
        [--llm opt-1.3b|vicuna-7b] [--models hilmd baseline] [--resolutions 224 1000] [--steps 2]
        [--dtype bf16|fp32] [--attn eager|sdpa] [--out results/paper_step.json]

The model is ``hilmd.model.HiLMD`` built from ``configs/hilmd.yaml`` + ``configs/data/drama.yaml`` +
``configs/scale/paper.yaml`` (the rows of ``sweeps/resolution.yaml``: ``hilmd`` = 5 x 224² video +
one R² HR frame; ``baseline`` = the 5-frame video at R², no spatial stream), its weights paths
rewritten into the releases' configs by ``hilmd.profiling.meta`` (EVA-CLIP ViT-g/14, BLIP-2 Q-Former, the LLM
of ``--llm``), constructed directly on ``--device`` with random weights: frozen parts in ``--dtype``
(bf16 where the CPU has native bf16, AVX512-BF16 / AMX), trainable parameters in fp32, the forward
under bf16 autocast (bf16-mixed, as the paper scale trains). Batch 1 from
``hilmd.profiling.meta.example_batch`` (the prompt and a ROLISP answer through the model's text processor).

Phases: ``build`` (construction + casts), then per step ``forward`` (``HiLMD.forward``: caption and
detector losses), ``backward``, ``optimizer`` (AdamW over the trainable parameters, HiLMD's two
learning rates). Memory: CPU -- the process RSS, sampled every 20 ms during the phase (its peak) and
``ru_maxrss`` (the process peak so far); GPU -- ``torch.cuda.max_memory_allocated`` per phase and
``max_memory_reserved``. ``--scale smoke`` runs the same code at the smoke model's size (the test).

A benchmark, not in CI. The GPU path (``--device cuda``) is untested: no GPU was lent to the
session that wrote it.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import resource
import sys
import threading
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import torch  # noqa: E402

from hilmd.env import setup_environment  # noqa: E402

REPO = Path(__file__).resolve().parents[1]

LLMS = {"opt-1.3b": "${HILMD_OPT_PATH}", "vicuna-7b": "${HILMD_LLM_PATH}"}


def cpu_has_bf16() -> bool:
    try:
        flags = Path("/proc/cpuinfo").read_text()
    except OSError:
        return False
    return "avx512_bf16" in flags or "amx_bf16" in flags


class Peak:
    """Peak RSS (CPU) or allocated memory (CUDA) over a ``with`` block."""

    def __init__(self, device: str):
        self.device = device
        self.peak = 0
        self._stop = threading.Event()

    def _rss(self) -> int:
        import psutil

        return psutil.Process(os.getpid()).memory_info().rss

    def _sample(self):
        while not self._stop.wait(0.02):
            self.peak = max(self.peak, self._rss())

    def __enter__(self):
        if self.device == "cuda":
            torch.cuda.synchronize()
            torch.cuda.reset_peak_memory_stats()
        else:
            self.peak = self._rss()
            self._thread = threading.Thread(target=self._sample, daemon=True)
            self._thread.start()
        self.start = time.perf_counter()
        return self

    def __exit__(self, *exc):
        if self.device == "cuda":
            torch.cuda.synchronize()
        self.seconds = time.perf_counter() - self.start
        if self.device == "cuda":
            self.peak = torch.cuda.max_memory_allocated()
            self.reserved = torch.cuda.max_memory_reserved()
        else:
            self._stop.set()
            self._thread.join()
            self.peak = max(self.peak, self._rss())
        return False

    def record(self) -> dict:
        gib = 2**30
        out = {"seconds": round(self.seconds, 3), "peak_gb": round(self.peak / gib, 3)}
        if self.device == "cuda":
            out["reserved_gb"] = round(self.reserved / gib, 3)
        else:
            out["ru_maxrss_gb"] = round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024 / gib, 3)
        return out


def config_args(scale: str, kind: str, resolution: int, llm: str) -> list[str]:
    """The CLI arguments of the row (as ``hilmd.profile`` builds them) with ``llm``'s weights path."""
    from hilmd.profiling.resolution import row_overrides

    args = ["fit", "--config", "configs/hilmd.yaml", "--config", "configs/data/drama.yaml",
            "--config", f"configs/scale/{scale}.yaml"]
    if scale == "paper":
        args += row_overrides(kind, resolution)
        args += [f"--model.init_args.llm.pretrained={LLMS[llm]}", f"--model.init_args.llm.tokenizer={LLMS[llm]}"]
    else:  # the scale's own small model and frame size; the HR frame at ``resolution``
        args += [f"--model.init_args.spatial.enabled={'true' if kind == 'hilmd' else 'false'}",
                 f"--data.init_args.hr_size={resolution}"]
    return args


def build(scale: str, kind: str, resolution: int, llm: str, device: str, dtype: torch.dtype, attn: str):
    """-> (model with random weights on ``device``, a training batch, the resolved data settings)."""
    from hilmd.profiling.meta import build_meta, example_batch
    from hilmd.sweeps.resolve import resolve

    config = resolve(config_args(scale, kind, resolution, llm), REPO)
    init_args = dict(config["model"]["init_args"])
    init_args["llm"] = {**init_args["llm"], "dtype": None}   # the casts below set the dtypes
    previous = torch.get_default_dtype()
    torch.set_default_dtype(dtype)  # frozen weights are made in their dtype: no fp32 copy of 2-8B parameters
    try:
        model = build_meta(init_args, config["model"]["class_path"], attn=attn, device=device)
    finally:
        torch.set_default_dtype(previous)
    for m in model.modules():   # trainable parameters in fp32, with their modules' buffers (BatchNorm statistics)
        own = list(m.parameters(recurse=False))
        if any(p.requires_grad for p in own):
            for p in own:
                p.data = p.data.float()
            for name, b in m.named_buffers(recurse=False):
                if b is not None and b.is_floating_point():
                    m._buffers[name] = b.float()
    model.train()
    d = config["data"]["init_args"]
    batch = example_batch(model, 1, hr_size=d["hr_size"], num_hr_frames=d.get("num_hr_frames") or 1,
                          video_size=d["video_size"], num_frames=d["num_frames"], device=device)
    return model, batch, d


def optimizer(model) -> torch.optim.Optimizer:
    o = model.settings["optim"]
    lrs = {"mllm": o.lr_mllm, "spatial": o.lr_spatial}
    groups = [{"params": [p for _, p in ps], "lr": lrs[g]} for g, ps in model.trainable_parameter_groups().items()
              if ps]
    return torch.optim.AdamW(groups, weight_decay=o.weight_decay)


def run(scale: str = "paper", kind: str = "hilmd", resolution: int = 1000, llm: str = "opt-1.3b",
        device: str = "cpu", dtype: str = "bf16", steps: int = 1, attn: str = "eager") -> dict:
    """Build, then ``steps`` training steps; the record of every phase."""
    setup_environment()
    torch_dtype = {"bf16": torch.bfloat16, "fp32": torch.float32}[dtype]
    row = {"scale": scale, "model": kind, "resolution": resolution, "llm": llm if scale == "paper" else scale,
           "device": device if device != "cuda" else torch.cuda.get_device_name(), "dtype": dtype, "attn": attn,
           "threads": torch.get_num_threads()}
    with Peak(device) as ph:
        model, batch, data = build(scale, kind, resolution, llm, device, torch_dtype, attn)
        opt = optimizer(model)
    row["build"] = ph.record()
    trainable = sum(p.numel() for p in model.parameters() if p.requires_grad)
    row["parameters"] = {"trainable": trainable, "total": sum(p.numel() for p in model.parameters())}
    row["shapes"] = {k: list(v.shape) for k, v in batch.items() if isinstance(v, torch.Tensor)}
    autocast = torch.autocast(device_type=device, dtype=torch.bfloat16) if dtype == "bf16" else contextlib.nullcontext()
    watched = [p for g in opt.param_groups for p in g["params"][:1]]   # one tensor per group: did the step move it?
    row["groups"] = len(watched)
    row["steps"] = []
    for _ in range(steps):
        before = [p.detach().clone() for p in watched]
        step = {}
        with Peak(device) as ph, autocast:
            losses, _ = model(batch)
        step["forward"] = ph.record()
        with Peak(device) as ph:
            losses["loss"].backward()
        step["backward"] = ph.record()
        with Peak(device) as ph:
            opt.step()
            opt.zero_grad(set_to_none=True)
        step["optimizer"] = ph.record()
        step["loss"] = float(losses["loss"].detach().float())
        step["moved"] = sum(not torch.equal(b, p.detach()) for b, p in zip(before, watched))
        del losses
        row["steps"].append(step)
    return row


def _print(row: dict) -> None:
    print(f"{row['model']} @ {row['resolution']}² ({row['llm']}, {row['device']}, {row['dtype']}, "
          f"{row['threads']} threads): {row['parameters']['total'] / 1e9:.2f}B parameters, "
          f"{row['parameters']['trainable'] / 1e6:.1f}M trainable; shapes {row['shapes']}")
    print(f"  build      {row['build']['seconds']:8.1f} s   peak {row['build']['peak_gb']:6.2f} GB")
    for i, step in enumerate(row["steps"]):
        for phase in ("forward", "backward", "optimizer"):
            r = step[phase]
            print(f"  step {i} {phase:9s} {r['seconds']:6.1f} s   peak {r['peak_gb']:6.2f} GB")
        print(f"  step {i} loss {step['loss']:.3f}")


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--device", default="cpu", choices=["cpu", "cuda"])
    p.add_argument("--scale", default="paper", choices=["paper", "smoke"])
    p.add_argument("--llm", default=None, choices=list(LLMS), help="default: opt-1.3b on CPU, vicuna-7b on GPU")
    p.add_argument("--models", nargs="+", default=["hilmd"], choices=["hilmd", "baseline"])
    p.add_argument("--resolutions", type=int, nargs="+", default=None, help="default: 1000 (CPU), 224 1000 (GPU)")
    p.add_argument("--dtype", default=None, choices=["bf16", "fp32"], help="default: bf16 on GPU or a bf16 CPU")
    p.add_argument("--attn", default="eager", choices=["eager", "sdpa"])
    p.add_argument("--steps", type=int, default=1)
    p.add_argument("--out", type=Path, default=None, help="append the records to this JSON file")
    a = p.parse_args(argv)
    if a.device == "cuda" and not torch.cuda.is_available():
        raise SystemExit("--device cuda: no CUDA device")
    llm = a.llm or ("vicuna-7b" if a.device == "cuda" else "opt-1.3b")
    dtype = a.dtype or ("bf16" if a.device == "cuda" or cpu_has_bf16() else "fp32")
    resolutions = a.resolutions or ([224, 1000] if a.device == "cuda" else [1000])
    rows = []
    for kind in a.models:
        for r in resolutions:
            try:
                row = run(a.scale, kind, r, llm, a.device, dtype, a.steps, a.attn)
            except torch.OutOfMemoryError as err:   # GPU only; a CPU out of memory is the kernel's
                row = {"model": kind, "resolution": r, "llm": llm, "error": f"OOM: {err}"}
                print(f"{kind} @ {r}²: OOM")
            else:
                _print(row)
            rows.append(row)
            if a.device == "cuda":
                torch.cuda.empty_cache()
    if a.out:
        a.out.parent.mkdir(parents=True, exist_ok=True)
        old = json.loads(a.out.read_text()) if a.out.is_file() else []
        a.out.write_text(json.dumps(old + rows, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
