"""Config files that must agree with each other."""

from __future__ import annotations

from pathlib import Path

import yaml

ROOT = Path(__file__).resolve().parents[1]


def test_paper_scale_composes_the_ddp_trainer_config():
    """configs/scale/paper.yaml names configs/trainer/ddp.yaml for its trainer (no copy), and the CLI
    resolves it to that file's settings."""
    paper = yaml.safe_load((ROOT / "configs/scale/paper.yaml").read_text())
    assert paper["trainer"] == "../trainer/ddp.yaml"
    ddp = yaml.safe_load((ROOT / "configs/trainer/ddp.yaml").read_text())
    assert ddp["devices"] == 8 and ddp["max_epochs"] == 10 and "trainer" not in ddp
    import subprocess
    import sys

    out = subprocess.run([sys.executable, "-m", "hilmd.cli", "fit", "--config", "configs/hilmd.yaml", "--config",
                          "configs/data/drama.yaml", "--config", "configs/scale/paper.yaml", "--print_config"],
                         cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr[-2000:]
    trainer = yaml.safe_load(out.stdout)["trainer"]
    for key in ("devices", "max_epochs", "precision", "accelerator", "use_distributed_sampler"):
        assert trainer[key] == ddp[key], key
    assert trainer["strategy"]["class_path"] == ddp["strategy"]["class_path"]
    assert [c["class_path"] for c in trainer["callbacks"]] == [c["class_path"] for c in ddp["callbacks"]]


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
