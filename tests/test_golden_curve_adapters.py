"""A golden curve with the adapters open: the smoke configuration's 8 training steps, started from the
seed-0 initialisation with every zero-initialised trainable tensor (ST-Adapter convolutions and
biases, LoRA's B) given seeded values (std 0.1; the ST-Adapter convolutions std 1) and each P-Adapter
gate alpha set to 1.

``tests/test_golden_curve.py`` starts where the paper starts, alpha = 0 and zero ST-Adapter
convolutions: there the adapters add exactly nothing, so a regression inside them (a convolution over
space instead of time, a lost gradient) cannot move its curve. Even with the adapters open, the smoke
model's loss hardly sees them (a random tiny LM's caption loss dominates it: reversing every ST-Adapter
kernel in time moves the loss by 6e-5, under the band). So this curve records, beside the loss, what
the adapters contribute: after each step, ||V - V_vit|| / ||V_vit|| on a fixed probe clip, where V is
the temporal stream's output and V_vit the frozen ViT's alone (what V was at the closed start), and
the P-Adapters' mean gate alpha. Same
band (+-0.1 %); if a change is intended, rerun and update the curves, saying why in the commit message.
"""

from __future__ import annotations

import csv
from pathlib import Path

import pytest
import torch
from lightning.pytorch.callbacks import Callback
from model_helpers import perturb_zero_init

ROOT = Path(__file__).resolve().parents[1]
BAND = 1e-3
ALPHA = 1.0
# Recorded under the kernel pin (issue 27's one re-recording, 2026-12-24), as tests/test_golden_curve.py's.
# seed 0, configs/hilmd.yaml + configs/data/drama.yaml + configs/scale/smoke.yaml, 8 steps, adapters open
GOLDEN_OPEN_LOSS = [9.52127742767334, 9.566771507263184, 9.523787498474121, 9.400335311889648,
                    9.416632652282715, 9.446402549743652, 9.559407234191895, 9.489933967590332]
# ||V - V_vit|| / ||V_vit|| at the open start and after each of the 8 steps
GOLDEN_OPEN_CONTRIBUTION = [1.1841230629191999, 1.1744398229735689, 1.1657965452642507, 1.159903858438427,
                            1.1559064704129884, 1.154518360763486, 1.1539652995966885, 1.1538281922548743,
                            1.1541749680148967]
# how far training has moved the P-Adapters' mean alpha from its open start, after each step (AdamW moves
# it by about lr_spatial a step, 5e-4 in all: under the loss band of alpha itself, hence its own curve)
GOLDEN_OPEN_ALPHA_MOVE = [-0.00013295809427893435, -0.00025620063145959104, -0.0003654360771179199,
                          -0.0004305243492126465, -0.0004676381746927527, -0.00048698981602990354,
                          -0.0004954338073730469, -0.000496367613474491]
ALPHA_BAND = 1e-2


class AdapterContribution(Callback):
    """||V - V_vit|| / ||V_vit|| of a fixed probe clip, and the P-Adapters' mean alpha, at the start and
    after every optimizer step."""

    def __init__(self, model):
        g = torch.Generator().manual_seed(5)
        v = model.settings["vision"]
        self.video = torch.rand(2, v.num_frames, 3, model.vision.image_size, model.vision.image_size, generator=g)
        self.hr = torch.rand(2, 1, 3, 64, 64, generator=g)
        self.bare = self._v(model)  # called before the adapters are opened: the frozen ViT alone
        assert self._v(model).equal(self.bare)
        self.curve: list[float] = []
        self.alpha: list[float] = []

    @torch.no_grad()
    def _v(self, model) -> torch.Tensor:
        was = model.training
        model.eval()
        spatial = torch.cat(model.spatial_encoder(self.hr), dim=1)
        v = model.vision(self.video, spatial)
        model.train(was)
        return v.double()

    def measure(self, model) -> None:
        self.curve.append(float((self._v(model) - self.bare).norm() / self.bare.norm()))
        mean = torch.stack([pa.alpha.detach().double() for pa in model.vision.p_adapters.values()]).mean()
        self.alpha.append(float(mean - ALPHA))

    def on_train_batch_end(self, trainer, pl_module, outputs, batch, batch_idx):
        if (batch_idx + 1) % trainer.accumulate_grad_batches == 0:
            self.measure(pl_module)


def _open_adapters(model) -> None:
    perturb_zero_init(model, seed=1)  # std 0.1
    g = torch.Generator().manual_seed(2)
    assert model.vision.p_adapters is not None and model.vision.st_adapters is not None
    with torch.no_grad():
        for pa in model.vision.p_adapters.values():
            pa.alpha.fill_(ALPHA)
        for st in model.vision.st_adapters.values():
            st.conv.weight.copy_(torch.randn(st.conv.weight.shape, generator=g))


def fit_open(tmp_path: Path, monkeypatch, steps: int) -> tuple[list[float], list[float], list[float]]:
    from hilmd.cli import build_cli

    monkeypatch.chdir(ROOT)
    run = tmp_path / "fit"
    cli = build_cli(["--config", "configs/hilmd.yaml", "--config", "configs/data/drama.yaml",
                     "--config", "configs/scale/smoke.yaml", f"--run_dir={run}",
                     f"--data.init_args.drama_root={tmp_path / 'data'}", f"--trainer.max_steps={steps}",
                     "--wandb.mode=disabled"], run=False)
    probe = AdapterContribution(cli.model)
    _open_adapters(cli.model)
    probe.measure(cli.model)
    cli.trainer.callbacks.append(probe)
    cli.trainer.fit(cli.model, datamodule=cli.datamodule)
    rows = [r for r in csv.DictReader(open(run / "csv" / "metrics.csv")) if r.get("train/loss")]
    return [float(r["train/loss"]) for r in rows], probe.curve, probe.alpha


def _check(name: str, got: list[float], golden: list[float]) -> None:
    assert len(got) == len(golden), (name, got)
    for step, (g, want) in enumerate(zip(got, golden)):
        assert abs(g - want) <= BAND * abs(want), f"{name} step {step}: {g:.6f}, golden {want:.6f} (band {BAND:.1%})"


@pytest.mark.slow
def test_smoke_curves_with_open_adapters_stay_in_their_band(tmp_path, monkeypatch):
    losses, contribution, alpha = fit_open(tmp_path, monkeypatch, steps=8)
    assert contribution[0] > 0.05  # the adapters are open: V is not the ViT's alone
    _check("contribution", contribution, GOLDEN_OPEN_CONTRIBUTION)
    _check("loss", losses, GOLDEN_OPEN_LOSS)
    assert alpha[0] == 0.0
    assert len(alpha) == len(GOLDEN_OPEN_ALPHA_MOVE) + 1, alpha
    for step, (got, want) in enumerate(zip(alpha[1:], GOLDEN_OPEN_ALPHA_MOVE)):
        assert abs(got - want) <= ALPHA_BAND * abs(want), f"alpha's move after step {step}: {got:.4e}, golden {want:.4e}"
