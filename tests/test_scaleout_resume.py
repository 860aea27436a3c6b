"""Exact resume: a run killed mid-epoch and resumed from its last checkpoint ends where an
uninterrupted run ends; checkpoints load with weights_only; another config's checkpoint is refused."""

import json
import subprocess
import sys
from pathlib import Path

import pytest
import torch

RUNNER = Path(__file__).with_name("scaleout_run.py")
# 12 samples, micro-batch 2, global batch 4 -> accumulate 2, 3 optimizer steps an epoch, shuffled;
# 7 steps: the resumed run finishes epoch 1 and crosses into epoch 2
COMMON = [
    "--devices",
    "1",
    "--global-batch",
    "4",
    "--batch-size",
    "2",
    "--samples",
    "12",
    "--shuffle",
    "--max-steps",
    "7",
    "--ckpt-every",
    "2",
]


def launch(out: Path, *args: str) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, str(RUNNER), "--out", str(out), *args],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )


def rows(out: Path) -> list[dict]:
    return json.loads((out / "rank0_losses.json").read_text())


@pytest.mark.slow
def test_killed_mid_epoch_and_resumed_equals_uninterrupted(tmp_path):
    full, killed = tmp_path / "full", tmp_path / "killed"
    procs = [launch(full, *COMMON), launch(killed, *COMMON, "--die-after-step", "4")]
    outs = [p.communicate(timeout=300)[0] for p in procs]
    assert procs[0].returncode == 0, outs[0][-3000:]
    assert procs[1].returncode == 3, outs[1][-3000:]  # killed hard, after optimizer step 4
    assert not (killed / "final.pt").exists()
    ckpt = killed / "ckpt" / "step=4.ckpt"  # step 4 = mid-epoch 1 (steps 4, 5, 6)
    assert ckpt.exists(), sorted(p.name for p in (killed / "ckpt").iterdir())

    # the checkpoint holds tensors and plain containers only, and only trainable weights
    state = torch.load(ckpt, weights_only=True)
    assert state["global_step"] == 4 and state["epoch"] == 1
    full_init = torch.load(full / "init.pt", weights_only=True)
    assert set(state["state_dict"]) == set(full_init)
    assert not any(
        k.startswith(("vision.vit.", "llm.model.")) and "lora" not in k for k in state["state_dict"]
    )

    resumed_out = tmp_path / "resumed"
    mismatch_out = tmp_path / "mismatch"
    resumed = launch(resumed_out, *COMMON, "--resume", str(ckpt))
    mismatch = launch(mismatch_out, *COMMON, "--resume", str(ckpt), "--p-adapters", "1")
    out_r = resumed.communicate(timeout=300)[0]
    out_m = mismatch.communicate(timeout=300)[0]
    assert resumed.returncode == 0, out_r[-3000:]

    # same weights, bit for bit (buffers such as BatchNorm statistics included)
    a = torch.load(full / "final.pt", weights_only=True)
    b = torch.load(resumed_out / "final.pt", weights_only=True)
    assert set(a) == set(b)
    different = [k for k in a if not torch.equal(a[k], b[k])]
    assert not different, different[:5]
    # same batches and losses after the resume point
    rf = {(r["epoch"], r["batch_idx"]): r for r in rows(full)}
    rr = rows(resumed_out)
    assert rr and rr[0]["epoch"] == 1 and rr[0]["batch_idx"] == 2  # the 3rd micro-batch of epoch 1
    for r in rr:
        f = rf[r["epoch"], r["batch_idx"]]
        assert (r["ids"], r["loss"]) == (f["ids"], f["loss"])
    # steps 5, 6 (rest of epoch 1) and 7 (epoch 2, a new permutation), 2 micro-batches each
    assert len(rf) == 14 and len(rr) == 6 and rr[-1]["epoch"] == 2

    # another model config (1 P-Adapter instead of 2): refused, naming what does not match
    assert mismatch.returncode != 0
    assert "does not match" in out_m and "vision.p_adapters" in out_m, out_m[-3000:]
