"""`python -m hilmd.cli predict` on a clip folder and a video file with a checkpoint: caption, box, picture."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import cv2
import pytest
from run_helpers import fit_smoke


@pytest.mark.slow
def test_predict_on_a_clip_folder_and_a_video_file(tmp_path, monkeypatch, capsys):
    from hilmd.cli import build_cli
    from hilmd.data.clips import discover_clips

    data, run = fit_smoke(tmp_path, monkeypatch, steps=1)
    ckpt = run / "checkpoints" / "final.ckpt"
    # a DRAMA-layout clip folder (keyframe + movie.gif) and the same clip as a bare video file
    src = next((data / "combined").rglob("movie.gif")).parent
    clips = tmp_path / "clips"
    shutil.copytree(src, clips / "clip_a")
    shutil.copyfile(src / "movie.gif", clips / "clip_b.gif")
    assert [c["name"] for c in discover_clips(clips)] == ["clip_a", "clip_b"]

    # `test --ckpt_path` with a setting on the command line: the command line wins over the
    # checkpoint's saved hyperparameters (Lightning's own CLI would decode with the saved ones), and
    # the difference is named
    with pytest.warns(UserWarning, match=r"generation\.max_new_tokens: 8 -> 3; generation\.num_beams: 1 -> 2"):
        build_cli(["test", "--config", str(run / "config.yaml"), f"--ckpt_path={ckpt}",
                   f"--data.init_args.drama_root={data}", "--model.init_args.generation.num_beams=2",
                   "--model.init_args.generation.max_new_tokens=3", "--trainer.limit_test_batches=1",
                   f"--run_dir={tmp_path / 'test'}", "--wandb.mode=disabled"])
    decoding = json.loads((tmp_path / "test" / "test_metrics.json").read_text())["decoding"]
    assert decoding["num_beams"] == 2 and decoding["max_new_tokens"] == 3

    out = tmp_path / "predict"
    capsys.readouterr()
    build_cli(["predict", "--config", str(run / "config.yaml"), f"--ckpt_path={ckpt}",
               "--data=hilmd.data.ClipFolderDataModule", f"--data.path={clips}", "--data.video_size=32",
               "--data.hr_size=64", f"--run_dir={out}", "--wandb.mode=disabled"])
    printed = capsys.readouterr().out
    assert printed.count("caption:") == 2 and printed.count("box:") == 2
    preds = json.loads((out / "predictions.json").read_text())
    assert [Path(p["source"]).name for p in preds] == ["clip_a", "clip_b.gif"]
    for p in preds:
        assert p["boxes"] is not None and len(p["boxes"]) == 4  # (in [0, 1]: generate clamps them)
        pic = cv2.imread(p["picture"])
        # the picture is the full-resolution HR frame (keyframe / last frame) with a caption band under it
        ref = cv2.imread(str(src / next(f.name for f in src.iterdir() if f.suffix == ".png")))
        width = ref.shape[1] if Path(p["source"]).is_dir() else cv2.VideoCapture(p["source"]).read()[1].shape[1]
        assert pic.shape[1] == width and pic.shape[0] > (ref.shape[0] if Path(p["source"]).is_dir() else 0)
