"""Each sweep cell's override is visible in what the CLI builds for it: the number of P-Adapters in
the built model is the cell's value, the detector is the cell's kind, the loader reads the cell's HR
frame, ... (``test_sweep_cells_smoke.py`` only checks that one cell per sweep runs and writes bleu4;
``test_sweep_files.py`` that the arguments parse.)

Built at smoke scale with ``build_cli(args, run=False)`` (model, data module, trainer; no data is
generated, nothing runs), for a set of cells that together hold every (key, value) pair the sweep
files set. A key without a structural check here fails the test: add its check.
"""

from __future__ import annotations

from pathlib import Path

import pytest

from hilmd.model.llm import LANGUAGE_MODELS
from hilmd.sweeps.spec import load_sweep, sweep_files
from hilmd.text import chat_template

ROOT = Path(__file__).resolve().parents[1]


def _llm_trainable(model) -> list[str]:
    return [n for n, p in model.named_parameters() if n.startswith("llm.") and p.requires_grad]


def _backbone(model):
    return model.spatial_encoder.backbone if model.spatial_encoder is not None else None


def _shapes(module) -> dict:
    return {n: tuple(p.shape) for n, p in module.named_parameters()}


def _encoder_ok(model, value) -> bool:
    """The HRS backbone is the one the registry builds for the cell's name (the model's config,
    rebuilt on the meta device): any registered encoder, no list of names here."""
    import torch

    from hilmd.model.hrs_encoder import build_backbone

    b = _backbone(model)
    with torch.device("meta"):
        ref = build_backbone(value, model.settings["spatial"].config)
    return b is not None and type(b) is type(ref) and _shapes(b) == _shapes(ref)


def _detector_ok(model, value) -> bool:
    """The detector is the one the registry's spec builds for the cell's name: a head of the same
    class, query and shapes, or the same kind of boxes as text (no list of names here)."""
    import torch

    from hilmd.model.detector import DETECTORS

    spec, det, box_text = DETECTORS.get(value), model.detector, model.text_processor.box_text
    s = model.settings["detector"]
    if spec.build is None:
        return det is None and type(box_text) is type(spec.box_text(s))
    dims = None
    if spec.uses_features:
        sp = model.settings["spatial"]
        dims = [sp.dim] * sp.num_scales if model.detector_source == "hrs" else [model.llm.dim]
    with torch.device("meta"):
        ref = spec.build(s, model.llm.dim, dims, det.loss_terms)
    return (box_text is None and type(det) is type(ref) and det.uses_query == ref.uses_query
            and _shapes(det) == _shapes(ref))


def _spatial_config_ok(model, value: dict) -> bool:
    """The HRS backbone has the structure the cell's config builds (rebuilt on the meta device from
    the cell's value alone: ``{}`` is the architecture's own defaults, e.g. ResNet-50's depths)."""
    import torch

    from hilmd.model.hrs_encoder import build_backbone

    with torch.device("meta"):
        ref = build_backbone(model.settings["spatial"].encoder, value)
    return _shapes(model.spatial_encoder.backbone) == _shapes(ref)


def _config_has(cfg, value: dict) -> bool:
    """Every key of ``value`` in ``cfg`` with its value (a transformers config, or a dict in one; a dict
    value is a sub-config or a dict field, which may hold more keys: transformers fills in rope_theta)."""
    def get(k):
        return cfg.get(k) if isinstance(cfg, dict) else (cfg.model_type if k == "model_type" else getattr(cfg, k))

    return all(_config_has(get(k), v) if isinstance(v, dict) else get(k) == v
               for k, v in value.items() if k != "vocab_size")


def _llm_config_ok(model, value: dict) -> bool:
    # a one-folder base: llm.config is the release's config (text_config, vision_config, its own keys)
    return _config_has(model.llm.release_config or model.llm.model.config, value)


def _llm_dtype_ok(model, value) -> bool:
    import torch

    return model.llm.model.get_input_embeddings().weight.dtype == (getattr(torch, value) if value else torch.float32)


def _loss_mode_ok(model, value) -> bool:
    """joint: both tasks weighted, the detector trains; caption_only: L_cap alone, the detector frozen
    (never run in training); detection_only: L_det alone (L_cap weighted 0), the detector trains."""
    w, c = model.criterion.weights(), model.criterion
    det = [p.requires_grad for n, p in model.named_parameters() if n.startswith("detector.")]
    det_w = [v for k, v in w.items() if k != "loss_cap"]
    if c.mode != value or model.detector is None or not det:
        return False
    return {
        "joint": lambda: w["loss_cap"] == 1.0 and all(v > 0 for v in det_w) and all(det),
        "caption_only": lambda: w["loss_cap"] == 1.0 and not any(det_w) and not any(det) and not c.trains_detector,
        "detection_only": lambda: w["loss_cap"] == 0.0 and all(v > 0 for v in det_w) and all(det)
        and not c.trains_caption,
    }[value]()


def _p_adapters(model) -> dict:
    return dict(model.vision.p_adapters or {})


# key -> check(model, datamodule, value): True when the built objects show the value
CHECKS = {
    # (with the stream off nothing of it is built: a base config's count does not apply to its rows w/o SPS)
    "model.init_args.spatial.num_p_adapters": lambda m, d, v: len(_p_adapters(m)) == (v if m.spatial_encoder else 0),
    "model.init_args.spatial.enabled": lambda m, d, v: (m.spatial_encoder is not None) == v,
    "model.init_args.spatial.alpha_gate": lambda m, d, v: bool(_p_adapters(m))
    and all((pa.alpha is not None) == v for pa in _p_adapters(m).values()),
    "model.init_args.spatial.encoder": lambda m, d, v: _encoder_ok(m, v),
    "model.init_args.spatial.config": lambda m, d, v: _spatial_config_ok(m, v),
    "model.init_args.llm.config": lambda m, d, v: _llm_config_ok(m, v),
    "model.init_args.llm.dtype": lambda m, d, v: _llm_dtype_ok(m, v),
    "model.init_args.spatial.num_scales": lambda m, d, v: m.spatial_encoder.num_scales == v
    and (m.detector is None or getattr(m.detector, "num_scales", v) in (0, v)),
    "model.init_args.detector.type": lambda m, d, v: _detector_ok(m, v),
    # a kind trained from scratch (its spec takes no pretrained weights) trains fully
    "model.init_args.llm.kind": lambda m, d, v: m.settings["llm"].kind == v
    and (m.llm.training_mode == "full") == (not LANGUAGE_MODELS.get(v).pretrained),
    "model.init_args.llm.training": lambda m, d, v: (
        not _llm_trainable(m) or all("lora_" not in n for n in _llm_trainable(m)) if v == "frozen"
        else bool(_llm_trainable(m)) and all("lora_" in n or n.startswith("llm.added.") for n in _llm_trainable(m))
    ),
    "model.init_args.loss.mode": lambda m, d, v: _loss_mode_ok(m, v),
    "model.init_args.vision.st_adapter": lambda m, d, v: bool(m.vision.st_adapters) == v,   # None or empty: off
    "model.init_args.vision.input_size": lambda m, d, v: m.vision.image_size == v,
    "model.init_args.vision.kind": lambda m, d, v: m.vision.kind == v,
    # the base's projector became the model's: its tokens are the placeholders the prompt holds
    "model.init_args.projection.type": lambda m, d, v: m.settings["projection"].type == v
    and m.projection.num_tokens == m.num_visual_tokens == m.text_processor.num_visual_tokens,
    # the chat template the text side writes the prompt with (and whose answer end closes the answer)
    "model.init_args.prompt.template": lambda m, d, v: m.text_processor.template == chat_template(v).text
    and (chat_template(v).answer_end is None
         or m.text_processor.eos_token_id == m.text_processor.tokenizer.convert_tokens_to_ids(chat_template(v).answer_end)),
    "data.init_args.hr_frame": lambda m, d, v: d.loader.hr_frame == v,
    "data.init_args.hr_size": lambda m, d, v: d.loader.hr_size == v,
    "data.init_args.num_hr_frames": lambda m, d, v: d.loader.num_hr_frames == v,
    "data.init_args.video_size": lambda m, d, v: d.loader.video_size == v and m.vision.image_size == v,
}
# weights paths the tiny / paper rows set and smoke resets to null: nothing to see but the setting
SETTING_ONLY = {"model.init_args.llm.pretrained", "model.init_args.llm.tokenizer", "model.init_args.spatial.pretrained",
                "model.init_args.vision.pretrained", "model.init_args.projection.pretrained",
                "model.init_args.projection.proj_pretrained"}


def _covering_cells():
    """Cells (sweep, cell) that together set every (key, value) pair of every sweep at smoke scale."""
    pairs, chosen = set(), []
    for path in sweep_files(ROOT / "sweeps"):
        sweep = load_sweep(path)
        for cell in sweep.cells("smoke", [0]):
            new = {(k, repr(v)) for k, v in cell.overrides.items()} - pairs
            if new:
                pairs |= new
                chosen.append((sweep, cell))
    return chosen


CELLS = _covering_cells()


def _params():
    out = []
    for s, c in CELLS:
        out.append(pytest.param(s, c, id=f"{s.name}:{c.label}"))
    return out


def test_every_override_key_has_a_check():
    keys = {k for _, c in CELLS for k in c.overrides}
    assert keys - SETTING_ONLY - set(CHECKS) == set(), "add a structural check for these sweep keys"
    assert "model.init_args.spatial.num_p_adapters" in keys


@pytest.mark.slow
@pytest.mark.parametrize("sweep, cell", _params())
def test_cell_override_is_in_the_built_model(sweep, cell, tmp_path, monkeypatch):
    from hilmd.cli import build_cli

    monkeypatch.chdir(ROOT)
    args = cell.cli_args(sweep.scale_config("smoke"))
    if args and args[0] in ("fit", "test", "validate"):
        args = args[1:]
    args += [f"--run_dir={tmp_path / 'run'}", "--wandb.mode=disabled"]
    cli = build_cli(args, run=False)
    model, data = cli.model, cli.datamodule
    for key, value in cell.overrides.items():
        if key in SETTING_ONLY:
            group, name = key.split(".")[2:4]
            assert getattr(model.settings[group], name) == value, (key, value)
            continue
        assert CHECKS[key](model, data, value), f"{sweep.name} {cell.label}: {key}={value!r} not in the built model"
