"""Unit tests of the paper's terms: adapters (Eq. 1-2), HRS encoder, detector head, text seams."""

import pytest
import torch
from model_helpers import tiny_batch, tiny_model

from hilmd.model.detector import DETECTORS, QueryAwareDetector, box_iou
from hilmd.model.hrs_encoder import HRSEncoder, build_backbone
from hilmd.model.p_adapter import p_adapter_blocks
from hilmd.text import BinBoxText, BoxText, check_labels


def _bare_vit_output(model, video):
    """The same frozen ViT without adapters: a fresh copy of its weights, no hooks."""
    from transformers import CLIPVisionModel

    ref = CLIPVisionModel(model.vision.vit.config)
    ref.load_state_dict(model.vision.vit.state_dict())
    ref.eval()
    s = model.vision
    x = (video.flatten(0, 1) - s.mean) / s.std
    out = ref.post_layernorm(ref(pixel_values=x).last_hidden_state)
    side = int(s.pool_tokens**0.5)
    grid = out[:, 1:].transpose(1, 2).reshape(out.shape[0], s.dim, s.grid, s.grid)
    out = torch.nn.functional.adaptive_avg_pool2d(grid, side).flatten(2).transpose(1, 2)
    return out.reshape(video.shape[0], -1, s.dim)


def test_adapters_start_as_identity_and_alpha_lets_I_in():
    model = tiny_model(spatial={"num_p_adapters": 2}).eval()
    batch = tiny_batch(model)
    scales = model.spatial_encoder(batch["hr"])
    spatial = torch.cat(scales, 1)
    with torch.no_grad():
        ref = _bare_vit_output(model, batch["video"])
        out = model.vision(batch["video"], spatial)
        assert torch.allclose(out, ref, atol=1e-5)                       # Eq. 1, 2 at init: identity
        other = model.vision(batch["video"], torch.randn_like(spatial))
        assert torch.allclose(other, ref, atol=1e-5)                     # alpha = 0: I does not matter
        for pa in model.vision.p_adapters.values():
            pa.alpha.fill_(0.5)
        out1 = model.vision(batch["video"], spatial)
        out2 = model.vision(batch["video"], torch.randn_like(spatial))
    assert not torch.allclose(out1, ref, atol=1e-4)
    assert (out1 - out2).abs().max() > 1e-3                             # alpha != 0: output depends on I


def test_st_adapter_mixes_neighbouring_frames_only_after_training():
    model = tiny_model(spatial={"enabled": False}).eval()
    video = tiny_batch(model)["video"]
    changed = video.clone()
    changed[:, 0] = torch.rand_like(changed[:, 0])
    per_frame = model.vision.tokens_per_frame
    with torch.no_grad():
        a, b = model.vision(video), model.vision(changed)
        assert torch.allclose(a[:, per_frame:], b[:, per_frame:], atol=1e-5)   # frames independent at init
        for st in model.vision.st_adapters.values():
            st.conv.weight.normal_(0, 0.5)
        a, b = model.vision(video), model.vision(changed)
    second = slice(per_frame, 2 * per_frame)
    assert (a[:, second] - b[:, second]).abs().max() > 1e-4             # frame 1 now sees frame 0
    last = slice(2 * per_frame, 3 * per_frame)                           # kernel 3 per block, 4 blocks:
    assert (a[:, last] - b[:, last]).abs().max() > 1e-6                  # the receptive field grows


def test_ungated_p_adapter_has_no_alpha_and_changes_output():
    gated, ungated = tiny_model(), tiny_model(spatial={"alpha_gate": False})
    assert all(p.alpha is not None for p in gated.vision.p_adapters.values())
    assert all(p.alpha is None for p in ungated.vision.p_adapters.values())
    n = ungated.vision.p_adapters["1"]
    v, s = torch.randn(6, 5, 32), torch.randn(2, 7, 16)
    assert not torch.allclose(n(v, s), v)


def test_p_adapter_placement():
    assert p_adapter_blocks(12, 1) == [11]
    assert p_adapter_blocks(12, 3) == [3, 7, 11]
    assert p_adapter_blocks(4, 4) == [0, 1, 2, 3]
    assert p_adapter_blocks(4, 0) == []
    with pytest.raises(ValueError):
        p_adapter_blocks(4, 5)


@pytest.mark.parametrize("encoder,config", [
    ("hrs_resnet", {"widths": [8, 16, 32, 64], "depths": [1, 1, 1, 1]}),
    ("resnet50", {"embedding_size": 8, "hidden_sizes": [8, 16, 32, 64], "depths": [1, 1, 1, 1]}),
    ("vit_b", {"hidden_size": 16, "num_hidden_layers": 1, "num_attention_heads": 2, "intermediate_size": 32,
               "image_size": 64}),
    ("none", {"dim": 8}),
])
def test_hrs_encoder_scales_and_shapes(encoder, config):
    hr = torch.rand(2, 2, 3, 96, 128)                                    # K = 2 HR frames, non-square
    for num_scales in (1, 2, 3):
        enc = HRSEncoder(build_backbone(encoder, config), num_scales=num_scales, dim=12).eval()
        scales = enc(hr)
        assert len(scales) == num_scales
        expect = [(96 // s) * (128 // s) for s in (8, 16, 32)][:num_scales]
        assert [t.shape[1] for t in scales] == expect                    # I_1, I_2, I_3 at 1/8, 1/16, 1/32
        assert all(t.shape[0] == 2 and t.shape[2] == 12 for t in scales)
    # K frames are averaged after the encoder: two identical frames = one frame
    enc = HRSEncoder(build_backbone(encoder, config), num_scales=3, dim=12).eval()
    one = enc(hr[:, :1])
    two = enc(torch.cat([hr[:, :1], hr[:, :1]], dim=1))
    assert all(torch.allclose(a, b, atol=1e-5) for a, b in zip(one, two))


def test_hrs_resnet_paper_widths():
    backbone = build_backbone("hrs_resnet")
    assert backbone.channels == (128, 256, 512)
    assert backbone.stem[0].kernel_size == (7, 7)


def test_query_aware_detector_act_target_is_best_iou_scale():
    det = QueryAwareDetector(8, [4, 4, 4], dim=8, num_heads=2)
    target = torch.tensor([[0.1, 0.1, 0.5, 0.5]])
    out = {"boxes": torch.tensor([[[0.6, 0.6, 0.9, 0.9], [0.1, 0.1, 0.45, 0.5], [0.0, 0.0, 1.0, 1.0]]]),
           "logits": torch.tensor([[0.0, 0.0, 5.0]])}
    assert box_iou(out["boxes"], target[:, None]).argmax() == 1
    losses = det.loss(out, target)
    expected = torch.nn.functional.cross_entropy(out["logits"], torch.tensor([1]))
    assert torch.allclose(losses["loss_act"], expected)
    assert torch.allclose(det.predict(out), out["boxes"][:, 2])          # inference: the top-scored scale
    h = torch.randn(3, 8)
    res = det(h, [torch.randn(3, n, 4) for n in (5, 3, 1)])
    assert res["boxes"].shape == (3, 3, 4) and res["logits"].shape == (3, 3)
    assert not torch.allclose(res["boxes"][0], res["boxes"][1])  # the boxes depend on H and the features


def test_query_aware_detector_returns_corner_boxes():
    """The box head regresses (cx, cy, w, h) through a sigmoid; the detector returns (x1, y1, x2, y2)."""
    det = QueryAwareDetector(8, [4], dim=8, num_heads=2)
    cxcywh = torch.tensor([0.5, 0.4, 0.2, 0.3])
    last = det.box_head.layers[-1]
    with torch.no_grad():
        last.weight.zero_()
        last.bias.copy_(torch.logit(cxcywh))
    res = det(torch.randn(2, 8), [torch.randn(2, 5, 4)])
    want = torch.tensor([0.4, 0.25, 0.6, 0.55]).expand(2, 1, 4)
    torch.testing.assert_close(res["boxes"], want, rtol=0, atol=1e-6)


def test_box_text_round_trip():
    num, vocab = BoxText(), BinBoxText(1000)
    box = [0.465, 0.495, 0.49, 0.614]
    caption = "there is a car. Please halt."
    text = num.append(caption, box)
    assert text.endswith("The location is at [0.465, 0.495, 0.490, 0.614].")
    c, b = num.parse(text)
    assert c == caption and b == pytest.approx(box, abs=1e-6)
    c, b = vocab.parse(vocab.append(caption, box))
    assert c == caption and b == pytest.approx(box, abs=0.5 / 999 + 1e-9)
    assert num.parse("no box here")[1] is None


@pytest.mark.parametrize("det", [n for n, s in DETECTORS.items() if s.box_text is not None])
def test_box_text_round_trip_through_the_model_tokenizer(det):
    model = tiny_model(detector={"type": det}, spatial={"enabled": False})
    tp = model.text_processor
    enc = tp.encode("the car is stopped.", [0.1, 0.25, 0.5, 0.75])
    answer = enc.input_ids[len(enc.prompt_ids):]
    caption, box = tp.decode(answer)
    assert caption == "the car is stopped."
    bins = getattr(tp.box_text, "num_bins", None)   # numbers: printed to 1e-6; bins: half a bin
    tol = 1e-6 if bins is None else 0.5 / (bins - 1) + 1e-9
    assert box == pytest.approx([0.1, 0.25, 0.5, 0.75], abs=tol)
    assert model.detector is None                                        # boxes come from the text


def test_placeholder_mismatch_and_empty_label_mask_raise():
    model = tiny_model()
    batch = tiny_batch(model)
    z_v = torch.zeros(2, model.num_visual_tokens + 1, model.llm.dim)
    with pytest.raises(ValueError, match="visual placeholders"):
        model.embed_with_visual(batch["input_ids"], z_v)
    bad = dict(batch)
    ids = batch["input_ids"].clone()
    ids[0, (ids[0] == model.text_processor.image_token_id).nonzero()[0]] = model.text_processor.pad_token_id
    bad["input_ids"], bad["labels"] = ids, batch["labels"]
    with pytest.raises(ValueError, match="visual placeholders"):
        model(bad)
    empty = dict(batch)
    empty["labels"] = torch.full_like(batch["labels"], -100)
    with pytest.raises(ValueError, match="empty label mask"):
        model(empty)
    with pytest.raises(ValueError):
        check_labels(empty["labels"], batch["input_ids"], model.text_processor.image_token_id)


def test_wrong_number_of_frames_raises():
    model = tiny_model()
    batch = tiny_batch(model)
    batch["video"] = batch["video"][:, :2]
    with pytest.raises(ValueError, match="frames"):
        model(batch)


@pytest.mark.parametrize("k", [2, 3])
def test_k_hr_frames_give_the_mean_of_the_per_frame_tokens(k):
    """Table frame's multi-frame rows ("avg-pooled"): K HR frames -> per scale the mean of the tokens
    each frame alone gives; K equal frames -> the one frame's tokens; the mean differs from every
    single frame's (so no frame stands in for the average)."""
    torch.manual_seed(0)
    enc = HRSEncoder(build_backbone("hrs_resnet", {"widths": [8, 16, 32, 64], "depths": [1, 1, 1, 1]}),
                     num_scales=3, dim=12).eval()
    hr = torch.rand(2, k, 3, 64, 96)
    with torch.no_grad():
        per_frame = [enc(hr[:, i:i + 1]) for i in range(k)]
        together = enc(hr)
        same = enc(hr[:, :1].expand(-1, k, -1, -1, -1).contiguous())
    for s, t in enumerate(together):
        mean = torch.stack([f[s] for f in per_frame]).mean(dim=0)
        assert torch.allclose(t, mean, atol=1e-5), s
        assert all((t - f[s]).abs().max() > 1e-3 for f in per_frame), s
        assert torch.allclose(same[s], per_frame[0][s], atol=1e-5), s


def test_k_hr_frames_reach_the_built_model_as_their_mean():
    """Through the built model (HRS encoder, P-Adapters, detector keys): with K = 2 HR frames the
    scales I_i it computes are the mean of each frame's alone, and Z_v differs from each frame's."""
    model = tiny_model().eval()
    with torch.no_grad():
        for name, p in model.named_parameters():   # open the P-Adapters' gates (0 at init): I reaches Z_v
            if name.endswith(".alpha"):
                p.fill_(0.5)
        batch = tiny_batch(model, num_hr=2)
        z2, s2 = model.encode_visual(batch)
        z_a, s_a = model.encode_visual(dict(batch, hr=batch["hr"][:, :1]))
        z_b, s_b = model.encode_visual(dict(batch, hr=batch["hr"][:, 1:]))
    for t, a, b in zip(s2, s_a, s_b):
        assert torch.allclose(t, (a + b) / 2, atol=1e-5)
    assert (z2 - z_a).abs().max() > 1e-4 and (z2 - z_b).abs().max() > 1e-4
