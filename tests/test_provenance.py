"""A checkpoint records where its frozen weights came from; loading it onto other frozen weights
(another seed for random parts, another file for pretrained ones) is an error naming them."""

from __future__ import annotations

import pytest
import torch
from run_helpers import ROOT, fit_smoke

from hilmd.model.provenance import FrozenWeightsMismatch, check_origins, weights_sha256


def _test(run, seed: int, tmp_path, monkeypatch):
    from hilmd.cli import build_cli

    monkeypatch.chdir(ROOT)
    build_cli(["test", "--config", str(run / "config.yaml"), "--ckpt_path", str(run / "checkpoints" / "final.ckpt"),
               f"--seed_everything={seed}", f"--run_dir={tmp_path / f'test{seed}'}", "--wandb.mode=disabled"])


def test_checkpoint_refuses_frozen_weights_built_with_another_seed(tmp_path, monkeypatch):
    _, run = fit_smoke(tmp_path, monkeypatch)
    ckpt = torch.load(run / "checkpoints" / "final.ckpt", map_location="cpu", weights_only=True)
    origin = ckpt["hilmd_frozen_origin"]
    # the smoke scale's frozen parts are random: the ViT and the LLM, built with the run's seed 0
    assert {"vision", "llm"} <= set(origin) and origin["vision"]["seed"] == "0"
    _test(run, 0, tmp_path, monkeypatch)   # the same seed: loads and tests
    with pytest.raises(FrozenWeightsMismatch, match=r"vision: the checkpoint was trained on random, seed 0.*"
                                                    r"this model has random, seed 1"):
        _test(run, 1, tmp_path, monkeypatch)
    from hilmd.cli import load_run  # load_run checks as well

    model, _ = load_run(run)
    assert model.frozen_origins() == origin


def test_pretrained_part_is_identified_by_its_files_not_its_path(tmp_path):
    a, b = tmp_path / "a", tmp_path / "b"
    for d in (a, b):
        d.mkdir()
        (d / "model.safetensors").write_bytes(b"weights" * 100)
        (d / "tokenizer.json").write_text("{}")   # not a weight file: not hashed
    (b / "tokenizer.json").write_text('{"other": 1}')
    da, db = weights_sha256(str(a)), weights_sha256(str(b))
    assert da == db and da[1] == ["model.safetensors"]
    saved = {"llm": {"pretrained": str(a), "sha256": da[0], "files": da[1]}}
    check_origins(saved, {"llm": {"pretrained": str(b), "sha256": db[0], "files": db[1]}})   # a copy: fine
    (b / "model.safetensors").write_bytes(b"weights" * 99 + b"other!!")
    db = weights_sha256(str(b))
    with pytest.raises(FrozenWeightsMismatch, match=rf"llm: the checkpoint was trained on {a} .*this model has {b}"):
        check_origins(saved, {"llm": {"pretrained": str(b), "sha256": db[0], "files": db[1]}})
