"""A minimal LightningModule / DataModule pair for testing the CLI's mechanics alone."""

from __future__ import annotations

import torch
from lightning.pytorch import LightningDataModule, LightningModule
from torch.utils.data import DataLoader, TensorDataset


class ToyRegression(LightningModule):
    def __init__(self, hidden: int = 8, lr: float = 0.1):
        super().__init__()
        self.save_hyperparameters()
        self.net = torch.nn.Sequential(torch.nn.Linear(4, hidden), torch.nn.Tanh(), torch.nn.Linear(hidden, 1))
        self.frozen = torch.nn.Linear(4, 4).requires_grad_(False)

    def training_step(self, batch, batch_idx):
        x, y = batch
        loss = torch.nn.functional.mse_loss(self.net(self.frozen(x)), y)
        self.log("train/loss", loss)
        return loss

    def test_step(self, batch, batch_idx):
        x, y = batch
        self.log("test/mse", torch.nn.functional.mse_loss(self.net(self.frozen(x)), y))

    def configure_optimizers(self):
        return torch.optim.SGD(self.net.parameters(), lr=self.hparams.lr)


class ToyData(LightningDataModule):
    def __init__(self, n: int = 32, batch_size: int = 8):
        super().__init__()
        self.n, self.batch_size = n, batch_size

    def setup(self, stage=None):
        g = torch.Generator().manual_seed(0)
        x = torch.randn(self.n, 4, generator=g)
        self.ds = TensorDataset(x, x.sum(dim=1, keepdim=True))

    def train_dataloader(self):
        return DataLoader(self.ds, batch_size=self.batch_size)

    def test_dataloader(self):
        return DataLoader(self.ds, batch_size=self.batch_size)


# A CLI config of the pair: three steps on the CPU, quiet.
TOY = {
    "model": {"class_path": "toy_lightning.ToyRegression", "init_args": {"hidden": 8}},
    "data": {"class_path": "toy_lightning.ToyData"},
    "trainer": {"max_steps": 3, "accelerator": "cpu", "enable_progress_bar": False,
                "enable_model_summary": False},
}


def toy_config(tmp_path, monkeypatch):
    """TOY written as ``tmp_path/base.yaml`` for ``--config``, with this folder importable (its class paths)."""
    from pathlib import Path

    import yaml

    here = Path(__file__).resolve().parent
    monkeypatch.syspath_prepend(str(here))
    base = tmp_path / "base.yaml"
    base.write_text(yaml.safe_dump(TOY))
    return base
