"""Settings that cannot train (or would train backwards) are refused by the CLI before anything is
built, naming the key; a missing weights folder is one line naming it."""

from __future__ import annotations

from pathlib import Path

import pytest

from hilmd.cli import build_cli
from hilmd.model.settings import LossSettings, OptimSettings

ROOT = Path(__file__).resolve().parents[1]
M, D = "--model.init_args.", "--data.init_args."


def _refused(tmp_path, monkeypatch, *extra: str, config: str = "configs/scale/smoke.yaml") -> str:
    monkeypatch.chdir(ROOT)
    run, data = tmp_path / "run", tmp_path / "data"
    with pytest.raises(SystemExit) as e:
        build_cli(["fit", "--config", "configs/hilmd.yaml", "--config", "configs/data/drama.yaml", "--config",
                   config, f"--run_dir={run}", f"{D}drama_root={data}", "--wandb.mode=disabled", *extra])
    assert not run.exists() and not data.exists()      # refused before the run directory or the data
    return str(e.value.code)


@pytest.mark.parametrize("arg, key", [
    (f"{M}optim.lr_mllm=-1e-4", "model.init_args.optim.lr_mllm must be a finite number > 0, got -0.0001"),
    (f"{M}optim.lr_spatial=0", "model.init_args.optim.lr_spatial must be a finite number > 0, got 0"),
    (f"{M}loss.lambda_det=-2", "model.init_args.loss.lambda_det must be a finite number >= 0, got -2"),
    (f"{D}batch_size=0", "data.init_args.batch_size must be a finite number >= 1, got 0"),
    (f"{D}eval_batch_size=0", "data.init_args.eval_batch_size must be a finite number >= 1 or null, got 0"),
    (f"{D}hr_size=0", "data.init_args.hr_size must be a finite number >= 1, got 0"),
    (f"{D}video_size=-32", "data.init_args.video_size must be a finite number >= 1, got -32"),
    (f"{D}video_size=48", "data.init_args.video_size=48 but the ViT runs at 32^2"),
])
def test_a_bad_setting_is_refused_before_anything_is_built_naming_its_key(tmp_path, monkeypatch, arg, key):
    message = _refused(tmp_path, monkeypatch, arg)
    assert message.startswith("error: ") and key in message and "\n" not in message


def test_hr_size_off_the_vit_patch_is_refused_and_a_multiple_is_not(tmp_path, monkeypatch):
    vit = [f"{M}spatial.encoder=vit_b", f"{M}spatial.config={{hidden_size: 16, num_hidden_layers: 1, "
           "num_attention_heads: 2, intermediate_size: 32, patch_size: 16}"]
    message = _refused(tmp_path, monkeypatch, *vit, f"{D}hr_size=31")
    assert "data.init_args.hr_size=31 is not a multiple of the HRS encoder's patch 16" in message
    assert "spatial.encoder=vit_b" in message
    monkeypatch.chdir(ROOT)
    cli = build_cli(["--config", "configs/hilmd.yaml", "--config", "configs/data/drama.yaml", "--config",
                     "configs/scale/smoke.yaml", f"--run_dir={tmp_path / 'ok'}", f"{D}drama_root={tmp_path / 'd'}",
                     "--wandb.mode=disabled", *vit, f"{D}hr_size=32"], run=False)
    assert cli.datamodule.loader.hr_size == 32


def test_a_missing_weights_folder_is_one_line_naming_it_and_its_key(tmp_path, monkeypatch):
    missing = tmp_path / "nope"
    message = _refused(tmp_path, monkeypatch, f"{M}llm.pretrained={missing}")
    assert message == f"error: no such folder: {missing} (model.init_args.llm.pretrained)"
    message = _refused(tmp_path, monkeypatch, f"{M}vision.pretrained=$HILMD_NO_SUCH_VAR/vit")
    assert "environment variable not set" in message and "(model.init_args.vision.pretrained)" in message


def test_the_corrected_rerun_after_a_refusal_starts(tmp_path, monkeypatch):
    _refused(tmp_path, monkeypatch, f"{D}batch_size=0")
    monkeypatch.chdir(ROOT)
    cli = build_cli(["--config", "configs/hilmd.yaml", "--config", "configs/data/drama.yaml", "--config",
                     "configs/scale/smoke.yaml", f"--run_dir={tmp_path / 'run'}",
                     f"{D}drama_root={tmp_path / 'data'}", "--wandb.mode=disabled", f"{D}batch_size=2"], run=False)
    assert cli.datamodule.batch_size == 2


def test_the_settings_refuse_from_python_too():
    with pytest.raises(ValueError, match=r"optim.lr_mllm must be a finite number > 0, got -0.0001"):
        OptimSettings(lr_mllm=-1e-4)
    with pytest.raises(ValueError, match=r"optim.lr_spatial must be a finite number > 0, got nan"):
        OptimSettings(lr_spatial=float("nan"))     # (the CLI's parser refuses nan / inf as floats itself)
    with pytest.raises(ValueError, match=r"loss.lambda_det must be a finite number >= 0, got -2"):
        LossSettings(lambda_det=-2)
    assert OptimSettings().lr_mllm == 1e-4 and LossSettings(lambda_det=0).lambda_det == 0
