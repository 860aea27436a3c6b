"""Bad inputs to ``python -m hilmd.checkpoints convert``: each error names the file (and key), and no
output folder is left behind, half-written or not."""

from __future__ import annotations

import json

import pytest
import torch
from checkpoints_helpers import (
    blip2_stage1_checkpoint,
    eva_vit_state,
    minigpt4_checkpoint,
    release_files,
    video_llama_checkpoint,
)

from hilmd.checkpoints import CheckpointError, convert
from hilmd.checkpoints.__main__ import main

ARCH = {"vit_layers": 2, "vit_heads": 4, "qformer_heads": 4}
ARCH_ARGS = ["--vit-layers", "2", "--vit-heads", "4", "--qformer-heads", "4"]


@pytest.fixture
def files(tmp_path):
    return release_files(tmp_path)


def _minigpt4(files, out, **override):
    kw = {"eva_vit": files["eva"], "qformer": files["stage1"], "minigpt4": files["minigpt4"]} | override
    return convert("minigpt4", out, echo=lambda *_: None, **ARCH, **kw)


def _nothing_written(out):
    assert not out.exists() and not out.with_name(out.name + ".tmp").exists()


def test_wrong_base_files_are_named(files, tmp_path):
    out = tmp_path / "out"
    with pytest.raises(CheckpointError, match=r"--minigpt4 .*finetune-vicuna7b-v2.pth: .*Video-LLaMA.*--base video_llama"):
        _minigpt4(files, out, minigpt4=files["video"])
    with pytest.raises(CheckpointError, match=r"--qformer .*pretrained_minigpt4.pth: expected BLIP-2's stage-1"):
        _minigpt4(files, out, qformer=files["minigpt4"])
    with pytest.raises(CheckpointError, match=r"--eva-vit .*blip2_pretrained_flant5xxl.pth: .*--qformer"):
        _minigpt4(files, out, eva_vit=files["stage1"])
    with pytest.raises(CheckpointError, match=r"--video-llama .*pretrained_minigpt4.pth: .*MiniGPT-4"):
        convert("video_llama", out, eva_vit=files["eva"], qformer=files["stage1"], video_llama=files["minigpt4"],
                echo=lambda *_: None, **ARCH)
    audio_only = tmp_path / "audio.pth"
    ckpt = video_llama_checkpoint()
    ckpt["model"] = {k: v for k, v in ckpt["model"].items() if k.startswith("audio_")}
    torch.save(ckpt, audio_only)
    with pytest.raises(CheckpointError, match=r"audio.pth: .*audio-branch"):
        convert("video_llama", out, eva_vit=files["eva"], qformer=files["stage1"], video_llama=audio_only,
                echo=lambda *_: None, **ARCH)
    with pytest.raises(CheckpointError, match=r"--base blip2 takes --hf FILE; missing \['--hf'\]; not for this base"):
        convert("blip2", out, eva_vit=files["eva"], echo=lambda *_: None)
    _nothing_written(out)


def test_truncated_and_absent_files_are_named(files, tmp_path):
    out = tmp_path / "out"
    data = files["eva"].read_bytes()
    files["eva"].write_bytes(data[: len(data) // 2])
    with pytest.raises(CheckpointError, match=r"--eva-vit .*eva_vit_g.pth: not a readable PyTorch checkpoint"):
        _minigpt4(files, out)
    torch.save(eva_vit_state(), files["eva"])
    with pytest.raises(CheckpointError, match=r"--qformer: no such file .*nowhere.pth"):
        _minigpt4(files, out, qformer=tmp_path / "nowhere.pth")
    _nothing_written(out)


def test_missing_tensor_names_file_and_key(files, tmp_path, capsys):
    out = tmp_path / "out"
    eva = eva_vit_state()
    del eva["blocks.1.attn.v_bias"]
    torch.save(eva, files["eva"])
    with pytest.raises(CheckpointError, match=r"1 tensor\(s\) missing: .*eva_vit_g.pth: blocks\.1\.attn\.v_bias$"):
        convert("minigpt4", out, eva_vit=files["eva"], qformer=files["stage1"], minigpt4=files["minigpt4"], **ARCH)
    table = capsys.readouterr().out
    assert "vision" in table and "missing (1)" in table
    ckpt = minigpt4_checkpoint()
    del ckpt["model"]["llama_proj.bias"]
    torch.save(ckpt, files["minigpt4"])
    torch.save(eva_vit_state(), files["eva"])
    with pytest.raises(CheckpointError, match=r"pretrained_minigpt4.pth: llama_proj\.bias"):
        _minigpt4(files, out)
    torch.save(minigpt4_checkpoint(), files["minigpt4"])
    ckpt = blip2_stage1_checkpoint()
    del ckpt["model"]["Qformer.bert.encoder.layer.2.crossattention.self.value.bias"]
    torch.save(ckpt, files["stage1"])
    with pytest.raises(CheckpointError,
                       match=r"blip2_pretrained_flant5xxl.pth: Qformer\.bert\.encoder\.layer\.2\.crossattention\.self\.value\.bias"):
        _minigpt4(files, out)
    _nothing_written(out)


def test_shape_mismatch_names_file_and_key(files, tmp_path):
    out = tmp_path / "out"
    ckpt = blip2_stage1_checkpoint()
    ckpt["model"]["ln_vision.weight"] = torch.ones(33)
    torch.save(ckpt, files["stage1"])
    with pytest.raises(CheckpointError, match=r"blip2_pretrained_flant5xxl.pth: ln_vision\.weight \(33,\) does not fit "
                                              r"vision\.post_layernorm\.weight of shape \(32,\)"):
        _minigpt4(files, out)
    torch.save(blip2_stage1_checkpoint(), files["stage1"])
    ckpt = minigpt4_checkpoint()
    ckpt["model"]["llama_proj.weight"] = torch.zeros(20, 25)
    torch.save(ckpt, files["minigpt4"])
    with pytest.raises(CheckpointError, match=r"pretrained_minigpt4.pth: llama_proj\.weight \(20, 25\) does not fit"):
        _minigpt4(files, out)
    torch.save(minigpt4_checkpoint(), files["minigpt4"])
    eva = eva_vit_state()
    eva["blocks.1.mlp.fc1.weight"] = torch.zeros(50, 32)
    torch.save(eva, files["eva"])
    with pytest.raises(CheckpointError, match=r"eva_vit_g.pth: blocks\.1\.mlp\.fc1\.weight \(50, 32\) does not fit vision\.encoder"):
        _minigpt4(files, out)
    _nothing_written(out)


def test_failure_while_writing_leaves_nothing(files, tmp_path, monkeypatch):
    import hilmd.checkpoints.common as common

    out = tmp_path / "out"
    real = common.save_part
    calls = []

    def failing(part, root, dtype=None):
        calls.append(part.folder)
        if len(calls) == 2:
            raise OSError("disk full")
        return real(part, root, dtype)

    monkeypatch.setattr(common, "save_part", failing)
    with pytest.raises(OSError, match="disk full"):
        _minigpt4(files, out)
    _nothing_written(out)
    monkeypatch.setattr(common, "save_part", real)
    _minigpt4(files, out)
    with pytest.raises(CheckpointError, match="exists; pass --force"):
        _minigpt4(files, out)
    _minigpt4(files, out, force=True)
    assert (out / "vision" / "config.json").is_file() and not out.with_name("out.old").exists()


def test_cli_prints_the_count_table_and_fails_cleanly(files, tmp_path, capsys):
    out = tmp_path / "ckpt"
    rc = main(["convert", "--base", "minigpt4", "--eva-vit", str(files["eva"]), "--qformer", str(files["stage1"]),
               "--minigpt4", str(files["minigpt4"]), "--out", str(out), "--dtype", "float16", *ARCH_ARGS])
    printed = capsys.readouterr().out
    assert rc == 0
    assert printed.splitlines()[1].split() == ["group", "loaded", "ignored", "missing"]
    rows = {line.split()[0]: line.split()[1:] for line in printed.splitlines()[3:6]}
    assert rows == {"vision": ["32", "13", "0"], "qformer": ["86", "40", "0"], "projection": ["3", "0", "0"]}
    from transformers import Blip2VisionModel

    assert Blip2VisionModel.from_pretrained(out / "vision").dtype == torch.float16
    rc = main(["convert", "--base", "minigpt4", "--eva-vit", str(files["stage1"]), "--qformer", str(files["stage1"]),
               "--minigpt4", str(files["minigpt4"]), "--out", str(tmp_path / "bad"), *ARCH_ARGS])
    err = capsys.readouterr().err
    assert rc == 2 and err.startswith("error: --eva-vit") and "blip2_pretrained_flant5xxl.pth" in err
    _nothing_written(tmp_path / "bad")


def test_module_entry_point(files, tmp_path):
    import subprocess
    import sys

    r = subprocess.run([sys.executable, "-m", "hilmd.checkpoints", "convert", "--base", "video_llama",
                        "--eva-vit", str(files["eva"]), "--qformer", str(files["stage1"]),
                        "--video-llama", str(files["video"]), "--out", str(tmp_path / "v"), *ARCH_ARGS],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    assert "video_qformer" in r.stdout and "audio" in r.stdout
    assert (tmp_path / "v" / "video_qformer" / "hilmd_projection.safetensors").is_file()


def test_the_converter_removes_only_what_it_created(files, tmp_path):
    """A user's own DIR.tmp / DIR.old beside --out DIR are never touched; a --out that is not a
    converted folder (no conversion.json) is never replaced, even with --force."""
    out = tmp_path / "out"
    mine = {tmp_path / "out.tmp": "my notes", tmp_path / "out.old": "my old weights"}
    for folder, text in mine.items():
        folder.mkdir()
        (folder / "keep.txt").write_text(text)
    _minigpt4(files, out)
    _minigpt4(files, out, force=True)                       # a converted folder: replaced
    assert (out / "conversion.json").is_file()
    for folder, text in mine.items():
        assert (folder / "keep.txt").read_text() == text
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(
        ["out", "out.tmp", "out.old", *[p.name for p in files.values()]])   # no temporary folder left
    plain = tmp_path / "plain"
    plain.write_text("a user's file")
    own = tmp_path / "own"
    own.mkdir()
    (own / "data.txt").write_text("a user's folder")
    for target in (plain, own):
        with pytest.raises(CheckpointError, match=rf"{target} exists and is not a converted folder "
                                                  r"\(no conversion.json\): it is never replaced, even with --force"):
            _minigpt4(files, target, force=True)
    assert plain.read_text() == "a user's file" and (own / "data.txt").read_text() == "a user's folder"
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(
        ["out", "out.tmp", "out.old", "plain", "own", *[p.name for p in files.values()]])


def test_a_refused_pickle_names_the_global_and_never_suggests_weights_only_false(files, tmp_path):
    import os

    class Payload:
        def __reduce__(self):
            return (os.system, ("true",))

    ckpt = minigpt4_checkpoint()
    ckpt["extra"] = Payload()
    torch.save(ckpt, files["minigpt4"])
    with pytest.raises(CheckpointError) as e:
        _minigpt4(files, tmp_path / "out")
    msg = str(e.value)
    assert "pretrained_minigpt4.pth: refused: its pickle names the Python global posix.system" in msg
    assert "weights_only=False" not in msg and "False" not in msg
    _nothing_written(tmp_path / "out")


def test_the_releases_rotary_buffers_are_ignored_by_design(files, tmp_path, capsys):
    ckpt = minigpt4_checkpoint()
    for i in range(2):
        ckpt["model"][f"llama_model.model.layers.{i}.self_attn.rotary_emb.inv_freq"] = torch.ones(4)
    torch.save(ckpt, files["minigpt4"])
    out = convert("minigpt4", tmp_path / "out", eva_vit=files["eva"], qformer=files["stage1"],
                  minigpt4=files["minigpt4"], **ARCH)
    printed = capsys.readouterr().out
    record = json.loads((out / "conversion.json").read_text())
    assert record["counts"]["groups"]["buffers"]["ignored"] == {
        "rotary position buffer (inv_freq), recomputed from the config by the LLM": 2}
    assert "unrecognised" not in record["counts"]["groups"] and not record["unrecognised"]
    assert "ignored by design" in printed and "rotary position buffer" in printed
