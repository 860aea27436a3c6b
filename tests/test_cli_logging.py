"""What a run prints and logs: no --optimizer / --lr_scheduler options, a model summary without a
column of zero FLOPs and with the frozen parts in eval mode, W&B with flat data / trainer config
keys, the learning rates per parameter group, and pictures at validation; torch threads sized to
the loader's workers."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest
import torch
from model_helpers import tiny_model

from hilmd.callbacks import part_modes, summary_text
from hilmd.cli import size_torch_threads, wandb_config

ROOT = Path(__file__).resolve().parents[1]


def test_fit_help_has_no_optimizer_options():
    out = subprocess.run([sys.executable, "-m", "hilmd.cli", "fit", "--help"], capture_output=True, text=True,
                         cwd=ROOT, timeout=300, env={**os.environ, "PYTHONPATH": str(ROOT)})
    assert out.returncode == 0, out.stderr[-2000:]
    assert "--trainer.max_steps" in out.stdout and "--model" in out.stdout     # the help is the real one
    assert "--optimizer" not in out.stdout and "--lr_scheduler" not in out.stdout


def test_summary_has_parts_no_flops_and_frozen_parts_in_eval():
    model = tiny_model()
    assert part_modes(model)["vision"] == "train"            # a fresh module: all in train mode ...
    model.setup("fit")                                        # ... until Lightning's setup hook
    modes = part_modes(model)
    assert modes["vision"] == "eval" and modes["llm"] == "eval" and modes["st_adapters"] == "train"
    text = summary_text(model)
    assert "flops" not in text.lower()
    counts = model.parameter_counts()
    rows = {line.split("|")[0].strip(): [c.strip() for c in line.split("|")[1:]]
            for line in text.split("\n\n")[1].splitlines()[2:]}
    assert set(rows) == set(counts) - {"all"}
    assert rows["vision"][1] != "0" and rows["vision"][0] == "0" and rows["vision"][2] == "eval"
    assert rows["hrs_encoder"][1] == "0" and rows["hrs_encoder"][0] != "0"


def test_torch_threads_leave_the_workers_their_cores(monkeypatch):
    before = torch.get_num_threads()
    try:
        monkeypatch.delenv("OMP_NUM_THREADS", raising=False)
        monkeypatch.setattr(os, "sched_getaffinity", lambda pid: set(range(4)), raising=False)
        torch.set_num_threads(4)
        assert size_torch_threads(1) == 3 == torch.get_num_threads()
        assert size_torch_threads(8) == 2 == torch.get_num_threads()   # never below 2 (training speed)
        monkeypatch.setenv("OMP_NUM_THREADS", "2")
        torch.set_num_threads(4)
        assert size_torch_threads(1) == 4              # the user's setting wins
    finally:
        torch.set_num_threads(before)


def test_torch_threads_untouched_when_the_count_stays(monkeypatch):
    # torch.set_num_threads(n) with n already torch's count still moved the tiny cells' numbers
    # (docs/log.md, 2026-12-16): the recorded 2-core runs never called it, so it is not called then.
    before = torch.get_num_threads()
    calls = []
    try:
        monkeypatch.delenv("OMP_NUM_THREADS", raising=False)
        monkeypatch.setattr(os, "sched_getaffinity", lambda pid: set(range(2)), raising=False)
        torch.set_num_threads(2)
        monkeypatch.setattr(torch, "set_num_threads", lambda n: calls.append(n))
        assert size_torch_threads(1) == 2 and calls == []
        monkeypatch.setattr(os, "sched_getaffinity", lambda pid: set(range(8)), raising=False)
        monkeypatch.setattr(torch, "get_num_threads", lambda: 8)
        assert size_torch_threads(1) == 7 and calls == [7]
    finally:
        monkeypatch.undo()
        torch.set_num_threads(before)


def test_wandb_config_is_flat():
    cfg = {"data": {"class_path": "hilmd.data.DramaRolispDataModule",
                    "init_args": {"batch_size": 8, "synthetic": {"clips": 24}, "prompt": None}},
           "trainer": {"max_steps": 300, "callbacks": [{"class_path": "x.Y"}]}, "seed_everything": 3,
           "model": {"init_args": {"vision": {"num_frames": 5}}}}
    assert wandb_config(cfg) == {
        "data.class_path": "hilmd.data.DramaRolispDataModule", "data.batch_size": 8, "data.synthetic.clips": 24,
        "data.prompt": None, "trainer.max_steps": 300, "trainer.callbacks": '[{"class_path": "x.Y"}]',
        "seed_everything": 3}


class _FakeRun:
    """What the CLI and Lightning's WandbLogger call on a W&B run, recorded."""

    id, name = "fake", "fake"

    def __init__(self):
        self.config, self.logged, self.saved = _Config(), [], []

    def log(self, data, step=None, commit=None):
        self.logged.append(dict(data))

    def save(self, path, base_path=None, policy=None):
        self.saved.append(Path(path).name)


class _Config(dict):
    def update(self, values, allow_val_change=False):
        super().update(values)


def _fake_wandb_logger():
    from lightning.pytorch.loggers import WandbLogger

    class FakeWandbLogger(WandbLogger):
        runs: list = []

        def __init__(self, **kwargs):
            super().__init__(**kwargs)
            self._fake = _FakeRun()
            FakeWandbLogger.runs.append(self._fake)

        @property
        def experiment(self):
            return self._fake

    return FakeWandbLogger


@pytest.mark.slow
def test_smoke_fit_logs_what_users_expect(tmp_path, monkeypatch):
    import csv

    import hilmd.cli
    from hilmd.callbacks import PartsSummary
    from hilmd.cli import build_cli

    fake = _fake_wandb_logger()
    monkeypatch.setattr(hilmd.cli, "WandbLogger", fake)
    monkeypatch.chdir(ROOT)
    run = tmp_path / "fit"
    cli = build_cli(["fit", "--config", "configs/hilmd.yaml", "--config", "configs/data/drama.yaml",
                     "--config", "configs/scale/smoke.yaml", f"--run_dir={run}",
                     f"--data.init_args.drama_root={tmp_path / 'data'}", "--trainer.max_steps=4",
                     "--trainer.val_check_interval=2", "--trainer.check_val_every_n_epoch=null",
                     "--trainer.enable_model_summary=true", "--model.init_args.optim.warmup_steps=2",
                     "--trainer.enable_progress_bar=true", "--wandb.mode=offline"])
    summaries = [cb for cb in cli.trainer.callbacks if isinstance(cb, PartsSummary)]
    assert len(summaries) == 1 and summaries[0].text and "flops" not in summaries[0].text.lower()
    assert not any(type(cb).__name__ == "ModelSummary" for cb in cli.trainer.callbacks)
    assert type(cli.trainer.progress_bar_callback).__name__ == "StepsProgressBar"   # no "Epoch 0/-2"
    parts = summaries[0].text.split("\n\n")[1]
    assert any(line.startswith("vision ") and line.rstrip().endswith("eval") for line in parts.splitlines())

    # learning rates per parameter group, in the CSV log, following the warmup (step 0: lr / 2)
    rows = list(csv.DictReader(open(run / "csv" / "metrics.csv")))
    lrs = [(float(r["lr/mllm"]), float(r["lr/spatial"])) for r in rows if r.get("lr/mllm")]
    o = cli.model.settings["optim"]
    assert lrs[0] == pytest.approx((o.lr_mllm / 2, o.lr_spatial / 2))
    assert lrs[1] == pytest.approx((o.lr_mllm, o.lr_spatial))
    assert (run / "val_metrics.json").is_file() and len(list((run / "val_pictures").glob("*.png"))) >= 1

    (wb,) = fake.runs
    assert wb.config["data.batch_size"] == 4 and wb.config["trainer.max_steps"] == 4
    assert wb.config["data.class_path"] == "hilmd.data.DramaRolispDataModule" and "resolved_config" in wb.config
    assert wb.config["vision"]["num_frames"] == 5 and wb.config["optim"]["warmup_steps"] == 2   # the model's
    keys = {k for d in wb.logged for k in d}
    assert {"lr/mllm", "lr/spatial", "train/loss", "val/miou", "val/bleu4"} <= keys
    pictures = [d for d in wb.logged if "val/pictures" in d]
    assert [d["trainer/global_step"] for d in pictures] == [2, 4]             # at each validation's step
    assert type(pictures[0]["val/predictions"]).__name__ == "Table" and len(pictures[0]["val/pictures"]) >= 1


def test_frozen_parts_stay_in_eval_mode_while_training(tmp_path):
    """Lightning 2.6 never calls train() on the module during fit (it keeps and restores each module's
    mode), so HiLMD.train's "frozen parts in eval" has to be applied by its setup hook."""
    import lightning as L
    from model_helpers import tiny_batch
    from torch.utils.data import DataLoader

    model = tiny_model()
    batch = tiny_batch(model)
    seen = []

    class Probe(L.Callback):
        def on_train_batch_start(self, trainer, pl_module, batch, batch_idx):
            seen.append((pl_module.vision.vit.training, pl_module.llm.model.training,
                         pl_module.vision.st_adapters.training, pl_module.spatial_encoder.training))

    trainer = L.Trainer(max_steps=2, default_root_dir=tmp_path, logger=False, enable_checkpointing=False,
                        enable_progress_bar=False, enable_model_summary=False, accelerator="cpu",
                        callbacks=[Probe()])
    trainer.fit(model, DataLoader([batch], batch_size=None))
    assert seen == [(False, False, True, True)] * 2


def test_progress_bar_of_a_max_steps_run_names_no_negative_epoch():
    from types import SimpleNamespace

    from hilmd.callbacks import StepsProgressBar

    bar = StepsProgressBar()
    bar._trainer = SimpleNamespace(max_epochs=-1, max_steps=300)
    assert bar._get_train_description(3).strip() == "Epoch 3 (300 steps)"
    bar._trainer = SimpleNamespace(max_epochs=10, max_steps=-1)
    assert bar._get_train_description(3).strip() == "Epoch 3/9"     # Lightning's own text otherwise
