"""The CLI's mechanics on a toy model: run directories, composed configs, saved records."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import yaml
from toy_lightning import TOY

from hilmd.cli import build_cli

HERE = Path(__file__).resolve().parent


def _write(path: Path, data: dict) -> Path:
    path.write_text(yaml.safe_dump(data))
    return path


def test_fit_writes_config_and_record_into_its_own_run_dir(tmp_path, monkeypatch):
    monkeypatch.syspath_prepend(str(HERE))
    base = _write(tmp_path / "base.yaml", TOY)
    over = _write(tmp_path / "over.yaml", {"model": {"init_args": {"hidden": 12}}})
    runs = []
    for name in ("a", "b"):
        run_dir = tmp_path / "runs" / name
        build_cli(["fit", "--config", str(base), "--config", str(over), "--model.init_args.lr=0.05",
                   f"--run_dir={run_dir}", "--test_after_fit=true"])
        runs.append(run_dir)
    for run_dir in runs:
        cfg = yaml.safe_load((run_dir / "config.yaml").read_text())
        # composition: the later --config wins, then the command-line override
        assert cfg["model"]["init_args"] == {"hidden": 12, "lr": 0.05}
        assert cfg["seed_everything"] == 0
        assert Path(cfg["trainer"]["default_root_dir"]) == run_dir.resolve()
        info = json.loads((run_dir / "run_info.json").read_text())
        # ToyRegression: trainable 4*12+12 + 12+1 = 73, frozen 4*4+4 = 20
        assert info["parameters"] == {"trainable": 73, "frozen": 20}
        assert info["seed"] == 0
        assert info["packages"]["torch"].startswith("2.13.0")
        assert "commit" in info["git"]
        assert list((run_dir / "checkpoints").glob("*.ckpt"))
        metrics = (run_dir / "csv" / "metrics.csv").read_text()
        assert "test/mse" in metrics  # --test_after_fit ran the test loop


def test_print_config_and_subcommands(tmp_path):
    base = _write(tmp_path / "base.yaml", TOY)
    env = {"PYTHONPATH": str(HERE), "PATH": "/usr/bin:/bin"}
    import os

    env = {**os.environ, **env}
    out = subprocess.run([sys.executable, "-m", "hilmd.cli", "fit", "--config", str(base), "--print_config"],
                         capture_output=True, text=True, env=env, timeout=120)
    assert out.returncode == 0, out.stderr
    printed = yaml.safe_load(out.stdout)
    assert printed["model"]["class_path"] == "toy_lightning.ToyRegression"
    assert printed["wandb"]["project"] == "hilmd"
    helps = subprocess.run([sys.executable, "-m", "hilmd.cli", "--help"], capture_output=True, text=True,
                           env=env, timeout=120)
    for sub in ("fit", "validate", "test", "predict"):
        assert sub in helps.stdout
