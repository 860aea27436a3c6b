"""Every reader of a user's file names the file (and the record) on bad encoding or bad structure;
a ROLISP folder built from a raw file that changed since is rebuilt; predict on clips can skip a
bad clip and names it."""

from __future__ import annotations

import json
import re
import shutil
import types
from pathlib import Path

import pytest
from data_helpers import raw_fixtures

from hilmd.data import DramaRolispDataModule
from hilmd.data.drama import DramaFormatError, build_rolisp
from hilmd.data.rolisp import RolispFormatError, load_rolisp
from hilmd.data.rolisp import main as rolisp_main
from hilmd.evaluation.cli import main as evaluate_main

SYN = {"clips": 12, "seed": 3, "width": 96, "height": 64, "frames": 5, "invalid_fraction": 0.0}
LATIN1 = 'caf\xe9'.encode("latin-1")

pristine, root = raw_fixtures(SYN, "readers")


def _write(path: Path, data) -> Path:
    path.write_text(json.dumps(data))
    return path


@pytest.mark.parametrize("annotations, predictions, named, record", [
    ([1, "x", None, [2]], [], "a.json", r"annotation #0 is not an object"),
    ([{"id": 0, "caption": "a b.", "boxes": [0.1, 0.1, 0.2, 0.2]}, 7], [], "a.json", r"annotation #1 is not an object"),
    ([{"id": 0, "caption": "a b.", "boxes": [0.1, 0.1, 0.2, 0.2]}], [3], "p.json", r"prediction #0 is not an object"),
    ([{"id": 0, "caption": "a b.", "boxes": [0.1, 0.1, 0.2, 0.2]}], [{"id": [1]}], "p.json",
     r"prediction #0: ids must be int or str"),
    ([{"id": 0, "caption": "a b.", "boxes": [0.1, 0.1, 0.2, 0.2]}], [{"id": 0, "caption": 5, "boxes": None}],
     "p.json", r"prediction id 0: caption must be a string"),
])
def test_evaluate_on_garbage_names_the_file_and_the_record(tmp_path, capsys, annotations, predictions, named, record):
    a, p = _write(tmp_path / "a.json", annotations), _write(tmp_path / "p.json", predictions)
    assert evaluate_main(["--annotations", str(a), "--predictions", str(p), "--metrics", "bleu", "iou"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith(f"error: {tmp_path / named}: ") and re.search(record, err), err


def test_a_non_utf8_rolisp_file_is_named_by_the_loader_the_datamodule_and_stats(root, capsys):
    val = root / "rolisp" / "val.json"
    val.write_bytes(val.read_bytes().replace(b"The ego car", b"The " + LATIN1 + b" car", 1))
    with pytest.raises(RolispFormatError, match=rf"{val}: not UTF-8 text \(byte \d+"):
        load_rolisp(val)
    dm = DramaRolispDataModule(str(root), video_size=16, hr_size=32, batch_size=2)
    with pytest.raises(RolispFormatError, match=rf"{val}: not UTF-8 text"):
        dm.setup("validate")
    assert rolisp_main(["stats", str(val)]) == 2
    assert f"error: {val}: not UTF-8 text" in capsys.readouterr().err


def test_a_non_utf8_raw_drama_file_is_named_when_building(root, tmp_path):
    raw = root / "integrated_output_v2.json"
    raw.write_bytes(raw.read_bytes().replace(b"Caption", b"Capt" + LATIN1, 1))
    with pytest.raises(DramaFormatError, match=rf"{raw}: not UTF-8 text \(byte \d+: invalid"):
        build_rolisp(root, tmp_path / "out", progress=False)
    shutil.rmtree(root / "rolisp")
    with pytest.raises(DramaFormatError, match=rf"{raw}: not UTF-8 text"):
        DramaRolispDataModule(str(root)).prepare_data()


def test_a_bad_config_file_is_named_before_jsonargparse_reads_it(tmp_path):
    from hilmd.cli import build_cli

    bad = tmp_path / "bad.yaml"
    bad.write_bytes(b"model:\n  x: " + LATIN1 + b"\n")
    with pytest.raises(SystemExit, match=rf"error: {bad}: not UTF-8 text \(byte 15"):
        build_cli(["fit", "--config", str(bad)])
    bad.write_text("model:\n  x: [1, 2\n")
    with pytest.raises(SystemExit, match=rf"error: {bad}: malformed YAML at line 3"):
        build_cli(["fit", f"--trainer={bad}"])


def test_the_rolisp_cache_rebuilds_when_its_raw_file_changes(root, capsys):
    raw = root / "integrated_output_v2.json"
    good = raw.read_bytes()
    shutil.rmtree(root / "rolisp")
    raw.write_text("[]")                                  # an empty raw file builds empty splits
    dm = DramaRolispDataModule(str(root), video_size=16, hr_size=32, batch_size=2)
    dm.prepare_data()
    assert json.loads((root / "rolisp" / "val.json").read_text())["annotations"] == []
    raw.write_bytes(good)                                 # fixed: the cache is stale, rebuilt
    capsys.readouterr()
    DramaRolispDataModule(str(root), video_size=16, hr_size=32, batch_size=2).prepare_data()
    assert "was built from another integrated_output_v2.json (size differs, sha256 differs): rebuilding" \
        in capsys.readouterr().err
    n = sum(len(json.loads((root / "rolisp" / f"{s}.json").read_text())["annotations"]) for s in ("train", "val", "test"))
    assert n == SYN["clips"]
    before = (root / "rolisp" / "val.json").stat().st_mtime_ns
    DramaRolispDataModule(str(root), video_size=16, hr_size=32, batch_size=2).prepare_data()   # current: kept
    assert (root / "rolisp" / "val.json").stat().st_mtime_ns == before


def _clip_folder(root: Path, tmp_path: Path) -> Path:
    src = next((root / "combined").rglob("movie.gif")).parent
    clips = tmp_path / "clips"
    shutil.copytree(src, clips / "a_good")
    (clips / "b_bad.gif").write_bytes(b"GIF89a garbage" * 10)
    shutil.copyfile(src / "movie.gif", clips / "c_good.gif")
    return clips


def test_predict_clips_skip_a_bad_clip_and_record_it(root, tmp_path):
    from hilmd.data import ClipFolderDataModule
    from hilmd.data.frames import FrameError
    from hilmd.data.testing import tiny_text_processor

    clips = _clip_folder(root, tmp_path)
    dm = ClipFolderDataModule(str(clips), video_size=16, hr_size=32, on_bad_sample="skip")
    dm.text_processor = tiny_text_processor(num_visual_tokens=2)
    dm.setup("predict")
    assert [Path(s["source"]).name for s in dm.samples()] == ["a_good", "c_good.gif"]
    assert len([b for b in dm.predict_dataloader()]) == 2
    dm.trainer = types.SimpleNamespace(global_rank=0, default_root_dir=str(tmp_path / "run"))
    dm._write_skips()
    record = json.loads((tmp_path / "run" / "skips.json").read_text())
    assert record["skipped_files"] == [str(clips / "b_bad.gif")]
    assert record["setup"]["test"]["counts"] == {"unreadable_clip": 1}
    strict = ClipFolderDataModule(str(clips), video_size=16, hr_size=32)   # the default: stop, naming it
    strict.text_processor = dm.text_processor
    strict.setup("predict")
    with pytest.raises(FrameError, match=r"b_bad\.gif"):
        list(strict.predict_dataloader())
