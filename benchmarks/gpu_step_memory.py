"""Peak GPU memory and training-step time at paper size, random weights (issue 8, item 5).

    python benchmarks/gpu_step_memory.py [--resolutions 224 1000] [--attn eager sdpa] [--steps 3]
        [--out results/gpu_step_memory.json]

For the baseline (5-frame video at R², ST-Adapters) and HiLM-D (5 x 224² video + one R² HR frame,
ResNet-50 HRS encoder, 3 P-Adapters), built by ``hilmd.profile.ProfiledModel`` (the project's
modules, the shapes of docs/profile.md): frozen weights in bf16, trainable weights fp32, bf16
autocast, AdamW over the trainable parameters, batch 1. One warm-up step, then ``--steps`` timed
steps (forward + backward + optimizer step, synchronised). Peak = torch.cuda.max_memory_allocated
over the timed steps (what the tensors need; the CUDA context and the allocator cache come on top:
max_memory_reserved is written too). An out-of-memory step is recorded as "OOM".

Not run in this repository's sessions so far (no GPU was lent); see docs/profile.md.
"""

from __future__ import annotations

import argparse
import gc
import json
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import torch  # noqa: E402

from hilmd.profile import PaperSize, ProfiledModel, build, memory_estimate  # noqa: E402


def one(kind: str, res: int, attn: str, steps: int) -> dict:
    row = {"model": kind, "resolution": res, "attn": attn, "device": torch.cuda.get_device_name()}
    torch.cuda.empty_cache()
    torch.cuda.reset_peak_memory_stats()
    try:
        t0 = time.time()
        with torch.device("cuda"):
            model = ProfiledModel(PaperSize(), kind, res, attn)
        model.train()
        for m in (model.temporal.vit, model.projection.qformer, model.llm.model):
            m.eval()  # frozen parts stay in eval mode
        for p in model.parameters():
            p.data = p.data.to(torch.float32 if p.requires_grad else torch.bfloat16)
        row["build_s"] = round(time.time() - t0, 1)
        opt = torch.optim.AdamW([p for p in model.parameters() if p.requires_grad], lr=1e-4)
        x = model.inputs(device="cuda")
        times = []
        for i in range(steps + 1):
            if i == 1:
                torch.cuda.reset_peak_memory_stats()
            torch.cuda.synchronize()
            t = time.time()
            with torch.autocast("cuda", dtype=torch.bfloat16):
                loss = model(**x)
            loss.backward()
            opt.step()
            opt.zero_grad(set_to_none=True)
            torch.cuda.synchronize()
            if i:
                times.append(time.time() - t)
        row.update(
            step_s=round(statistics.median(times), 3),
            peak_allocated_gb=round(torch.cuda.max_memory_allocated() / 2**30, 2),
            peak_reserved_gb=round(torch.cuda.max_memory_reserved() / 2**30, 2),
            loss=float(loss),
        )
    except torch.OutOfMemoryError:
        row.update(step_s=None, peak_allocated_gb="OOM", peak_reserved_gb="OOM")
    finally:
        model = opt = x = loss = None  # noqa: F841
        gc.collect()
        torch.cuda.empty_cache()
    row["estimate_gb"] = round(memory_estimate(build(kind, res, attn=attn))["train_memory_gb"], 2)
    return row


def main():
    p = argparse.ArgumentParser()
    p.add_argument("--resolutions", type=int, nargs="+", default=[224, 1000])
    p.add_argument("--attn", nargs="+", default=["eager", "sdpa"])
    p.add_argument("--models", nargs="+", default=["hilmd", "baseline"])
    p.add_argument("--steps", type=int, default=3)
    p.add_argument("--out", type=Path, default=Path("results/gpu_step_memory.json"))
    a = p.parse_args()
    if not torch.cuda.is_available():
        raise SystemExit("no CUDA device")
    rows = []
    for attn in a.attn:
        for kind in a.models:
            for res in a.resolutions:
                rows.append(one(kind, res, attn, a.steps))
                print(json.dumps(rows[-1]), flush=True)
                a.out.parent.mkdir(parents=True, exist_ok=True)
                a.out.write_text(json.dumps(rows, indent=1))


if __name__ == "__main__":
    main()
