"""ShikraRDDataModule (square padding, box text) and TrajectoryQADataModule (waypoints as text)."""

import json

import numpy as np
import pytest

from hilmd.batch import check_batch
from hilmd.data import ShikraRDDataModule, TrajectoryQADataModule
from hilmd.data.shikra import fill_boxes, normalize_box, pad_to_square
from hilmd.data.testing import tiny_text_processor
from hilmd.data.trajectory import format_waypoints, parse_waypoints


def test_shikra_padding_and_box_text():
    img = np.zeros((50, 100, 3), np.uint8)
    sq = pad_to_square(img)
    assert sq.shape == (100, 100, 3) and (sq[:25] == 255).all() and (sq[25:75] == 0).all()
    assert normalize_box([10, 0, 60, 50], 100, 50) == pytest.approx([0.1, 0.25, 0.6, 0.75])
    assert normalize_box([0, 10, 50, 60], 50, 100) == pytest.approx([0.25, 0.1, 0.75, 0.6])
    boxes = [[0.12, 0.34, 0.56, 0.78], [0.1, 0.2, 0.3, 0.4]]
    assert fill_boxes("the <ph_st>man<ph_ed> and <ph_st>dogs<ph_ed>.", [[0], [0, 1]], boxes, "x") == \
        "the man[0.120,0.340,0.560,0.780] and dogs[0.120,0.340,0.560,0.780;0.100,0.200,0.300,0.400]."
    with pytest.raises(ValueError, match="2 marked phrases but 1 box lists"):
        fill_boxes("<ph_st>a<ph_ed> <ph_st>b<ph_ed>", [[0]], boxes, "f: line 3")


def test_shikra_datamodule(tmp_path):
    dm = ShikraRDDataModule(str(tmp_path / "rd" / "rd.jsonl"), synthetic={"samples": 10, "seed": 0},
                            video_size=16, num_frames=5, hr_size=32, batch_size=4, shuffle=False)
    dm.text_processor = tiny_text_processor(2)
    dm.setup("fit")
    assert len(dm.datasets["train"]) == 8 and len(dm.datasets["val"]) == 1
    b = next(iter(dm.train_dataloader()))
    check_batch(b)
    assert b["video"].shape == (4, 5, 3, 16, 16) and b["hr"].shape == (4, 1, 3, 32, 32)
    assert (b["video"][:, 0] == b["video"][:, -1]).all()
    line = json.loads((tmp_path / "rd" / "rd.jsonl").read_text().splitlines()[0])
    assert "[" in b["caption"][0] and "<ph_st>" not in b["caption"][0] and "<ph_st>" not in b["prompt"][0]
    import cv2

    h, w = cv2.imread(str(tmp_path / "rd" / line["img_path"])).shape[:2]
    assert b["box"][0].tolist() == pytest.approx(normalize_box(line["boxes"][1], w, h), abs=1e-6)
    assert b["has_box"].all()


def test_waypoint_text():
    t = format_waypoints([[0.0, 4.123], [-0.5, 8.0]])
    assert t == "(0.00, 4.12), (-0.50, 8.00)"
    assert parse_waypoints(t, 2) == [[0.0, 4.12], [-0.5, 8.0]]
    assert parse_waypoints("(1.0, 2.0)", 2) is None


def test_trajectory_from_synthetic(tmp_path):
    dm = TrajectoryQADataModule(str(tmp_path / "raw"), synthetic={"clips": 10, "seed": 0, "width": 96, "height": 64},
                                video_size=16, hr_size=32, batch_size=3, shuffle=False)
    dm.text_processor = tiny_text_processor(2)
    dm.setup("fit")
    b = next(iter(dm.train_dataloader()))
    check_batch(b)
    assert not b["has_box"].any() and b["prompt"][0] == "What are the future trajectories of the ego-car?"
    lines = {json.loads(x)["index"]: json.loads(x) for x in (tmp_path / "raw" / "synthetic_scenes.jsonl").read_text().splitlines()}
    for i, cap in zip(b["id"], b["caption"]):
        assert np.allclose(parse_waypoints(cap, 6), lines[i]["ego"]["future"], atol=0.0051)


def test_trajectory_user_file_with_frames(tmp_path):
    import cv2

    for k in range(4):
        cv2.imwrite(str(tmp_path / f"f{k}.png"), np.full((20, 30, 3), 60 * k, np.uint8))
    s = {"id": "scene-1_3", "frames": [f"f{k}.png" for k in range(4)], "waypoints": [[0, k + 1.0] for k in range(6)]}
    bad = {"id": "scene-1_4", "frames": ["f0.png"], "waypoints": [[0, 1.0]]}
    for split in ("train", "val", "test"):
        (tmp_path / f"{split}.json").write_text(json.dumps({"samples": [s, bad]}))
    with pytest.raises(ValueError, match=r"sample #1 \(id 'scene-1_4'\): 1 waypoints, 6 needed"):
        TrajectoryQADataModule(traj_dir=str(tmp_path), video_size=8, hr_size=16).setup("fit")
    dm = TrajectoryQADataModule(traj_dir=str(tmp_path), video_size=8, hr_size=16, on_bad_sample="skip", batch_size=2)
    dm.text_processor = tiny_text_processor(2)
    dm.setup("fit")
    assert dm.skip_counts()["train"] == {"too_few_waypoints": 1}
    b = next(iter(dm.train_dataloader()))
    check_batch(b)
    assert b["video"].shape == (1, 5, 3, 8, 8)
    assert b["hr"][0, 0].mean().item() == pytest.approx(180 / 255, abs=1e-3)  # the last frame


def test_shikra_synthetic_settings_from_the_command_line(tmp_path):
    from hilmd.data.shikra import ShikraRDDataModule

    dm = ShikraRDDataModule(str(tmp_path / "rd" / "rd.jsonl"), synthetic={"samples": "6", "seed": "1"})
    dm.prepare_data()                                                  # '6' as the command line gives it
    assert len((tmp_path / "rd" / "rd.jsonl").read_text().splitlines()) == 6
    for bad, msg in (({"samples": "six"}, r"synthetic\.samples: expected int, got 'six'"),
                     ({"sample": 6}, r"unknown setting\(s\) sample; expected samples, seed")):
        with pytest.raises(ValueError, match=msg):
            ShikraRDDataModule(str(tmp_path / "x" / "rd.jsonl"), synthetic=bad).prepare_data()
