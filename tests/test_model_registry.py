"""The registries of the model's parts: one source for the allowed values, a new part is one entry."""

from __future__ import annotations

from pathlib import Path
from typing import get_type_hints

import pytest
import torch
from torch import nn

from hilmd.model import settings as S
from hilmd.model.bases import BASES, base_part
from hilmd.model.detector import DETECTORS, MLP, DetectorSpec, cxcywh_to_xyxy
from hilmd.model.hidden import TOKENS
from hilmd.model.hrs_encoder import BACKBONES, build_backbone
from hilmd.model.llm import LANGUAGE_MODELS
from hilmd.model.loss import Criterion
from hilmd.model.projection import PROJECTIONS
from hilmd.model.vision import VISION_TOWERS
from tests.model_helpers import tiny_batch, tiny_model


@pytest.mark.parametrize(("cls_name", "field"), sorted(S.REGISTRY_FIELDS))
def test_settings_that_name_a_part_are_typed_by_its_live_registry(cls_name, field):
    hint = get_type_hints(getattr(S, cls_name))[field]
    assert hint.registry is S.REGISTRY_FIELDS[(cls_name, field)]
    assert getattr(getattr(S, cls_name)(), field) in hint.registry   # the default is a registered name
    assert len(hint.registry.names()) >= 2


def test_every_registered_part_builds():
    """Each name of each registry builds a model (the smoke sizes), so no entry is dead: the names
    come from the registries, so a new entry is built here without a line of this test."""
    # a part of a one-folder base (LLaVA, Qwen2.5-VL) builds only with the base's other parts: each
    # base is built whole from its spec's smoke release, and its parts are left out of the loops below
    for base, spec in BASES.items():
        m = tiny_model(**spec.settings())
        assert m.vision.kind == spec.parts["vision"]["kind"], base
        assert m.projection.num_tokens == m.num_visual_tokens, base

    def alone(group, key, names):
        return [n for n in names if base_part(group, key, n) is None]

    for kind in alone("vision", "kind", VISION_TOWERS.names()):
        assert tiny_model(vision={"kind": kind}).vision.kind == kind
    for enc in BACKBONES.names():
        spec = BACKBONES.get(enc)
        with torch.device("meta"):   # every backbone at its architecture's own size, shapes only
            backbone = build_backbone(enc, {})
            maps = backbone(torch.zeros(1, 3, 64, 64))
        assert len(backbone.channels) == len(spec.strides) == len(maps), enc
        assert [tuple(m.shape[1:]) for m in maps] == [(c, 64 // s, 64 // s) for c, s in
                                                      zip(backbone.channels, spec.strides)], enc
        if spec.pretrained is False:
            with pytest.raises(ValueError, match="no pretrained weights"):
                build_backbone(enc, {}, "/some/folder")
    for enc, spec in BACKBONES.items():   # and inside a model (the from-scratch ones: small enough on CPU)
        if spec.pretrained is False:   # (config {}: the smoke sizes' spatial.config is the paper CNN's)
            m = tiny_model(spatial={"encoder": enc, "config": {}})
            assert type(m.spatial_encoder.backbone) is type(build_backbone(enc, {}))
    for det in DETECTORS.names():
        m = tiny_model(detector={"type": det})
        assert (m.detector is None) == (DETECTORS.get(det).build is None)
        assert (m.text_processor.box_text is None) == (DETECTORS.get(det).box_text is None)
    for ptype in alone("projection", "type", PROJECTIONS.names()):
        m = tiny_model(projection={"type": ptype, "video_config": {"num_hidden_layers": 1, "num_attention_heads": 2,
                                                                   "intermediate_size": 32}},
                       vision={"video": True})
        assert m.projection.num_tokens == m.num_visual_tokens
    for kind in alone("llm", "kind", LANGUAGE_MODELS.names()):
        assert tiny_model(llm={"kind": kind}).llm is not None
    for token in TOKENS.names():
        m = tiny_model(detector={"token": token})
        assert m.hidden.strategy is TOKENS.get(token)


@pytest.mark.parametrize(("group", "key", "bad"), [
    ("detector", "type", "yolo"), ("spatial", "encoder", "resnet18"), ("projection", "type", "mlp"),
    ("llm", "kind", "t5"), ("vision", "kind", "siglip"), ("detector", "token", "answer_start"),
    ("llm", "training", "full"),
])
def test_python_construction_refuses_a_value_outside_the_choices(group, key, bad):
    with pytest.raises(ValueError, match=rf"{group}\.{key} must be one of .*got '{bad}'"):
        tiny_model(**{group: {key: bad}})


def test_cli_refuses_a_wrong_choice_with_the_allowed_list(capsys):
    import lightning as L
    from lightning.pytorch.cli import LightningCLI

    root = Path(__file__).resolve().parents[1]
    args = ["--config", str(root / "configs/hilmd.yaml"), "--config", str(root / "configs/scale/smoke.yaml"),
            "--model.init_args.detector.type=yolo"]
    with pytest.raises(SystemExit):
        LightningCLI(L.LightningModule, L.LightningDataModule, subclass_mode_model=True, subclass_mode_data=True, run=False, args=args,
                     save_config_callback=None, trainer_defaults={"logger": False})
    msg = capsys.readouterr().err
    assert "yolo" in msg
    for name in DETECTORS.names():
        assert name in msg, msg[-2000:]


class CornerDetector(nn.Module):
    """A detector a user adds: the box from H by an MLP, with a loss term of its own."""

    uses_query = True
    loss_terms = ("loss_box", "loss_corner")

    def __init__(self, query_dim: int):
        super().__init__()
        self.head = MLP(query_dim, 8, 4, 2)

    def forward(self, h, features=None, positions=None):
        return {"boxes": cxcywh_to_xyxy(torch.sigmoid(self.head(h)))[:, None]}

    def predict(self, out):
        return out["boxes"][:, 0]

    def loss(self, out, target):
        box = out["boxes"][:, 0]
        return {"loss_box": (box - target).abs().mean(), "loss_corner": (box[:, :2] - target[:, :2]).pow(2).mean()}


def test_a_new_detector_is_one_registry_entry(monkeypatch):
    spec = DetectorSpec(build=lambda s, query_dim, dims, terms: CornerDetector(query_dim),
                        loss_weights={"loss_box": 1.0, "loss_corner": 1.0})
    monkeypatch.setitem(DETECTORS._entries, "corner", spec)
    model = tiny_model(detector={"type": "corner"}, loss={"lambda_det": 3.0})
    assert isinstance(model.detector, CornerDetector)
    assert model.criterion.weights() == {"loss_cap": 1.0, "loss_box": 3.0, "loss_corner": 3.0}
    assert all(p.requires_grad for p in model.detector.parameters())
    assert model._param_group("detector.head.layers.0.weight") == "spatial"
    losses, _ = model(tiny_batch(model))
    expected = losses["loss_cap"] + 3.0 * (losses["loss_box"] + losses["loss_corner"])
    assert torch.allclose(losses["loss"], expected)
    assert len(model.generate(tiny_batch(model))[0]["boxes"]) == 4


def test_criterion_refuses_a_loss_it_has_no_weight_for():
    c = Criterion(2.0, "joint", 0.0, ("loss_box",))
    with pytest.raises(KeyError, match="loss_act"):
        c({"loss_cap": torch.tensor(1.0), "loss_box": torch.tensor(1.0), "loss_act": torch.tensor(1.0)})


def test_criterion_weights_come_from_the_detectors_terms():
    paper = tiny_model()
    assert paper.criterion.weights() == {"loss_cap": 1.0, "loss_act": 2.0, "loss_box": 2.0}
    giou = tiny_model(loss={"giou_weight": 0.5})
    assert giou.criterion.weights()["loss_giou"] == pytest.approx(1.0)
    mlp = tiny_model(detector={"type": "mlp"})
    assert set(mlp.criterion.weights()) == {"loss_cap", "loss_box"}
    assert tiny_model(detector={"type": "llm_numeric"}).criterion.weights() == {"loss_cap": 1.0}


def test_a_part_registered_after_import_is_a_cli_choice(monkeypatch, capsys, tmp_path):
    """The settings' types read the live registry when the CLI parses: a detector registered from
    outside the package is selectable, and a wrong value is refused with a list that names it."""
    import lightning as L

    from hilmd.cli import build_cli

    monkeypatch.setitem(DETECTORS._entries, "corner", DetectorSpec(
        build=lambda s, query_dim, dims, terms: CornerDetector(query_dim),
        loss_weights={"loss_box": 1.0, "loss_corner": 1.0}))
    root = Path(__file__).resolve().parents[1]
    base = ["--config", str(root / "configs/hilmd.yaml"), "--config", str(root / "configs/data/drama.yaml"),
            "--config", str(root / "configs/scale/smoke.yaml"), "--wandb.mode=disabled", f"--run_dir={tmp_path / 'run'}"]
    cli = build_cli(base + ["--model.init_args.detector.type=corner"], run=False)
    assert isinstance(cli.model.detector, CornerDetector) and isinstance(cli.model, L.LightningModule)
    with pytest.raises(SystemExit):
        build_cli(base + ["--model.init_args.detector.type=cornr"], run=False)
    msg = capsys.readouterr().err
    assert "cornr" in msg and "corner" in msg and "query_aware" in msg, msg[-2000:]
