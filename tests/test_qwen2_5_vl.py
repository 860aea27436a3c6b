"""Qwen2.5-VL as a base (hilmd.model.bases.qwen2_5_vl), on tiny random models built from config dicts.

What is checked against what:
* each packed token's (clip, t, h, w) against a reference that walks grid_thw window by window;
* the packed ST-Adapter against the plain ST-Adapter on the dense T x H x W grid;
* the packed P-Adapter: a token never attends to another clip's I (perturbing clip 1's I leaves clip
  0 unchanged), and a batch equals each clip alone;
* every alpha = 0: visual tokens and logits equal transformers' own forward (save_pretrained, loaded
  back through hilmd) bit for bit;
* the clip's pixels and its number of visual tokens against Qwen2-VL's own image processor;
* the tower never mixes temporal patches (why an ST-Adapter is something Qwen does not have).
"""

from __future__ import annotations

import numpy as np
import pytest
import torch

from hilmd.model.bases import qwen2_5_vl as q
from hilmd.model.st_adapter import STAdapter


def _model(**overrides):
    torch.manual_seed(0)
    return q.build(q.tiny_config(**overrides)).eval()


def _reference_places(grid_thw, merge: int, window_merged: int) -> torch.Tensor:
    """(entry, t, h, w) in window order, by walking each frame's windows (row-major over the window
    grid, the last row / column of windows cut short), each window's merge groups row-major and each
    group's m x m patches row-major: the order Qwen2.5-VL's tower runs its blocks in."""
    rows = []
    for e, (t, gh, gw) in enumerate(grid_thw.tolist()):
        mh, mw = gh // merge, gw // merge
        for tt in range(t):
            for wy in range(0, mh, window_merged):
                for wx in range(0, mw, window_merged):
                    for my in range(wy, min(wy + window_merged, mh)):
                        for mx in range(wx, min(wx + window_merged, mw)):
                            for dy in range(merge):
                                for dx in range(merge):
                                    rows.append((e, tt, my * merge + dy, mx * merge + dx))
    return torch.tensor(rows)


GRIDS = torch.tensor([[3, 8, 8], [1, 6, 10], [2, 4, 4]])   # 2x2 windows of merge groups; 6x10 cuts them short


def test_token_places_follow_the_window_order():
    vc = _model().config.vision_config
    window_merged = vc.window_size // vc.spatial_merge_size // vc.patch_size
    assert window_merged == 2
    places = q.token_places(GRIDS, vc)
    ref = _reference_places(GRIDS, vc.spatial_merge_size, window_merged)
    assert places.shape == (int(GRIDS.prod(-1).sum()), 4)
    assert torch.equal(places, ref)
    # the tower's own rotary positions (h, w per token, permuted the way it permutes its tokens) agree
    from transformers.vision_utils import get_vision_position_ids

    hw = get_vision_position_ids(GRIDS, vc.spatial_merge_size)
    assert torch.equal(hw[q.window_permutation(GRIDS, vc)], places[:, 2:])


def _dense_to_packed(dense: list[torch.Tensor], places: torch.Tensor) -> torch.Tensor:
    return torch.stack([dense[e][t, h, w] for e, t, h, w in places.tolist()])


@pytest.mark.parametrize("kernel", [(3, 1, 1), (3, 3, 3)])
def test_packed_st_adapter_equals_the_adapter_on_the_dense_grid(kernel):
    """HiLM-D's kernel (3, 1, 1), and one with spatial extent: Qwen's windows never cross a temporal
    patch and order every one alike, so a conv over time alone would survive a wrong spatial order;
    a spatial kernel needs each token's true (h, w)."""
    torch.manual_seed(1)
    vc = _model().config.vision_config
    grids = torch.tensor([[3, 8, 8], [2, 4, 4]])   # square grids: the plain ST-Adapter is the reference
    st = STAdapter(dim=12, bottleneck=6, kernel_t=3)
    st.conv = torch.nn.Conv3d(6, 6, kernel, padding=tuple(k // 2 for k in kernel), groups=6)
    with torch.no_grad():
        for p in st.parameters():
            p.normal_()
    dense = [torch.randn(t, h, w, 12) for t, h, w in grids.tolist()]
    # the tokens packed in the tower's order by the reference walk; the adapter finds their places itself
    places = _reference_places(grids, vc.spatial_merge_size, 2)
    with torch.no_grad():
        out = q.PackedSTAdapter(st)(_dense_to_packed(dense, places), q.token_places(grids, vc), grids)
        ref = [st(d.reshape(d.shape[0], -1, 12), num_frames=d.shape[0], has_cls=False).reshape(d.shape)
               for d in dense]
    torch.testing.assert_close(out, _dense_to_packed(ref, places), rtol=1e-5, atol=1e-5)
    assert not torch.allclose(out, _dense_to_packed(dense, places), atol=1e-3)   # the adapter did act


def _video(b: int, side: int = 112, seed: int = 0) -> torch.Tensor:
    g = torch.Generator().manual_seed(seed)
    return torch.rand(b, 5, 3, side, side, generator=g)


def _adapters(model, alpha: float | None, st_blocks=None):
    torch.manual_seed(2)
    ad = q.make_adapters(model.model.visual, spatial_dim=8, num_heads=2, st_blocks=st_blocks, st_dim=4)
    with torch.no_grad():
        for name, p in ad.named_parameters():
            if name.endswith("alpha"):
                p.fill_(alpha)
            elif "st_adapters" in name and alpha:
                p.normal_(std=0.1)
    return ad.eval()


def test_p_adapters_sit_at_the_full_attention_blocks_and_attend_their_own_clip_only():
    model = _model()
    video = _video(3)
    spatial = torch.randn(3, 7, 8)
    inputs = q.video_inputs(video, model.config.vision_config)
    with torch.no_grad():
        bare = q.visual_tokens(model, None, inputs)
    ad = _adapters(model, alpha=0.5)
    assert sorted(int(k) for k in ad.p_adapters) == [1, 3] == list(model.config.vision_config.fullatt_block_indexes)
    with torch.no_grad():
        out = q.visual_tokens(model, ad, inputs, spatial)
        spatial2 = spatial.clone()
        spatial2[1] = torch.randn(7, 8)
        out2 = q.visual_tokens(model, ad, inputs, spatial2)
        alone = [q.visual_tokens(model, ad, q.video_inputs(video[i:i + 1], model.config.vision_config),
                                 spatial[i:i + 1])[0] for i in range(3)]
    assert [len(o) for o in out] == [48, 48, 48]            # (3, 8, 8) / 2x2 per clip
    assert not torch.allclose(out[0], bare[0], atol=1e-4)   # the adapters act (alpha 0.5)
    assert torch.equal(out2[0], out[0]) and torch.equal(out2[2], out[2])
    assert not torch.allclose(out2[1], out[1], atol=1e-4)
    for i in range(3):
        torch.testing.assert_close(out[i], alone[i], rtol=1e-5, atol=1e-5)


def _prompt(model, n_visual: list[int], text: int = 5) -> tuple[torch.Tensor, torch.Tensor]:
    """Right-padded rows: text, <|vision_start|>, n placeholders, <|vision_end|>, text, answer."""
    c = model.config
    rows = []
    g = torch.Generator().manual_seed(3)
    for i, n in enumerate(n_visual):
        t = torch.randint(0, 1000, (text + i,), generator=g).tolist()
        a = torch.randint(0, 1000, (4 + 2 * i,), generator=g).tolist()
        rows.append(t[:2] + [c.vision_start_token_id] + [c.video_token_id] * n + [c.vision_end_token_id] + t[2:] + a)
    width = max(map(len, rows))
    ids = torch.zeros(len(rows), width, dtype=torch.long)
    mask = torch.zeros_like(ids)
    for i, r in enumerate(rows):
        ids[i, :len(r)] = torch.tensor(r)
        mask[i, :len(r)] = 1
    return ids, mask


def test_alpha_zero_is_transformers_own_forward(tmp_path):
    """Every alpha = 0 (P-Adapters with random attention, ST-Adapters at their zero start): the visual
    tokens and the logits equal Qwen2_5_VLForConditionalGeneration's own forward of the same folder."""
    from transformers import Qwen2_5_VLForConditionalGeneration

    _model().save_pretrained(tmp_path / "qwen")
    ours = q.build(pretrained=str(tmp_path / "qwen")).eval()
    theirs = Qwen2_5_VLForConditionalGeneration.from_pretrained(tmp_path / "qwen").eval()
    ad = _adapters(ours, alpha=0.0, st_blocks=[0, 2])
    assert ad.p_adapters and ad.st_adapters
    assert all(float(p.detach().abs().sum()) > 0 for n, p in ad.named_parameters() if n.endswith("attn.in_proj_weight"))
    vc = ours.config.vision_config
    video, spatial = _video(2), torch.randn(2, 7, 8)
    inputs = q.video_inputs(video, vc)
    ids, mask = _prompt(ours, q.num_visual_tokens(inputs["video_grid_thw"], vc.spatial_merge_size).tolist())
    with torch.no_grad():
        tokens = q.visual_tokens(ours, ad, inputs, spatial)
        emb = q.scatter_visual(ours, ids, ours.config.video_token_id, tokens)
        pos, _ = q.position_ids(ours, ids, mask, ours.config.video_token_id, inputs["video_grid_thw"],
                                inputs["second_per_grid_ts"])
        logits = ours(inputs_embeds=emb, attention_mask=mask, position_ids=pos).logits
        ref_tokens = theirs.model.get_video_features(inputs["pixel_values_videos"], inputs["video_grid_thw"])
        ref = theirs(input_ids=ids, attention_mask=mask, mm_token_type_ids=q.mm_token_types(ids, ours.config.video_token_id),
                     **inputs).logits
    for a, b in zip(tokens, ref_tokens.pooler_output, strict=True):
        assert torch.equal(a, b)
    assert torch.equal(logits, ref)
    # and the positions are mRoPE's, not a plain count (the clip's t / h / w rows differ)
    assert not torch.equal(pos[1], pos[2])


def test_clip_pixels_and_token_count_match_qwens_image_processor():
    """Qwen2-VL's own (PIL) image processor, offline: an image is a 1-frame clip whose temporal patch
    holds the frame twice, so a clip of one frame repeated has the processor's pixels; the number of
    visual tokens is the processor's patch count / merge^2, at 448 and at native 1000 (-> 1008)."""
    from transformers.models.qwen2_vl.image_processing_pil_qwen2_vl import Qwen2VLImageProcessorPil

    vc = _model().config.vision_config
    proc = Qwen2VLImageProcessorPil(min_pixels=q.RELEASE_MIN_PIXELS, max_pixels=q.RELEASE_MAX_PIXELS)
    img = np.random.default_rng(0).integers(0, 256, (448, 448, 3), dtype=np.uint8)
    ref = proc(images=[img], do_resize=False, return_tensors="pt")
    frame = torch.from_numpy(img).permute(2, 0, 1).float() / 255
    ours = q.video_inputs(frame[None, None].expand(1, 2, -1, -1, -1), vc)
    assert torch.equal(ours["video_grid_thw"], ref["image_grid_thw"])
    torch.testing.assert_close(ours["pixel_values_videos"], ref["pixel_values"], rtol=0, atol=1e-5)
    for side, resized, per_frame in ((448, 448, 256), (1000, 1008, 1296)):
        assert q.frame_side(side, vc) == resized
        n_proc = proc.get_number_of_image_patches(side, side) // vc.spatial_merge_size ** 2
        grid = torch.tensor([[1, resized // 14, resized // 14]])
        assert n_proc == per_frame == int(q.num_visual_tokens(grid, vc.spatial_merge_size)[0])
    assert Qwen2VLImageProcessorPil().get_number_of_image_patches(1000, 1000) == 70 * 70   # class default: 980
    # the 5-frame clip: the odd frame is the last one repeated, grid_t = 3, 3 x 256 tokens at 448
    clip = torch.rand(1, 5, 3, 448, 448)
    inp = q.video_inputs(clip, vc)
    assert inp["video_grid_thw"].tolist() == [[3, 32, 32]]
    assert int(q.num_visual_tokens(inp["video_grid_thw"], vc.spatial_merge_size)[0]) == 768
    patches = inp["pixel_values_videos"].view(3, 32 * 32, 3, 2, 14 * 14)
    assert torch.equal(patches[2, :, :, 0], patches[2, :, :, 1])         # (f4, f4)
    assert not torch.equal(patches[1, :, :, 0], patches[1, :, :, 1])     # (f2, f3)
    big = q.video_inputs(torch.rand(1, 5, 3, 1000, 1000), vc)
    assert big["video_grid_thw"].tolist() == [[3, 72, 72]]
    assert int(q.num_visual_tokens(big["video_grid_thw"], vc.spatial_merge_size)[0]) == 3 * 1296
    assert inp["second_per_grid_ts"].tolist() == [1.0]                   # 2 s clip, 5 frames, pairs


def test_qwen_tower_has_no_time_mixing():
    """Measured: changing frames 0-1 (temporal patch 0) changes only the t = 0 visual tokens. Every
    block's attention segments are single temporal patches; time meets only in the LLM (mRoPE)."""
    model = _model()
    vc = model.config.vision_config
    video = _video(1)
    video2 = video.clone()
    video2[:, :2] = torch.rand(1, 2, 3, 112, 112)
    with torch.no_grad():
        a = q.visual_tokens(model, None, q.video_inputs(video, vc))[0].view(3, 16, -1)
        b = q.visual_tokens(model, None, q.video_inputs(video2, vc))[0].view(3, 16, -1)
    assert not torch.allclose(a[0], b[0], atol=1e-4)
    assert torch.equal(a[1:], b[1:])


def test_bad_inputs_are_named():
    model = _model()
    with pytest.raises(ValueError, match="outside Qwen's 4 vision blocks"):
        q.make_adapters(model.model.visual, spatial_dim=8, num_heads=2, p_blocks=[4])
    ad = q.make_adapters(model.model.visual, spatial_dim=8, num_heads=2)
    with pytest.raises(ValueError, match="no spatial tokens I"):
        with ad.bind(None):
            pass
    ids, _ = _prompt(model, [47])
    with pytest.raises(ValueError, match=r"placeholders \[47\] per row do not match .*\[48\]"):
        q.scatter_visual(model, ids, model.config.video_token_id, [torch.zeros(48, 32)])
    with pytest.raises(ValueError, match="neither a release folder"):
        q.build()
