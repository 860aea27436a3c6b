"""Each bad input gets a clear error naming the file and the record, or a counted skip."""

import json

import pytest
from data_helpers import raw_fixtures

from hilmd.data import DramaRolispDataModule
from hilmd.data.frames import FrameError
from hilmd.data.rolisp import RolispFormatError, Skipped, load_rolisp
from hilmd.data.testing import tiny_text_processor

SYN = {"clips": 12, "seed": 2, "width": 96, "height": 64, "frames": 5, "invalid_fraction": 0.0}


pristine, root = raw_fixtures(SYN, "bad")


def _dm(root, mode="error"):
    dm = DramaRolispDataModule(str(root), video_size=16, hr_size=32, batch_size=3, on_bad_sample=mode, shuffle=False)
    dm.text_processor = tiny_text_processor(num_visual_tokens=2)
    return dm


def _val(root):
    p = root / "rolisp" / "val.json"
    return p, json.loads(p.read_text())


def _edit(root, fn):
    p, d = _val(root)
    fn(d["annotations"])
    p.write_text(json.dumps(d))
    return p


CASES = {
    "empty_caption": (lambda a: a[0].update(caption="  "), r"annotation #0 \(id 0.*empty caption"),
    "zero_area_box": (lambda a: a[1].update(boxes=[0.2, 0.3, 0.2, 0.5]), r"annotation #1 \(id 1.*zero area"),
    "box_outside_image": (lambda a: a[0].update(boxes=[0.2, 0.3, 1.4, 0.5]), r"annotation #0 \(id 0.*outside the image"),
    "duplicate_id": (lambda a: a[1].update(id=0), r"annotation #1 repeats id 0 of annotation #0"),
}


@pytest.mark.parametrize("reason", list(CASES))
def test_bad_annotation_error_or_counted_skip(root, reason, capsys):
    fn, msg = CASES[reason]
    p = _edit(root, fn)
    n = len(json.loads(p.read_text())["annotations"])
    with pytest.raises(RolispFormatError, match=msg) as e:
        _dm(root).setup("validate")
    assert str(p) in str(e.value)
    dm = _dm(root, "skip")
    dm.setup("validate")
    assert dm.skip_counts()["val"] == {reason: 1}
    assert len(dm.datasets["val"]) == n - 1
    assert f"skipped 1 samples ({reason}: 1)" in capsys.readouterr().err
    for b in dm.val_dataloader():
        assert len(b["id"]) >= 1


def test_malformed_json_is_an_error_naming_the_file(root):
    p, _ = _val(root)
    p.write_text('{"annotations": [{"image_id": "x", ')
    for mode in ("error", "skip"):
        with pytest.raises(RolispFormatError, match=r"val\.json: malformed JSON at line 1"):
            _dm(root, mode).setup("validate")
    with pytest.raises(RolispFormatError, match="malformed JSON"):
        load_rolisp(p, "skip", Skipped())


def _first_val_files(root):
    _, d = _val(root)
    a = d["annotations"][0]
    kf = root / "combined" / a["image_id"].lstrip("/")
    return a, kf, kf.parent / "movie.gif"


def test_missing_keyframe(root):
    a, kf, _ = _first_val_files(root)
    kf.unlink()
    with pytest.raises(FrameError, match=rf"missing keyframe .*{kf.name} \(annotation 0\)"):
        _dm(root).setup("validate")
    dm = _dm(root, "skip")
    dm.setup("validate")
    assert dm.skip_counts()["val"] == {"missing_keyframe": 1}


def test_missing_video(root):
    a, _, vid = _first_val_files(root)
    vid.unlink()
    with pytest.raises(FrameError, match=r"no movie\.\* next to .*\(annotation 0\)"):
        _dm(root).setup("validate")
    dm = _dm(root, "skip")
    dm.setup("validate")
    assert dm.skip_counts()["val"] == {"missing_video": 1}


def test_unreadable_keyframe(root):
    a, kf, _ = _first_val_files(root)
    kf.write_bytes(b"not a png at all")
    with pytest.raises(FrameError, match=r"unreadable keyframe .*\(annotation 0\)"):
        _dm(root).setup("validate")
    dm = _dm(root, "skip")
    dm.setup("validate")
    assert dm.skip_counts()["val"] == {"unreadable_keyframe": 1}


def test_unreadable_video_found_at_load_time(root, capsys):
    a, _, vid = _first_val_files(root)
    vid.write_bytes(b"GIF89a garbage" * 10)
    dm = _dm(root)
    dm.setup("validate")  # exists: found when decoded
    with pytest.raises(FrameError, match=rf"unreadable video .*{vid.name}.*\(annotation 0\)"):
        next(iter(dm.val_dataloader()))
    dm = _dm(root, "skip")
    dm.setup("validate")
    with pytest.warns(UserWarning, match=r"skipping sample: .*\(annotation 0\)"):
        ids = [i for b in dm.val_dataloader() for i in b["id"]]
    assert 0 not in ids and len(ids) == len(dm.datasets["val"]) - 1
    assert dm.skip_counts()["load_time"] == 1
    dm.teardown("validate")
    assert "skipped 1 samples whose frames could not be decoded" in capsys.readouterr().err


def test_unmapped_raw_answer_when_building(tmp_path):
    from hilmd.data.synthetic import GenConfig, generate

    r = tmp_path / "raw"
    generate(r, GenConfig(clips=3, seed=0, width=96, height=64, invalid_fraction=0.0), progress=False)
    p = r / "integrated_output_v2.json"
    recs = json.loads(p.read_text())
    recs[2]["Suggestions (to the ego car)"] = "Do a barrel roll"
    p.write_text(json.dumps(recs))
    with pytest.raises(ValueError, match=r"record #2 .*'Do a barrel roll'"):
        DramaRolispDataModule(str(r)).prepare_data()


def test_synthetic_settings_from_the_command_line_are_converted_and_checked(pristine):
    from hilmd.data.synthetic import GenConfig

    # `--data.init_args.synthetic.clips=4000` reaches the data module as the string '4000'
    assert GenConfig.from_settings({"clips": "4000", "max_iou": "0.4"}) == GenConfig(clips=4000, max_iou=0.4)
    with pytest.raises(ValueError, match=r"data\.init_args\.synthetic\.clips: expected int, got '4k'"):
        DramaRolispDataModule(str(pristine), synthetic={**SYN, "clips": "4k"}).prepare_data()
    with pytest.raises(ValueError, match=r"unknown setting\(s\) clipz; the generator's settings are clips, seed"):
        GenConfig.from_settings({"clipz": 3})
    for bad in ({"clips": 2.5}, {"clips": True}, {"video_format": 3}):
        with pytest.raises(ValueError, match="expected"):
            GenConfig.from_settings(bad)


def test_a_benchmark_generated_with_other_settings_is_not_reused(pristine):
    before = (pristine / "integrated_output_v2.json").read_bytes()
    DramaRolispDataModule(str(pristine), synthetic=dict(SYN)).prepare_data()       # the same settings: reused
    # the same numbers as strings (as the command line gives them) are the same settings
    DramaRolispDataModule(str(pristine), synthetic={k: str(v) for k, v in SYN.items()}).prepare_data()
    with pytest.raises(ValueError, match=r"raw holds a synthetic benchmark generated with other settings "
                                         r"\(clips: 12 there, 40 asked for\)"):
        DramaRolispDataModule(str(pristine), synthetic={**SYN, "clips": 40}).prepare_data()
    assert (pristine / "integrated_output_v2.json").read_bytes() == before     # nothing was touched
