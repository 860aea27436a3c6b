"""Config files that must agree with each other."""

from __future__ import annotations

from pathlib import Path

import yaml

ROOT = Path(__file__).resolve().parents[1]


def test_paper_scale_trains_like_the_ddp_trainer_config():
    paper = yaml.safe_load((ROOT / "configs/scale/paper.yaml").read_text())["trainer"]
    ddp = yaml.safe_load((ROOT / "configs/trainer/ddp.yaml").read_text())["trainer"]
    assert paper == ddp


def test_scale_overlays_for_other_data_families_switch_the_data_module():
    for scale in ("smoke", "tiny"):
        for family, cls in (("shikra", "ShikraRDDataModule"), ("trajectory", "TrajectoryQADataModule")):
            cfg = yaml.safe_load((ROOT / f"configs/scale/{scale}-{family}.yaml").read_text())
            assert cfg["data"]["class_path"] == f"hilmd.data.{cls}"
        base = yaml.safe_load((ROOT / f"configs/scale/{scale}.yaml").read_text())
        assert base["data"]["class_path"] == "hilmd.data.DramaRolispDataModule"
