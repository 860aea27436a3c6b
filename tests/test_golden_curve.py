"""Golden curves: the training loss, step by step, on a fixed seed, of the smoke configuration and of
the tiny one.

Any change to the model, the data pipeline, the tokenizer, the initialisation, the optimizer or
stage 0 that moves these numbers shows up here. The band is +-0.1 % (relative): float reductions may
differ across CPUs in the last bits; a real regression moves the loss by far more.

The smoke curve runs the paper's model settings with random tiny weights. The tiny curve runs
``configs/scale/tiny.yaml`` as it is (its sizes, detector choices, learning rates, the synthetic
benchmark at 512 x 320) on 24 generated clips, with its pretrained parts from a miniature stage 0
(``tests/stage0_helpers.py``, 4 ViT blocks so that the tiny scale's 3 P-Adapters fit; seconds to
build) loaded through ``from_pretrained`` as the real ones are: the full stage 0 takes 5 minutes.
If a change is intended, rerun and update the curve, saying why in the commit message.
"""

from __future__ import annotations

import csv
from pathlib import Path

import pytest
from run_helpers import fit, fit_smoke
from stage0_helpers import MINI

# Recorded under the kernel pin (hilmd/machine.py; issue 27's one re-recording, 2026-12-24, AMD EPYC AVX-512);
# the suite runs unpinned unless the pin is exported, and the band covers the difference.
# seed 0, configs/hilmd.yaml + configs/data/drama.yaml + configs/scale/smoke.yaml, 8 steps
GOLDEN = [9.509326934814453, 9.553762435913086, 9.502525329589844, 9.3703031539917, 9.390162467956543,
          9.424241065979004, 9.54344654083252, 9.464999198913574]
BAND = 1e-3
# seed 0, configs/hilmd.yaml + configs/data/drama.yaml + configs/scale/tiny.yaml, 24 clips, miniature stage 0
GOLDEN_TINY = [12.554800033569336, 12.320245742797852, 11.891486167907715, 12.54353141784668,
               12.221850395202637, 11.89428997039795]


def _losses(run: Path) -> list[float]:
    rows = [r for r in csv.DictReader(open(run / "csv" / "metrics.csv")) if r.get("train/loss")]
    return [float(r["train/loss"]) for r in rows]


def _check(losses: list[float], golden: list[float]) -> None:
    assert len(losses) == len(golden)
    for step, (got, want) in enumerate(zip(losses, golden)):
        assert abs(got - want) <= BAND * want, f"step {step}: loss {got:.6f}, golden {want:.6f} (band {BAND:.1%})"


@pytest.mark.slow
def test_smoke_loss_curve_stays_in_its_band(tmp_path, monkeypatch):
    _, run = fit_smoke(tmp_path, monkeypatch, steps=len(GOLDEN))
    _check(_losses(run), GOLDEN)


@pytest.mark.slow
def test_tiny_loss_curve_stays_in_its_band(tmp_path, monkeypatch):
    from hilmd.artifacts import Stage0Recipe, build

    art = tmp_path / "stage0"
    build(art, Stage0Recipe(**{**MINI, "clip_vision": {**MINI["clip_vision"], "num_hidden_layers": 4}}), progress=False)
    _, run = fit(tmp_path, monkeypatch, steps=len(GOLDEN_TINY), scale="tiny", extra=(
        '--data.init_args.synthetic={"clips": 24, "seed": 0, "width": 512, "height": 320, "frames": 6}',
        "--data.init_args.num_workers=0",
        f"--model.init_args.vision.pretrained={art / 'clip_vision'}",
        f"--model.init_args.projection.proj_pretrained={art / 'projection'}",
        f"--model.init_args.llm.pretrained={art / 'llm'}",
        "--trainer.log_every_n_steps=1", "--trainer.enable_progress_bar=false"))
    _check(_losses(run), GOLDEN_TINY)
