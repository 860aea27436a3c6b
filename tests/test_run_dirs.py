"""No run overwrites another: fit refuses a directory holding a run (except its own resume), and
validate / test / predict on a training run write into a new sub-directory of it."""

from __future__ import annotations

import hashlib
from pathlib import Path

import pytest
import yaml
from toy_lightning import TOY, toy_config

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



def test_a_second_process_on_a_run_dir_in_use_is_refused_naming_the_holder(tmp_path, monkeypatch):
    import subprocess
    import sys

    base, run = toy_config(tmp_path, monkeypatch), tmp_path / "run"
    holder = subprocess.Popen(
        [sys.executable, "-c", "import sys, time\nfrom hilmd.rundir import RunLock\nRunLock(sys.argv[1]).acquire()\n"
         "print('held', flush=True)\ntime.sleep(60)", str(run)], stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == "held"
        with pytest.raises(SystemExit, match=rf"--run_dir {run} is in use by a running process \(pid {holder.pid},"):
            build_cli(["fit", "--config", str(base), f"--run_dir={run}", "--wandb.mode=disabled"])
        assert not (run / "config.yaml").exists()
    finally:
        holder.kill()
        holder.wait()
    # the holder is gone (killed): its lock went with it, the directory is free
    build_cli(["fit", "--config", str(base), f"--run_dir={run}", "--wandb.mode=disabled"])
    assert (run / "checkpoints" / "final.ckpt").is_file()


def test_the_lock_is_held_for_the_run_s_life_and_released_after(tmp_path, monkeypatch):
    from hilmd import cli as cli_module
    from hilmd.rundir import RunLock

    base, run = toy_config(tmp_path, monkeypatch), tmp_path / "run"
    seen = []
    real = cli_module.FinalCheckpoint.on_train_end
    monkeypatch.setattr(cli_module.FinalCheckpoint, "on_train_end",
                        lambda self, t, m: (seen.append(RunLock(t.default_root_dir).busy()), real(self, t, m)))
    build_cli(["fit", "--config", str(base), f"--run_dir={run}", "--wandb.mode=disabled"])
    test = build_cli(["test", "--config", str(run / "config.yaml"), f"--ckpt_path={run / 'checkpoints/final.ckpt'}",
                      "--wandb.mode=disabled"])
    assert seen == [True]
    assert not RunLock(run).busy() and not RunLock(test.trainer.default_root_dir).busy()
    assert (Path(test.trainer.default_root_dir) / ".run.lock").is_file()   # the test sub-directory had its own


def test_a_start_up_failure_does_not_block_the_corrected_rerun(tmp_path, monkeypatch):
    base, run = toy_config(tmp_path, monkeypatch), tmp_path / "run"
    with pytest.raises(ValueError, match="Invalid learning rate"):   # fails after config.yaml, before step 1
        build_cli(["fit", "--config", str(base), f"--run_dir={run}", "--wandb.mode=disabled",
                   "--model.init_args.lr=-1"])
    assert (run / "config.yaml").is_file() and not (run / "checkpoints").exists()
    with pytest.warns(UserWarning, match="stopped before its first step"):
        build_cli(["fit", "--config", str(base), f"--run_dir={run}", "--wandb.mode=disabled"])
    assert (run / "checkpoints" / "final.ckpt").is_file()
    assert yaml.safe_load((run / "config.yaml").read_text())["model"]["init_args"]["lr"] == 0.1
    with pytest.raises(SystemExit, match="already holds another run"):   # a run that trained stays protected
        build_cli(["fit", "--config", str(base), f"--run_dir={run}", "--wandb.mode=disabled"])


def test_resuming_a_moved_run_writes_where_its_checkpoint_is(tmp_path, monkeypatch):
    import shutil

    import torch

    base, old = toy_config(tmp_path, monkeypatch), tmp_path / "old" / "run"
    build_cli(["fit", "--config", str(base), f"--run_dir={old}", "--wandb.mode=disabled"])
    new = tmp_path / "moved"
    shutil.move(str(old), str(new))
    ckpt = new / "checkpoints" / "final.ckpt"
    with pytest.warns(UserWarning, match=rf"resuming the run in {new} .*not in {old}"):
        build_cli(["fit", "--config", str(new / "config.yaml"), f"--ckpt_path={ckpt}", "--trainer.max_steps=5",
                   "--wandb.mode=disabled"])
    assert not old.exists()
    assert torch.load(new / "checkpoints" / "final.ckpt", weights_only=True)["global_step"] == 5
    # the checkpoint of one run resumed into another run's directory: refused, naming both
    other = tmp_path / "other"
    build_cli(["fit", "--config", str(base), f"--run_dir={other}", "--wandb.mode=disabled"])
    with pytest.raises(SystemExit, match=rf"{other} already holds another run.*--ckpt_path {ckpt} is in another "
                                         rf"run's directory, {new}"):
        build_cli(["fit", "--config", str(other / "config.yaml"), f"--ckpt_path={ckpt}", "--wandb.mode=disabled"])
