"""diagnostics/paper_step.py's core at the smoke model's size: build, forward, backward, optimizer step."""

import importlib
import math
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _module():
    return importlib.import_module("diagnostics.paper_step")


def test_one_training_step_per_phase():
    step = _module()
    row = step.run(scale="smoke", kind="hilmd", resolution=64, device="cpu", dtype="bf16", steps=2)
    assert row["shapes"]["hr"] == [1, 1, 3, 64, 64] and row["shapes"]["video"][:2] == [1, 5]
    assert 0 < row["parameters"]["trainable"] < row["parameters"]["total"]
    for phase in ("forward", "backward", "optimizer"):
        for s in row["steps"]:
            assert s[phase]["seconds"] > 0 and s[phase]["peak_gb"] > 0.1
    assert all(math.isfinite(s["loss"]) for s in row["steps"])
    assert row["groups"] == 2 and all(s["moved"] == 2 for s in row["steps"])  # both groups' weights moved
    assert row["build"]["peak_gb"] <= row["steps"][-1]["optimizer"]["ru_maxrss_gb"] + 1e-6


def test_baseline_and_the_argument_defaults(capsys):
    step = _module()
    assert (
        step.main(["--scale", "smoke", "--models", "baseline", "--resolutions", "64", "--dtype", "fp32"]) == 0
    )
    out = capsys.readouterr().out
    assert "baseline @ 64²" in out and "step 0 optimizer" in out
