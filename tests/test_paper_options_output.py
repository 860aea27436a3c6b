"""Each option a paper row turns on changes the built model's *output* the way the row says (not only
its structure, ``test_sweep_cells_built.py``): what an output reads, and what it must not read.

Covered elsewhere: ``num_hr_frames`` (mean of the K frames, ``test_model_units.py``), ``alpha_gate``
(``test_ungated_p_adapter_has_no_alpha_and_changes_output``), ``hr_frame`` / ``hr_size`` /
``video_size`` (``test_data_frame_order.py``, ``test_model_resolution.py``), ``loss.mode`` and
``llm.training`` (``test_model_training.py``), ``detector.reference`` / ``giou_weight``
(``test_model_detector_options.py``).
"""

from __future__ import annotations

import torch
from model_helpers import CAPTIONS, perturb_zero_init, tiny_batch, tiny_model


def _model(**overrides):
    model = tiny_model(**overrides).eval()
    perturb_zero_init(model)          # open the zero-initialised gates (alpha, ST-Adapter convs)
    return model


def _zv(model, batch):
    with torch.no_grad():
        return model.encode_visual(batch)[0]


def _boxes(model, batch):
    with torch.no_grad():
        return model(batch)[1]["boxes"]


def _changed(a, b) -> bool:
    return bool((a - b).abs().max() > 1e-5)


def _other_hr(batch):
    return dict(batch, hr=torch.rand(batch["hr"].shape, generator=torch.Generator().manual_seed(9)))


def _other_frame(batch, t):
    video = batch["video"].clone()
    video[:, t] = torch.rand(video[:, t].shape, generator=torch.Generator().manual_seed(8))
    return dict(batch, video=video)


def _other_captions(model, batch):
    tokens = model.text_processor(CAPTIONS[::-1], batch["box"].tolist())
    return dict(batch, **tokens)


def test_hr_frame_reaches_zv_only_through_p_adapters():
    """Table numberofim / eachmodule: with P-Adapters the HR frame changes Z_v; "w/o P"
    (num_p_adapters 0) and "w/o SPS" (spatial.enabled false) leave Z_v blind to it."""
    with_p = _model(spatial={"num_p_adapters": 2})
    batch = tiny_batch(with_p)
    assert _changed(_zv(with_p, batch), _zv(with_p, _other_hr(batch)))
    for overrides in ({"num_p_adapters": 0}, {"enabled": False}):
        m = _model(spatial=overrides)
        b = tiny_batch(m)
        assert not _changed(_zv(m, b), _zv(m, _other_hr(b))), overrides


def test_wo_st_reads_the_last_frame_only_and_st_adapters_read_every_frame():
    """Table sota "w/o ST": the image-only model's Z_v is the last frame's alone; with ST-Adapters an
    earlier frame changes it too (the temporal stream)."""
    image = _model(vision={"st_adapter": False})
    batch = tiny_batch(image)
    assert not _changed(_zv(image, batch), _zv(image, _other_frame(batch, 0)))
    assert _changed(_zv(image, batch), _zv(image, _other_frame(batch, -1)))
    video = _model(vision={"st_adapter": True})
    batch = tiny_batch(video)
    assert _changed(_zv(video, batch), _zv(video, _other_frame(batch, 0)))


def test_detector_types_read_what_their_rows_say():
    """Tables qdh / eachmodule: the query-aware head reads H (the caption) and I (the HR frame); DETR's
    learned query reads I but not H; "w/o QDA" (mlp) reads H but no visual features (without
    P-Adapters, so that I reaches the box only through the detector)."""
    reads = {}
    for det in ("query_aware", "detr", "mlp"):
        m = _model(spatial={"num_p_adapters": 0}, detector={"type": det})
        b = tiny_batch(m)
        base = _boxes(m, b)
        reads[det] = (_changed(base, _boxes(m, _other_captions(m, b))), _changed(base, _boxes(m, _other_hr(b))))
    assert reads == {"query_aware": (True, True), "detr": (False, True), "mlp": (True, False)}


def test_num_scales_is_the_number_of_hr_maps_the_detector_reads():
    """Table multiscale: S scales -> I_1..I_S at 1/8, 1/16, 1/32 and one box per scale."""
    for s in (1, 2, 3):
        m = _model(spatial={"num_scales": s})
        b = tiny_batch(m, hr_size=64)
        with torch.no_grad():
            _, scales = m.encode_visual(b)
        assert [t.shape[1] for t in scales] == [(64 // f) ** 2 for f in (8, 16, 32)][:s]
        assert _boxes(m, b).shape == (2, s, 4)
