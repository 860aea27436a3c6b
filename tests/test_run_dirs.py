"""No run overwrites another: fit refuses a directory holding a run (except its own resume), and
validate / test / predict on a training run write into a new sub-directory of it."""

from __future__ import annotations

import hashlib
from pathlib import Path

import pytest
import yaml
from toy_lightning import TOY

from hilmd.cli import build_cli, resolve_run_dir

HERE = Path(__file__).resolve().parent


def snapshot(run: Path) -> dict[str, str]:
    """Every file of ``run`` outside its stage sub-directories, by relative path -> sha1."""
    return {str(p.relative_to(run)): hashlib.sha1(p.read_bytes()).hexdigest()
            for p in sorted(run.rglob("*"))
            if p.is_file() and not p.relative_to(run).parts[0].startswith(("test-", "predict-", "validate-"))}


def _toy_fit(tmp_path, monkeypatch) -> Path:
    monkeypatch.syspath_prepend(str(HERE))
    base = tmp_path / "base.yaml"
    base.write_text(yaml.safe_dump(TOY))
    run = tmp_path / "runs" / "a"
    build_cli(["fit", "--config", str(base), f"--run_dir={run}", "--wandb.mode=disabled"])
    return run


def test_fit_into_a_run_is_refused_naming_it_and_resume_is_allowed(tmp_path, monkeypatch):
    run = _toy_fit(tmp_path, monkeypatch)
    before = snapshot(run)
    with pytest.raises(SystemExit, match=rf"{run.resolve()} already holds another run \(config.yaml, run_info.json\)"):
        build_cli(["fit", "--config", str(run / "config.yaml"), "--wandb.mode=disabled"])
    with pytest.raises(SystemExit, match="already holds another run"):
        build_cli(["fit", "--config", str(tmp_path / "base.yaml"), f"--run_dir={run}", "--wandb.mode=disabled"])
    assert snapshot(run) == before
    # resuming the same run into its own directory stays possible
    ckpt = run / "checkpoints" / "final.ckpt"
    assert resolve_run_dir("fit", str(run), str(ckpt)) == run.resolve()
    assert resolve_run_dir("fit", str(run), "last") == run.resolve()
    # a checkpoint of another run is no resume of this one
    with pytest.raises(SystemExit):
        resolve_run_dir("fit", str(run), str(tmp_path / "other" / "x.ckpt"))
    # a fresh or empty directory is used as given
    assert resolve_run_dir("fit", str(tmp_path / "new")) == (tmp_path / "new").resolve()


def test_test_on_a_toy_run_writes_a_sub_directory(tmp_path, monkeypatch):
    run = _toy_fit(tmp_path, monkeypatch)
    before = snapshot(run)
    cli = build_cli(["test", "--config", str(run / "config.yaml"),
                     f"--ckpt_path={run / 'checkpoints' / 'final.ckpt'}", "--wandb.mode=disabled"])
    out = Path(cli.trainer.default_root_dir)
    assert out.parent == run.resolve() and out.name.startswith("test-")
    assert (out / "config.yaml").is_file() and (out / "csv" / "metrics.csv").is_file()
    assert snapshot(run) == before
    # a second test gets a directory of its own
    cli2 = build_cli(["test", "--config", str(run / "config.yaml"), "--wandb.mode=disabled"])
    assert Path(cli2.trainer.default_root_dir) != out
    assert snapshot(run) == before


@pytest.mark.slow
def test_training_run_files_are_byte_identical_after_test_and_predict(tmp_path, monkeypatch):
    """The README's own commands (`test` / `predict --config <run>/config.yaml`) at the smoke scale."""
    from run_helpers import fit_smoke

    data, run = fit_smoke(tmp_path, monkeypatch, steps=1)
    before = snapshot(run)
    assert {"config.yaml", "run_info.json", "csv/metrics.csv", "checkpoints/final.ckpt"} <= set(before)
    ckpt = run / "checkpoints" / "final.ckpt"
    cli = build_cli(["test", "--config", str(run / "config.yaml"), f"--ckpt_path={ckpt}",
                     f"--data.init_args.drama_root={data}", "--model.init_args.generation.num_beams=2",
                     "--trainer.limit_test_batches=1", "--wandb.mode=disabled"])
    test_dir = Path(cli.trainer.default_root_dir)
    assert test_dir.parent == run.resolve() and (test_dir / "test_metrics.json").is_file()
    assert not (run / "test_metrics.json").exists()
    clip = next((data / "combined").rglob("movie.gif")).parent
    cli = build_cli(["predict", "--config", str(run / "config.yaml"), f"--ckpt_path={ckpt}",
                     "--data=hilmd.data.ClipFolderDataModule", f"--data.path={clip}", "--data.video_size=32",
                     "--data.hr_size=64", "--wandb.mode=disabled"])
    pred_dir = Path(cli.trainer.default_root_dir)
    assert pred_dir.parent == run.resolve() and (pred_dir / "predictions.json").is_file()
    assert snapshot(run) == before


def test_the_lightning_config_is_not_saved_as_wandbs_config_yaml(tmp_path, monkeypatch):
    """An offline W&B run holds the resolved config as lightning_config.yaml; its files/config.yaml
    stays W&B's own record of run.config (a name W&B reserves)."""
    monkeypatch.syspath_prepend(str(HERE))
    monkeypatch.setenv("WANDB_MODE", "offline")
    base = tmp_path / "base.yaml"
    base.write_text(yaml.safe_dump(TOY))
    run = tmp_path / "runs" / "w"
    build_cli(["fit", "--config", str(base), f"--run_dir={run}", "--wandb.mode=offline"])
    import wandb

    wandb.finish()
    files = [d / "files" for d in (run / "wandb").glob("offline-run-*")]
    assert len(files) == 1, list((run / "wandb").iterdir())
    saved = yaml.safe_load((files[0] / "lightning_config.yaml").read_text())
    assert saved["model"]["class_path"] == "toy_lightning.ToyRegression"
    assert (files[0] / "run_info.json").is_file()
    if (files[0] / "config.yaml").exists():   # W&B's own: run.config, never ours
        assert "model" not in (yaml.safe_load((files[0] / "config.yaml").read_text()) or {})
