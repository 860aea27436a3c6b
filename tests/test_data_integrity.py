"""Bad inputs are errors (or counted skips) naming the file and the record: a truncated GIF, a
DRAMA record without Risk, booleans as coordinates, a non-UTF-8 predictions file, an abbreviated
config key; load-time skips are counted per sample and written to the run's skips.json."""

from __future__ import annotations

import json

import pytest
from data_helpers import raw_fixtures

from hilmd.data import DramaRolispDataModule, ShikraRDDataModule
from hilmd.data.drama import DramaFormatError, build_rolisp
from hilmd.data.frames import ClipLoader, FrameError
from hilmd.data.rolisp import RolispFormatError
from hilmd.data.testing import tiny_text_processor

SYN = {"clips": 12, "seed": 2, "width": 96, "height": 64, "frames": 6, "invalid_fraction": 0.0}


pristine, root = raw_fixtures(SYN, "integrity")


def _first_train_gif(root):
    a = json.loads((root / "rolisp" / "train.json").read_text())["annotations"][0]
    return a, (root / "combined" / a["image_id"].lstrip("/")).parent / "movie.gif"


@pytest.mark.parametrize("keep", [1 / 3, 0.9])
def test_truncated_gif_is_a_bad_sample(root, keep):
    a, gif = _first_train_gif(root)
    data = gif.read_bytes()
    gif.write_bytes(data[: int(len(data) * keep)])   # a third: 2 of 6 frames decode; 90 %: 5, one half garbage
    loader = ClipLoader(video_size=16, num_frames=5, hr_size=32)
    kf = root / "combined" / a["image_id"].lstrip("/")
    with pytest.raises(FrameError, match=rf"truncated video .*{gif.parent.name}/movie.gif.*\(annotation {a['id']}\)"):
        loader.load(kf, gif, a["id"])
    gif.write_bytes(data)
    v, _ = loader.load(kf, gif, a["id"])   # the whole file loads
    assert v.shape == (5, 3, 16, 16)


def test_clip_shorter_than_the_frames_it_must_give(root, tmp_path):
    import cv2
    import numpy as np

    a, gif = _first_train_gif(root)
    avi = tmp_path / "movie.avi"
    w = cv2.VideoWriter(str(avi), cv2.VideoWriter_fourcc(*"MJPG"), 10, (32, 24))
    for k in range(3):
        w.write(np.full((24, 32, 3), 50 * k, np.uint8))
    w.release()
    with pytest.raises(FrameError, match=r"short video .*movie.avi: 3 frames decode, the clip needs 5 "
                                         r"\(annotation 'x'\)"):
        ClipLoader(video_size=16, num_frames=5, hr_size=32).load(None, avi, "x")


def test_skips_counted_per_sample_over_epochs_and_written_to_the_run(root, tmp_path):
    from lightning.pytorch import Trainer

    a, gif = _first_train_gif(root)
    gif.write_bytes(gif.read_bytes()[: gif.stat().st_size // 3])
    dm = DramaRolispDataModule(str(root), video_size=16, hr_size=32, batch_size=4, on_bad_sample="skip")
    dm.text_processor = tiny_text_processor(2)
    dm.trainer = Trainer(default_root_dir=str(tmp_path / "run"), logger=False, enable_checkpointing=False)
    dm.setup("fit")
    loader = dm.train_dataloader()
    n = len(dm.datasets["train"])
    with pytest.warns(UserWarning, match=rf"skipping sample: truncated video .*movie.gif: .*\(annotation {a['id']}\)") as w:
        seen = [[i for b in loader for i in b["id"]] for _ in range(2)]   # two epochs
    assert all(sorted(s) == sorted(set(range(n)) - {a["id"]}) for s in seen)
    assert len([x for x in w if "skipping sample" in str(x.message)]) == 1   # warned once, not per epoch
    assert dm.skip_counts()["load_time"] == 1   # one bad sample, met in both epochs
    dm.teardown("fit")
    rec = json.loads((tmp_path / "run" / "skips.json").read_text())
    assert rec["load_time"] == {"train": [a["id"]], "val": []}
    assert rec["on_bad_sample"] == "skip" and rec["setup"]["train"]["counts"] == {}


def test_decoding_failure_names_the_file_and_the_id(tmp_path):
    import cv2
    import numpy as np

    frames = []
    for k in range(5):
        p = tmp_path / f"f{k}.png"
        cv2.imwrite(str(p), np.full((20, 30, 3), 40, np.uint8))
        frames.append(p)
    loader = ClipLoader(video_size=8, num_frames=5, hr_size=16)
    loader.video_size = 0   # OpenCV refuses to resize to 0x0: cv2.error, not a FrameError
    with pytest.raises(FrameError, match=rf"cannot decode 5 frames from {frames[0]} .*\(annotation 'clip-7'\): error"):
        loader.load(None, None, "clip-7", frames)


def test_drama_record_without_risk_or_with_boolean_coordinates(root, tmp_path):
    p = root / "integrated_output_v2.json"
    recs = json.loads(p.read_text())
    orig = json.dumps(recs)
    del recs[2]["Risk"]
    p.write_text(json.dumps(recs))
    with pytest.raises(DramaFormatError, match=rf"record #2 \({recs[2]['s3_fileUrl']}\): no 'Risk'"):
        build_rolisp(root, tmp_path / "o1", progress=False, log=None)
    recs = json.loads(orig)
    recs[3]["Risk"] = "maybe"
    p.write_text(json.dumps(recs))
    with pytest.raises(DramaFormatError, match=r"record #3 .*'Risk' must be \"Yes\" or \"No\", got 'maybe'"):
        build_rolisp(root, tmp_path / "o2", progress=False, log=None)
    recs = json.loads(orig)
    recs[0]["geometry"] = [[True, 5], [20, 30]]
    p.write_text(json.dumps(recs))
    with pytest.raises(DramaFormatError, match=r"record #0 .*holds booleans"):
        build_rolisp(root, tmp_path / "o3", progress=False, log=None)
    p.write_text(orig)
    assert build_rolisp(root, tmp_path / "o4", progress=False, log=None)["kept"] > 0


def test_shikra_boolean_box_is_refused(tmp_path):
    data = tmp_path / "rd" / "rd.jsonl"
    ShikraRDDataModule(str(data), synthetic={"samples": 10, "seed": 0}).prepare_data()
    lines = data.read_text().splitlines()
    rec = json.loads(lines[2])
    rec["boxes"][0] = [True, 0, 10, 10]
    data.write_text("\n".join([*lines[:2], json.dumps(rec), *lines[3:]]) + "\n")
    with pytest.raises(RolispFormatError, match=r"rd.jsonl: line 3: box \[True, 0, 10, 10\] is not 4 numbers"):
        ShikraRDDataModule(str(data), video_size=16, hr_size=32).setup("fit")


def test_non_utf8_predictions_file_is_named(tmp_path):
    from hilmd.evaluation.cli import main

    ann = tmp_path / "ann.json"
    ann.write_text(json.dumps({"annotations": [{"id": 0, "image_id": "/a", "caption": "a car. The ego car x. Please y.",
                                                "width": 10, "height": 10, "boxes": [0.1, 0.1, 0.5, 0.5]}]}))
    pred = tmp_path / "pred.json"
    pred.write_bytes('[{"id": 0, "image_id": "/a", "caption": "caf\u00e9", "boxes": [0.1, 0.1, 0.5, 0.5]}]'
                     .encode("latin-1"))
    with pytest.raises(SystemExit, match=rf"{pred}: not UTF-8 text \(byte \d+: invalid .*\); the predictions"):
        main(["--annotations", str(ann), "--predictions", str(pred), "--metrics", "iou"])
    pred.write_text("[{")
    with pytest.raises(SystemExit, match=rf"{pred}: malformed JSON at line 1"):
        main(["--annotations", str(ann), "--predictions", str(pred), "--metrics", "iou"])


def test_cli_takes_exact_keys_only(monkeypatch, capsys):
    from run_helpers import ROOT

    from hilmd.cli import build_cli

    monkeypatch.chdir(ROOT)
    base = ["fit", "--config", "configs/hilmd.yaml", "--config", "configs/data/drama.yaml",
            "--config", "configs/scale/smoke.yaml"]
    with pytest.raises(SystemExit):
        build_cli([*base, "--model.init_args.spatial.num_p_adapters=2", "--print_config"])
    assert "num_p_adapters: 2" in capsys.readouterr().out
    for typo in ("--model.init_args.spatial.num_p_adapter=2", "--trainer.max_step=3"):
        with pytest.raises(SystemExit) as e:
            build_cli([*base, typo, "--print_config"])
        assert e.value.code != 0
        assert "num_p_adapters: 2" not in capsys.readouterr().out
