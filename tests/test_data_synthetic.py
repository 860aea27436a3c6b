"""The synthetic DRAMA-format benchmark: layout, determinism, and the scene logic of DESIGN §4."""

import hashlib
import json
from pathlib import Path

import cv2
import numpy as np
import pytest

from hilmd.data.drama import DEFAULT_SUGGESTIONS, build_rolisp
from hilmd.data.synthetic import GenConfig, _iou, generate

CFG = dict(width=256, height=160, frames=6)
SYN = dict(clips=60, seed=7, invalid_fraction=0.12)


def _hashes(root: Path) -> dict:
    return {str(p.relative_to(root)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(root.rglob("*")) if p.is_file() and p.name != "synthetic_config.json"}


@pytest.fixture(scope="module")
def synth(tmp_path_factory):
    root = tmp_path_factory.mktemp("synth") / "raw"
    info = generate(root, GenConfig(**SYN, **CFG), progress=False)
    lines = [json.loads(x) for x in (root / "synthetic_scenes.jsonl").read_text().splitlines()]
    return root, info, lines


def test_layout_and_raw_records(synth):
    root, info, lines = synth
    recs = json.loads((root / "integrated_output_v2.json").read_text())
    assert len(recs) == len(lines) == 60
    keys = {"s3_fileUrl", "s3_instructionReference", "Risk", "Caption", "geometry", "Agent-classifier",
            "Intention of Ego-vehicle", "Suggestions (to the ego car)"}
    n_str = n_shuffled = 0
    for r, line in zip(recs, lines):
        assert set(r) == keys
        rel = r["s3_fileUrl"].split("/combined/", 1)[1]
        assert "/combined" + line["image_id"] == "/combined/" + rel
        kf = root / "combined" / rel
        if line["invalid"] == "missing_keyframe":
            assert not kf.exists()
            continue
        img = cv2.imread(str(kf))
        assert img.shape == (160, 256, 3)
        cap = cv2.VideoCapture(str(kf.parent / "movie.gif"))
        frames = []
        while True:
            ok, f = cap.read()
            if not ok:
                break
            frames.append(f)
        assert len(frames) == 6 and frames[0].shape == (80, 128, 3)
        if line["invalid"] in ("risk_no", "no_geometry"):
            assert r["geometry"] == []
            continue
        g = r["geometry"]
        assert len(g) == 4
        pts = np.array([[float(p[0]), float(p[1])] for p in g])
        assert np.allclose([pts[:, 0].min(), pts[:, 1].min(), pts[:, 0].max(), pts[:, 1].max()], line["risk_box"], atol=0.01)
        n_str += isinstance(g[0][0], str)
        ordered = np.allclose(pts[0], [pts[:, 0].min(), pts[:, 1].max()]) and np.allclose(pts[2], [pts[:, 0].max(), pts[:, 1].min()])
        n_shuffled += not ordered
    assert n_str >= 3 and n_shuffled >= 3
    assert info["invalid"] == sum(1 for line in lines if line["invalid"]) >= 1
    # the records marked "Risk: No" are exactly the scenes generated as risk_no
    assert sum(1 for r in recs if r["Risk"] == "No") == sum(1 for line in lines if line["invalid"] == "risk_no")
    assert info["mb"] < 15


def test_deterministic_per_seed(tmp_path):
    a = tmp_path / "a"
    generate(a, GenConfig(clips=5, seed=3, **CFG), progress=False)
    b = tmp_path / "b"
    generate(b, GenConfig(clips=5, seed=3, **CFG), progress=False)
    c = tmp_path / "c"
    generate(c, GenConfig(clips=5, seed=4, **CFG), progress=False)
    ha, hb, hc = _hashes(a), _hashes(b), _hashes(c)
    assert ha == hb and len(ha) >= 10
    assert ha["integrated_output_v2.json"] != hc["integrated_output_v2.json"]


def _clip(b, w=256, h=160):
    return [min(max(b[0], 0), w), min(max(b[1], 0), h), min(max(b[2], 0), w), min(max(b[3], 0), h)]


def test_risk_moves_and_first_frame_misses_last_box(synth):
    _, _, lines = synth
    ious = []
    for line in lines:
        assert sum(a["risk"] for a in line["agents"]) == 1
        assert 3 <= len(line["agents"]) <= 8
        first = line["risk_box_first"]
        iou = 0.0 if first is None else _iou(_clip(first), _clip(line["risk_box"]))
        ious.append(iou)
    assert max(ious) < 0.5, "the first frame's position must miss the last-frame box"
    assert np.mean(ious) < 0.3


def test_look_alike_distractors_differ_only_by_motion(synth):
    _, _, lines = synth
    checked = 0
    for line in lines:
        sc = line["scenario"]
        if sc not in ("ped_cross", "cyclist_cross", "cut_in", "lead_brake", "lead_away"):
            continue
        risk = next(a for a in line["agents"] if a["risk"])
        twins = [a for a in line["agents"] if not a["risk"] and (a["kind"], a["subtype"], a["color"]) ==
                 (risk["kind"], risk["subtype"], risk["color"])]
        assert twins, f"{sc}: no look-alike distractor"
        twin = twins[0]
        rw, tw = np.array(risk["world"]), np.array(twin["world"])
        ego_z = np.array(line["ego"]["past"])[:, 1]
        if sc in ("ped_cross", "cyclist_cross", "cut_in"):
            # moves towards the ego lane by > 1.5 m; the twin does not move sideways ...
            assert abs(rw[0, 0]) - abs(rw[-1, 0]) > 1.5 and abs(tw[0, 0] - tw[-1, 0]) < 1e-6
            # ... and at the keyframe they stand at mirrored positions: one frame cannot tell them apart
            assert abs(abs(rw[-1, 0]) - abs(tw[-1, 0])) < 0.3
        else:
            d_risk = (rw[-1, 1] - ego_z[-1]) - (rw[0, 1] - ego_z[0])
            d_twin = (tw[-1, 1] - ego_z[-1]) - (tw[0, 1] - ego_z[0])
            assert np.sign(d_risk) == (-1 if sc == "lead_brake" else 1) and np.sign(d_twin) == -np.sign(d_risk)
        checked += 1
    assert checked >= 15


def test_captions_follow_the_scene(synth):
    _, _, lines = synth
    rule = {"cut_in": {"need to halt"}, "lead_brake": {"need to halt"}, "lead_away": {"track the vehicle in front"},
            "ped_cross": {"need to halt", "kindly give way"}, "cones": {"with care, navigate around the important object"},
            "red_light": {"need to halt"}, "start_green": {"begin to drive"}, "speed_up": {"speed up"}}
    for line in lines:
        if line["scenario"] in rule:
            assert DEFAULT_SUGGESTIONS[line["suggestion"].lower()] in rule[line["scenario"]], line["scenario"]
    # the ego's future follows the suggestion: halting scenes end slower than tracking ones
    halt = [np.diff(np.array(x["ego"]["future"])[:, 1])[-1] for x in lines if x["scenario"] in ("cut_in", "lead_brake")]
    track = [np.diff(np.array(x["ego"]["future"])[:, 1])[-1] for x in lines if x["scenario"] == "lead_away"]
    assert halt and track and np.mean(halt) < np.mean(track)


def test_sizes_span_small_to_large(synth):
    _, _, lines = synth
    widths = [(b[2] - b[0]) / 256 for b in (_clip(x["risk_box"]) for x in lines)]
    assert min(widths) < 0.02 and max(widths) > 0.3  # ~5 px of 256 (<1.5 px at 64) up to a third of the frame


def test_through_the_builder(synth, tmp_path):
    root, info, lines = synth
    rep = build_rolisp(root, tmp_path / "rolisp", progress=False, log=None)
    assert sum(rep["dropped"].values()) == info["invalid"]
    kinds = [x["invalid"] for x in lines]
    assert rep["dropped"]["risk_no"] == kinds.count("risk_no")
    assert rep["dropped"]["empty_geometry"] == kinds.count("no_geometry")
    assert rep["dropped"]["missing_keyframe"] == kinds.count("missing_keyframe")
    assert rep["kept"] == 60 - info["invalid"]
    anns = json.loads((tmp_path / "rolisp" / "train.json").read_text())["annotations"]
    by_id = {x["image_id"]: x for x in lines}
    for a in anns:
        line = by_id[a["image_id"]]
        b = _clip(line["risk_box"])
        assert a["boxes"] == pytest.approx([b[0] / 256, b[1] / 160, b[2] / 256, b[3] / 160], abs=6e-4)
        assert a["caption"].startswith("there is ") and ". The ego car " in a["caption"]


def test_risk_box_covers_the_risk_objects_pixels_in_the_keyframe(tmp_path, monkeypatch):
    """The record's box (keyframe pixels) against the pixels the renderer drew for the risk object on
    the last frame and that survive in the written keyframe PNG (not overdrawn by nearer objects)."""
    import hilmd.data.synthetic as syn

    drawn: dict[int, list] = {}   # clip -> [(mask of changed pixels, image right after)]
    state = {"clip": None, "last": False}
    render, draw, make = syn.render_frame, syn.draw_agent, syn.make_clip

    def make_clip(cfg, i):
        state["clip"] = i
        drawn[i] = []
        return make(cfg, i)

    def render_frame(scene, cam, base, t, frame_idx):
        state["last"], state["scene"] = frame_idx == cfg.frames - 1, scene
        return render(scene, cam, base, t, frame_idx)

    def in_risk_box(a) -> bool:
        """The risk object; in a row of cones, every cone of the row (the box is the row's)."""
        scene = state["scene"]
        return a.risk or (scene.scenario == "cones" and a.kind == "cone" and a.motion == "static"
                          and abs(a.x0) < syn.LANE_W and abs(a.z0 - scene.agents[0].z0) < 3.0)

    def draw_agent(img, a, box, phase):
        before = img.copy()
        draw(img, a, box, phase)
        if state["last"] and in_risk_box(a):
            drawn[state["clip"]].append(((img != before).any(-1), img.copy()))

    monkeypatch.setattr(syn, "make_clip", make_clip)
    monkeypatch.setattr(syn, "render_frame", render_frame)
    monkeypatch.setattr(syn, "draw_agent", draw_agent)
    cfg = GenConfig(clips=16, seed=3, invalid_fraction=0.0, **CFG)
    root = tmp_path / "raw"
    generate(root, cfg, progress=False)
    recs = json.loads((root / "integrated_output_v2.json").read_text())
    TOL = 2.0  # px: anti-aliased edges (cv2.LINE_AA) reach up to ~1.5 px past the geometric box
    checked = 0
    for i, r in enumerate(recs):
        assert drawn[i], f"clip {i}: the risk object was not drawn on the last frame"
        pts = np.array([[float(p[0]), float(p[1])] for p in r["geometry"]])
        x1, y1, x2, y2 = pts[:, 0].min(), pts[:, 1].min(), pts[:, 0].max(), pts[:, 1].max()
        png = cv2.imread(str(root / "combined" / r["s3_fileUrl"].split("/combined/", 1)[1]), cv2.IMREAD_COLOR)
        visible = np.zeros(png.shape[:2], bool)
        every = np.zeros(png.shape[:2], bool)
        for mask, after in drawn[i]:
            every |= mask
            visible |= mask & (png == after).all(-1)
        assert visible.sum() >= 2, f"clip {i}: no pixel of the risk object survives in the keyframe"
        ys, xs = np.nonzero(visible)
        # every visible pixel of the risk object (its centre, OpenCV's convention) lies inside the box,
        assert xs.min() >= x1 - TOL and xs.max() <= x2 + TOL, (i, (x1, x2), (xs.min(), xs.max()))
        assert ys.min() >= y1 - TOL and ys.max() <= y2 + TOL, (i, (y1, y2), (ys.min(), ys.max()))
        # and the box is the object's: the drawn pixels reach each of its edges (clipped to the image)
        ys, xs = np.nonzero(every)
        drawn_box = [xs.min(), ys.min(), xs.max(), ys.max()]
        clipped = [max(x1, 0), max(y1, 0), min(x2, png.shape[1] - 1), min(y2, png.shape[0] - 1)]
        assert np.abs(np.subtract(drawn_box, clipped)).max() <= TOL, (i, r["Agent-classifier"], drawn_box, clipped)
        checked += 1
    assert checked == 16
