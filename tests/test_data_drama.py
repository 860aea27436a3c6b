"""build-rolisp on the hand-made raw DRAMA sample, ROLISP stats, and the official file's format."""

import importlib.util
import json
import subprocess
import sys
from pathlib import Path

import pytest
from conftest import shared_path

from hilmd.data.drama import DramaFormatError, build_rolisp, clean_risk_sentence
from hilmd.data.rolisp import load_rolisp, stats

REPO = Path(__file__).resolve().parents[1]
FIXTURE = REPO / "tests" / "fixtures" / "drama_raw"
OFFICIAL_VAL = shared_path("data", "drama-rolisp", "val.json")
needs_official = pytest.mark.skipif(not OFFICIAL_VAL.is_file(), reason=f"{OFFICIAL_VAL} absent ($HILMD_SHARED or ../shared)")


def _make_media():
    spec = importlib.util.spec_from_file_location("make_media", FIXTURE / "make_media.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod.make_media


@pytest.fixture
def raw(tmp_path):
    return _make_media()(tmp_path / "raw")


HALT, GIVE, TRACK = "need to halt", "kindly give way", "track the vehicle in front"
NAV, CAUT = "with care, navigate around the important object", "remain cautious of the identified risk object"
S, R, LEFT = "may move straight ahead", "may make a right turn", "may move to the left"
EXPECTED = {  # split -> [(image_id, caption, boxes)] in file order
    "train": [
        ("/2020-0101-000001/000010/frame_000010.png", f"there is red truck slowing down in the ego lane. The ego car {S}. Please {HALT}.", [0.25, 0.2, 0.625, 0.8]),
        ("/2020-0101-000001/000030/frame_000030.png", f"there is pedestrian wearing black shirt crossing the road. The ego car {S}. Please {GIVE}.", [0.135, 0.1, 0.385, 0.9]),
        ("/2020-0101-000001/000050/frame_000050.png", f"there is silver van driving away from the ego car in the ego lane. The ego car {S}. Please {TRACK}.", [0.5, 0.1, 0.833, 0.5]),
        ("/2020-0101-000002/000070/frame_000070.png", f"there is row of orangeandgreen traffic cones of them in front of the ego car. The ego car {LEFT}. Please {NAV}.", [0.0, 0.667, 0.208, 1.0]),
        ("/titan/clip_7_000120/frame_000120.png", f"cyclist is riding in the ego lane ahead. The ego car {S}. Please {CAUT}.", [0.125, 0.333, 0.375, 0.833]),
        ("/2020-0101-000002/000090/frame_000090.png", f"there is white suv stopped in front of the ego car because of red traffic light. The ego car {S}. Please {HALT}.", [0.217, 0.175, 0.625, 0.675]),
        ("/2020-0101-000002/000100/frame_000100.png", f"there is blue sedan starting to move. The ego car {S}. Please begin to drive.", [0.0, 0.0, 1.0, 1.0]),
    ],
    "val": [
        ("/2020-0101-000003/000110/frame_000110.png", f"there is green car accelerating away. The ego car {S}. Please speed up.", [0.417, 0.4, 0.583, 0.6]),
    ],
    "test": [
        ("/2020-0101-000003/000120/frame_000120.png", f"there is pedestrian crossing the street on the right side. The ego car {R}. Please {GIVE}.", [0.75, 0.333, 0.917, 0.833]),
        ("/titan/clip_9_000300/frame_000300.png", f"there is black bus driving in the ego lane. The ego car {S}. Please {HALT}.", [0.5, 0.111, 0.914, 0.972]),
    ],
}


def test_clean_risk_sentence():
    assert clean_risk_sentence("There is a white SUV (2-door) turning; orange-and-green cones at 3 m.") == \
        "there is white suv turning orangeandgreen cones at"
    assert clean_risk_sentence("The ego car's lane") == "the ego cars lane"


def test_build_rolisp_hand_made(raw, tmp_path, capsys):
    out = tmp_path / "rolisp"
    rep = build_rolisp(raw, out, progress=False)
    assert rep["records"] == 15
    assert rep["dropped"] == {"risk_no": 1, "caption_na": 1, "empty_geometry": 1, "missing_keyframe": 1,
                              "zero_area_box": 1}
    assert rep["splits"] == {"train": 7, "val": 1, "test": 2}
    printed = capsys.readouterr().out
    assert "dropped      1  missing_keyframe" in printed and "train 7, val 1, test 2" in printed
    for split, rows in EXPECTED.items():
        data = json.loads((out / f"{split}.json").read_text())
        assert set(data) == {"annotations", "images", "type", "info", "licenses"}
        assert (data["type"], data["info"], data["licenses"]) == ("captions", "dummy", "dummy")
        anns = data["annotations"]
        assert [a["id"] for a in anns] == list(range(len(rows)))
        assert [(a["image_id"], a["caption"]) for a in anns] == [(r[0], r[1]) for r in rows]
        for a, r in zip(anns, rows):
            assert a["boxes"] == pytest.approx(r[2], abs=1e-9), a["image_id"]
            assert (a["width"], a["height"]) == ((64, 36) if "titan" in a["image_id"] else (48, 30))
            assert list(a) == ["image_id", "caption", "id", "width", "height", "boxes"]
        assert data["images"] == [{"id": r[0], "file_name": r[0]} for r in rows]


def test_unmapped_answer_is_an_error_unless_mapped(raw, tmp_path):
    p = raw / "integrated_output_v2.json"
    recs = json.loads(p.read_text())
    recs[4]["Intention of Ego-vehicle"] = "Reverse slowly"
    p.write_text(json.dumps(recs))
    with pytest.raises(DramaFormatError, match=r"record #4 .*'Reverse slowly'"):
        build_rolisp(raw, tmp_path / "o1", progress=False, log=None)
    m = tmp_path / "map.json"
    m.write_text(json.dumps({"reverse slowly": "may move straight ahead"}))
    build_rolisp(raw, tmp_path / "o2", intention_map=str(m), progress=False, log=None)
    recs[4]["Intention of Ego-vehicle"] = "Straight"
    recs[0]["Suggestions (to the ego car)"] = "Honk"
    p.write_text(json.dumps(recs))
    with pytest.raises(DramaFormatError, match=r"record #0 .*'Honk'"):
        build_rolisp(raw, tmp_path / "o3", progress=False, log=None)


def test_paraphrases(raw, tmp_path):
    para = tmp_path / "para.json"
    para.write_text(json.dumps({HALT: ["must stop now", "has to brake"], S: ["keeps going straight"]}))
    rep = build_rolisp(raw, tmp_path / "p", paraphrases=str(para), seed=3, progress=False, log=None)
    anns = json.loads((tmp_path / "p" / "train.json").read_text())["annotations"]
    assert anns[0]["caption"].startswith("there is red truck slowing down in the ego lane. The ego car keeps going straight. Please ")
    assert anns[0]["caption"].split("Please ")[1][:-1] in ("must stop now", "has to brake")
    assert rep["phrases_without_paraphrases"][GIVE] == 2  # kept canonical, reported
    again = build_rolisp(raw, tmp_path / "p2", paraphrases=str(para), seed=3, progress=False, log=None)
    assert again["splits"] == rep["splits"]
    assert (tmp_path / "p" / "train.json").read_text() == (tmp_path / "p2" / "train.json").read_text()


def test_cli_build_and_stats(raw, tmp_path):
    out = tmp_path / "cli"
    r = subprocess.run([sys.executable, "-m", "hilmd.data.drama", "build-rolisp", "--drama-root", str(raw),
                        "--out", str(out), "--no-progress"], capture_output=True, text=True, cwd=REPO)
    assert r.returncode == 0, r.stderr
    assert "dropped      1  risk_no" in r.stdout
    r = subprocess.run([sys.executable, "-m", "hilmd.data.rolisp", "stats", str(out / "train.json"),
                        "--size-bins", "0.1", "0.21"], capture_output=True, text=True, cwd=REPO)
    assert r.returncode == 0, r.stderr
    s = json.loads(r.stdout)
    assert list(s) == ["annotations", "images", "resolutions", "size_bins", "intentions", "suggestions"]
    assert s["annotations"] == 7 and s["resolutions"] == {"48x30": 6, "64x36": 1}
    # areas: .225, .2, .133, .069, .125, .204, 1.0 -> small < .1 <= medium < .21 <= large
    assert s["size_bins"] == {"thresholds": [0.1, 0.21], "counts": {"small": 1, "medium": 4, "large": 2}}
    assert s["intentions"] == {S: 6, LEFT: 1}
    assert s["suggestions"][HALT] == 2


@needs_official
def test_stats_on_official_val():
    s = stats(load_rolisp(OFFICIAL_VAL))
    assert s["annotations"] == 2544 and s["images"] == 2544
    assert s["resolutions"] == {"1920x1208": 1901, "2704x1520": 643}
    assert s["size_bins"]["thresholds"] == pytest.approx([0.001024, 0.009216])
    assert sum(s["size_bins"]["counts"].values()) == 2544
    assert set(s["intentions"]) == {S, R, LEFT}
    assert len(s["suggestions"]) == 7 and "<unparsed>" not in s["suggestions"]


@needs_official
def test_builder_output_has_the_official_keys_and_types(raw, tmp_path):
    build_rolisp(raw, tmp_path / "o", progress=False, log=None)
    ours = json.loads((tmp_path / "o" / "train.json").read_text())
    off = json.loads(OFFICIAL_VAL.read_text())

    def shape(d):
        if isinstance(d, dict):
            return {k: shape(v) for k, v in d.items()}
        if isinstance(d, list):
            return [shape(d[0])] if d else []
        return type(d).__name__

    o, t = shape(off), shape(ours)
    assert o["annotations"][0] == {**t["annotations"][0], "boxes": ["float"]}
    assert set(ours["annotations"][0]) == set(off["annotations"][0])
    assert o["images"] == t["images"] and o["type"] == t["type"] == "str"
    assert all(isinstance(v, float) for a in ours["annotations"] for v in a["boxes"] if v not in (0, 1))
