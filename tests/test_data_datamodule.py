"""Synthetic raw data -> builder -> DramaRolispDataModule -> batches of the contract."""

import json
import threading
from pathlib import Path

import pytest
import torch

from hilmd.batch import check_batch
from hilmd.data import DramaRolispDataModule
from hilmd.data.frames import hr_indices, video_indices
from hilmd.data.testing import tiny_text_processor
from hilmd.text import IGNORE_INDEX

SYN = {"clips": 14, "seed": 1, "width": 192, "height": 120, "frames": 6}


@pytest.fixture(scope="module")
def root(tmp_path_factory):
    r = tmp_path_factory.mktemp("dm") / "raw"
    dm = DramaRolispDataModule(str(r), synthetic=SYN, video_size=32, hr_size=64, batch_size=4)
    dm.prepare_data()
    return r


def _dm(root, **kw):
    args = dict(video_size=32, hr_size=64, batch_size=4)
    args.update(kw)
    dm = DramaRolispDataModule(str(root), **args)
    dm.text_processor = tiny_text_processor(num_visual_tokens=3)
    return dm


def test_indices():
    assert video_indices(6, 5) == [0, 1, 2, 4, 5]
    assert video_indices(3, 5) == [0, 0, 1, 2, 2]
    assert video_indices(40, 5)[-1] == 39
    assert hr_indices(6, "last") == [5] and hr_indices(6, "first") == [0] and hr_indices(6, "middle") == [2]
    assert hr_indices(6, "last_third", 3) == [4, 4, 5] or hr_indices(6, "last_third", 3) == [4, 5, 5]
    assert hr_indices(31, "last_third", 3) == [20, 25, 30] and hr_indices(31, "last_third", 2) == [20, 30]
    with pytest.raises(ValueError, match="last_third"):
        hr_indices(6, "last", 2)
    with pytest.raises(ValueError, match="hr_frame"):
        hr_indices(6, "final")


def test_prepare_generates_builds_and_is_idempotent(root):
    assert (root / "integrated_output_v2.json").is_file()
    files = {s: (root / "rolisp" / f"{s}.json") for s in ("train", "val", "test")}
    assert all(p.is_file() for p in files.values())
    mtimes = {s: p.stat().st_mtime_ns for s, p in files.items()}
    n = sum(len(json.loads(p.read_text())["annotations"]) for p in files.values())
    rep = json.loads((root / "rolisp" / "build_report.json").read_text())
    assert n == rep["kept"] == SYN["clips"] - sum(rep["dropped"].values())
    _dm(root, synthetic=SYN).prepare_data()
    assert {s: p.stat().st_mtime_ns for s, p in files.items()} == mtimes


def test_batches_follow_the_contract(root):
    dm = _dm(root)
    dm.setup("fit")
    batches = list(dm.train_dataloader())
    anns = {a["id"]: a for a in json.loads((root / "rolisp" / "train.json").read_text())["annotations"]}
    assert sum(len(b["id"]) for b in batches) == len(anns)
    b = batches[0]
    check_batch(b)
    B = len(b["id"])
    assert b["video"].shape == (B, 5, 3, 32, 32) and b["hr"].shape == (B, 1, 3, 64, 64)
    assert b["video"].dtype == torch.float32 and 0 <= b["video"].min() and b["video"].max() <= 1
    assert b["has_box"].all()
    for i, k in enumerate(b["id"]):
        assert b["box"][i].tolist() == pytest.approx(anns[k]["boxes"], abs=1e-6)
        assert b["caption"][i] == anns[k]["caption"] and b["image_id"][i] == anns[k]["image_id"]
    sup = b["labels"] != IGNORE_INDEX
    assert sup.any(dim=1).all() and torch.equal(b["labels"][sup], b["input_ids"][sup])
    # the last video frame is the keyframe's content (same scene, lower resolution)
    assert (b["video"][:, -1].mean((1, 2, 3)) - torch.nn.functional.interpolate(
        b["hr"][:, 0], size=32, mode="area").mean((1, 2, 3))).abs().max() < 0.05
    # deterministic shuffling
    dm2 = _dm(root)
    dm2.setup("fit")
    assert [x["id"] for x in dm2.train_dataloader()] == [x["id"] for x in batches]
    vb = next(iter(dm.val_dataloader()))
    check_batch(vb)


@pytest.mark.parametrize("hr_frame,k", [("first", 1), ("middle", 1), ("last_third", 3)])
def test_hr_frame_settings(root, hr_frame, k):
    dm = _dm(root, hr_frame=hr_frame, num_hr_frames=k, limit_train=4, shuffle=False)
    dm.setup("fit")
    b = next(iter(dm.train_dataloader()))
    assert b["hr"].shape == (4, k, 3, 64, 64)
    last = _dm(root, limit_train=4, shuffle=False)
    last.setup("fit")
    bl = next(iter(last.train_dataloader()))
    assert b["id"] == bl["id"]
    if hr_frame == "first":
        assert (b["hr"][:, 0] - bl["hr"][:, 0]).abs().mean() > 0.01  # objects moved
    if hr_frame == "last_third":
        assert (b["hr"][:, -1] - bl["hr"][:, 0]).abs().mean() < 1e-6  # the last one is the keyframe


def test_workers_and_limits(root, monkeypatch):
    monkeypatch.delenv("HILMD_NUM_WORKERS", raising=False)
    dm = _dm(root, num_workers=1, limit_train=5, batch_size=2, shuffle=False)
    dm.setup("fit")
    dl = dm.train_dataloader()
    assert dl.persistent_workers and dl.num_workers == 1
    ids = [i for b in dl for i in b["id"]]
    assert ids == list(range(5))


def test_no_text_processor_is_a_clear_error(root):
    dm = DramaRolispDataModule(str(root), video_size=32, hr_size=64)
    dm.setup("fit")
    with pytest.raises(RuntimeError, match="text processor"):
        dm.train_dataloader()


def test_two_preparers_at_once(tmp_path, capsys):
    """Two DataModules preparing the same root concurrently (threads: flock locks are per open file,
    so they exclude each other as two processes would): one generates, the other reuses."""
    syn = {"clips": 4, "seed": 0, "width": 96, "height": 64}
    errors = []

    def run():
        try:
            DramaRolispDataModule(str(tmp_path / "raw"), synthetic=syn).prepare_data()
        except Exception as e:  # noqa: BLE001
            errors.append(e)

    threads = [threading.Thread(target=run) for _ in range(2)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(60)
    assert not errors
    assert capsys.readouterr().err.count("generated 4 synthetic clips") == 1
    assert len(json.loads((tmp_path / "raw" / "integrated_output_v2.json").read_text())) == 4
    assert (tmp_path / "raw" / "rolisp" / "test.json").is_file()
    assert not [p for p in tmp_path.rglob("*") if ".tmp-" in p.name]


def test_data_configs_name_real_arguments():
    import importlib
    import inspect

    import yaml

    cfgs = sorted((Path(__file__).resolve().parents[1] / "configs" / "data").glob("*.yaml"))
    assert {p.stem for p in cfgs} >= {"synthetic_smoke", "synthetic_tiny", "drama", "shikra_rd", "trajectory"}
    for p in cfgs:
        d = yaml.safe_load(p.read_text())["data"]
        mod, name = d["class_path"].rsplit(".", 1)
        cls = getattr(importlib.import_module(mod), name)
        params = set(inspect.signature(cls.__init__).parameters)
        assert set(d["init_args"]) <= params, (p.name, set(d["init_args"]) - params)


def test_frame_cache_returns_bit_identical_samples(root, monkeypatch):
    plain, cached = _dm(root), _dm(root, cache_frames=True)
    plain.setup("fit")
    cached.setup("fit")
    ds, ref = cached.datasets["train"], plain.datasets["train"]
    first = [ds[i] for i in range(3)]
    calls = []
    monkeypatch.setattr(ds.loader, "load", lambda *a, **k: calls.append(a))   # a second read must not decode
    for i in range(3):
        again, want = ds[i], ref[i]
        for key in ("video", "hr"):
            assert torch.equal(again[key], want[key]) and torch.equal(first[i][key], want[key])
    assert calls == [] and len(ds.cache) == 3


def test_shuffle_seed_follows_the_run_seed_unless_set(root, monkeypatch):
    monkeypatch.setenv("PL_GLOBAL_SEED", "3")
    assert _dm(root).shuffle_seed() == 3 and _dm(root, seed=5).shuffle_seed() == 5
    order = lambda dm: [i for b in (dm.setup("fit"), dm.train_dataloader())[1] for i in b["id"]]  # noqa: E731
    a, b = order(_dm(root)), order(_dm(root))
    monkeypatch.setenv("PL_GLOBAL_SEED", "4")
    c = order(_dm(root))
    assert a == b and a != c and sorted(a) == sorted(c)


def test_eval_batch_size_sets_the_eval_loaders_only(root):
    dm = _dm(root, batch_size=2, eval_batch_size=5)
    dm.setup("fit")
    dm.setup("test")
    assert dm.train_dataloader().batch_size == 2
    assert dm.val_dataloader().batch_size == 5 and dm.test_dataloader().batch_size == 5
    n = len(dm.datasets["train"])
    assert n > 5
    dm.datasets["test"] = dm.datasets["train"]   # a split larger than one eval batch
    assert [len(b["id"]) for b in dm.test_dataloader()] == [5] * (n // 5) + ([n % 5] if n % 5 else [])
    same = _dm(root, batch_size=3)
    assert same.eval_batch_size is None and (same.setup("test"), same.test_dataloader())[1].batch_size == 3
    for bad in (0, -2):
        with pytest.raises(ValueError, match="eval_batch_size"):
            _dm(root, eval_batch_size=bad)
