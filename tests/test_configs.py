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


def test_the_paper_model_config_repeats_no_default():
    """configs/hilmd.yaml holds what differs from the settings' defaults (which are the paper's)."""
    from dataclasses import fields

    from hilmd.model import settings as S

    groups = yaml.safe_load((ROOT / "configs/hilmd.yaml").read_text())["model"]["init_args"]
    classes = {
        "vision": S.VisionSettings, "spatial": S.SpatialSettings, "projection": S.ProjectionSettings,
        "llm": S.LLMSettings, "detector": S.DetectorSettings, "loss": S.LossSettings, "optim": S.OptimSettings,
        "generation": S.GenerationSettings, "prompt": S.PromptSettings, "evaluation": S.EvaluationSettings}
    repeated = []
    for group, values in groups.items():
        default = classes[group]()
        names = {f.name for f in fields(default)}
        for key, value in values.items():
            assert key in names, f"configs/hilmd.yaml: {group}.{key} is no setting"
            d = getattr(default, key)
            if value == d or (isinstance(d, (list, tuple)) and list(d) == value):
                repeated.append(f"{group}.{key}")
    assert not repeated, f"configs/hilmd.yaml repeats the defaults of {repeated}"
