"""Qwen2.5-VL as a HiLM-D base: its own vision transformer, patch merger and mRoPE LLM, as shipped.

The release folder (e.g. ``Qwen2.5-VL-7B-Instruct``) is loaded with
``Qwen2_5_VLForConditionalGeneration.from_pretrained(folder)``; nothing of its code is copied. What
HiLM-D adds lives beside it and is attached with module hooks, so the tower's own weights and state
dict stay untouched:

* The clip goes through the model's own **video** input (:func:`video_inputs`): the L frames are
  patchified in the layout of Qwen's video processor (temporal patch 2, patch 14, 2x2 merge groups
  block-major) into ``pixel_values_videos`` with ``video_grid_thw`` and ``second_per_grid_ts``.
  L = 5 is odd: like Qwen's own video processor we **repeat the last frame** (the HR frame, the one
  the box is drawn on) to 6, so the temporal patches are (f0, f1), (f2, f3), (f4, f4): grid_t = 3.
* Side lengths must be multiples of patch x merge = 28; another size is resized (bicubic, antialiased)
  to the side :func:`frame_side` gives: Qwen's own ``smart_resize`` with the release's pixel bounds
  (1000 -> 1008, 448 -> 448; the processor class's default bound would give 980).
* Inside the tower, tokens are one **packed** (total_tokens, dim) sequence holding every clip of the
  batch, permuted into **window order** (windows of 112 px, each made of 2x2 merge groups).
  :func:`token_places` gives each packed token its clip and its (t, h, w) place from ``grid_thw``
  and the tower's own window index; every adapter reads it.
* **P-Adapters** (Eq. 2) at configurable blocks, by default the tower's ``fullatt_block_indexes``
  (the blocks that attend across the whole frame): a forward hook on the block adds
  ``alpha * CrossAttn(LN(V), LN(I))`` where each token attends to the spatial tokens I of ITS OWN
  clip only (the packed tokens are gathered per clip, padded, attended, scattered back).
* **ST-Adapters** (Eq. 1), optional: Qwen's tower never mixes temporal patches (each t is its own
  attention segment in the windowed AND the full-attention blocks: ``test_qwen_tower_has_no_time_mixing``
  measures it); its only temporal path is the patch embedding's pair of frames and the LLM's mRoPE
  time axis. An ST-Adapter's temporal convolution needs each token's (t, h, w): the packed,
  window-ordered tokens are scattered into a dense T x H x W grid per clip, convolved over time and
  gathered back into window order (:class:`PackedSTAdapter`). The table's Qwen rows leave it off
  (the base's own temporal path, as shipped); it exists so that the "+ST" question can be asked.
* With every alpha = 0 (and ST-Adapters at their zero initialisation) the visual tokens and the
  logits equal transformers' own ``Qwen2_5_VLForConditionalGeneration`` forward exactly
  (``tests/test_qwen2_5_vl.py``).
* The LLM reads the visual tokens at the ``<|video_pad|>`` placeholders with mRoPE positions from
  the model's own ``get_rope_index`` (:meth:`QwenBase.position_ids`).
"""

from __future__ import annotations

import contextlib
from collections.abc import Iterator

import torch
import torch.nn.functional as F
from torch import nn

from ..p_adapter import PAdapter
from ..st_adapter import STAdapter

# Qwen2-VL / Qwen2.5-VL image and video processors normalise with OpenAI CLIP's statistics.
QWEN_MEAN = (0.48145466, 0.4578275, 0.40821073)
QWEN_STD = (0.26862954, 0.26130258, 0.27577711)


# =============================================================================================
# building: the release folder as shipped, or a random model from config dicts
# =============================================================================================
def tiny_config(vocab_size: int = 1100, **overrides) -> dict:
    """A random Qwen2.5-VL small enough for CPU tests and the smoke scale (all the release's parts:
    window attention with full-attention blocks, 2x2 merger, temporal patch 2, mRoPE)."""
    cfg = dict(
        vision_config=dict(depth=4, hidden_size=32, intermediate_size=64, num_heads=2, out_hidden_size=32,
                           patch_size=14, spatial_merge_size=2, temporal_patch_size=2, window_size=56,
                           fullatt_block_indexes=[1, 3], tokens_per_second=2),
        text_config=dict(vocab_size=vocab_size, hidden_size=32, intermediate_size=64, num_hidden_layers=2,
                         num_attention_heads=2, num_key_value_heads=1, max_position_embeddings=4096,
                         rope_scaling={"type": "mrope", "mrope_section": [2, 3, 3]},
                         bos_token_id=None, eos_token_id=None, pad_token_id=None),
        image_token_id=vocab_size - 4, video_token_id=vocab_size - 3,
        vision_start_token_id=vocab_size - 2, vision_end_token_id=vocab_size - 1,
    )
    for k, v in overrides.items():
        if isinstance(v, dict) and isinstance(cfg.get(k), dict):
            cfg[k] = {**cfg[k], **v}
        else:
            cfg[k] = v
    return cfg


def build(config: dict | None = None, pretrained: str | None = None, dtype: str | None = None) -> nn.Module:
    """``Qwen2_5_VLForConditionalGeneration`` from a local release folder, or random of ``config``."""
    from transformers import Qwen2_5_VLConfig, Qwen2_5_VLForConditionalGeneration

    torch_dtype = getattr(torch, dtype) if dtype else None
    if pretrained:
        return Qwen2_5_VLForConditionalGeneration.from_pretrained(pretrained, dtype=torch_dtype)
    if not config:
        raise ValueError("qwen2_5_vl: neither a release folder (pretrained) nor a config dict is set; a random "
                         "model of the default config would be the 7B")
    model = Qwen2_5_VLForConditionalGeneration(Qwen2_5_VLConfig(**config))
    return model.to(torch_dtype) if torch_dtype else model


# =============================================================================================
# the clip through Qwen's video input
# =============================================================================================
# The pixel bounds of the Qwen2.5-VL releases' preprocessor_config.json (min 56^2, max 3584^2). The
# processor class's own default max (1280 merged tokens = 1,003,520 px) would cut a 1000^2 frame to
# 980^2, and its video processor's (768 merged tokens per frame = 602,112 px) to 756^2.
RELEASE_MIN_PIXELS = 3136
RELEASE_MAX_PIXELS = 12845056


def frame_side(size: int, vision_config, min_pixels: int = RELEASE_MIN_PIXELS,
               max_pixels: int = RELEASE_MAX_PIXELS) -> int:
    """The side Qwen's processor resizes a size x size frame to: its own ``smart_resize`` (a multiple of
    patch x merge = 28 nearest to ``size``, within the pixel bounds; with the release's bounds
    1000 -> 1008, 448 -> 448)."""
    from transformers.models.qwen2_vl.image_processing_pil_qwen2_vl import smart_resize

    factor = vision_config.patch_size * vision_config.spatial_merge_size
    h, _ = smart_resize(size, size, factor=factor, min_pixels=min_pixels, max_pixels=max_pixels)
    return h


def pad_frames(num_frames: int, temporal_patch_size: int) -> int:
    """Frames after Qwen's padding to a multiple of the temporal patch (the last frame repeated)."""
    return num_frames + (-num_frames % temporal_patch_size)


def video_inputs(video: torch.Tensor, vision_config, clip_seconds: float = 2.0,
                 side: int | None = None) -> dict[str, torch.Tensor]:
    """video B x L x 3 x S x S in [0, 1] -> Qwen's ``pixel_values_videos`` (B*T*H*W patches x
    3*tp*14*14), ``video_grid_thw`` (B x 3: one video per clip) and ``second_per_grid_ts`` (B).

    The layout is Qwen2-VL's video processor's ``patchify``; frames are resized to ``side`` (default
    :func:`frame_side` of S) and normalised with its mean / std; an odd L repeats the last frame
    (as the processor does); L frames spread over ``clip_seconds`` give ``tp * clip_seconds / (L-1)``
    seconds per temporal patch (DRAMA: 2 s, 5 frames -> 1.0 s)."""
    if video.ndim != 5 or video.shape[2] != 3:
        raise ValueError(f"video must be B x L x 3 x S x S, got {tuple(video.shape)}")
    b, n, c, s, s2 = video.shape
    if s != s2:
        raise ValueError(f"Qwen's video input here takes square frames, got {s} x {s2}")
    p, m, tp = vision_config.patch_size, vision_config.spatial_merge_size, vision_config.temporal_patch_size
    side = side or frame_side(s, vision_config)
    if side % (p * m):
        raise ValueError(f"the frame side {side} is not a multiple of patch x merge = {p * m}")
    x = video
    if side != s:
        x = F.interpolate(x.flatten(0, 1), size=(side, side), mode="bicubic", align_corners=False,
                          antialias=True).clamp(0, 1).unflatten(0, (b, n))
    mean = x.new_tensor(QWEN_MEAN).view(1, 1, 3, 1, 1)
    std = x.new_tensor(QWEN_STD).view(1, 1, 3, 1, 1)
    x = (x - mean) / std
    if pad := -n % tp:
        x = torch.cat([x, x[:, -1:].expand(-1, pad, -1, -1, -1)], dim=1)
    t, g = x.shape[1] // tp, side // p
    patches = x.reshape(b, t, tp, c, g // m, m, p, g // m, m, p)
    patches = patches.permute(0, 1, 4, 7, 5, 8, 3, 2, 6, 9).reshape(b * t * g * g, c * tp * p * p)
    grid = torch.tensor([[t, g, g]] * b, dtype=torch.long, device=video.device)
    spg = tp * clip_seconds / max(n - 1, 1)
    return {"pixel_values_videos": patches, "video_grid_thw": grid,
            "second_per_grid_ts": torch.full((b,), spg, dtype=torch.float32, device=video.device)}


def num_visual_tokens(grid_thw: torch.Tensor, merge: int) -> torch.Tensor:
    """Visual tokens the LLM reads per grid entry: t * h * w / merge^2 (the merger's 2x2 groups)."""
    return grid_thw.prod(-1) // (merge * merge)


# =============================================================================================
# where each packed, window-ordered token of the tower sits
# =============================================================================================
def window_permutation(grid_thw: torch.Tensor, vision_config) -> torch.Tensor:
    """The token-level permutation the tower applies before its blocks: ``x_window = x_patch[perm]``
    (transformers' own window index over merge groups, expanded to the groups' m^2 tokens)."""
    from transformers.vision_utils import get_vision_window_index

    m = vision_config.spatial_merge_size
    window_index, _ = get_vision_window_index(grid_thw, spatial_merge_size=m, window_size=vision_config.window_size,
                                              patch_size=vision_config.patch_size)
    unit = m * m
    return (window_index.to(grid_thw.device)[:, None] * unit + torch.arange(unit, device=grid_thw.device)).flatten()


def token_places(grid_thw: torch.Tensor, vision_config) -> torch.Tensor:
    """(total_tokens, 4) long: (grid entry, t, h, w) of every token in the tower's window order.

    In patch order (the processor's), entry e's t*h*w tokens come in a row, each frame block-major over
    2x2 merge groups (transformers' own vision position ids); the window permutation then reorders
    them within each entry."""
    from transformers.vision_utils import get_vision_position_ids

    thw = get_vision_position_ids(grid_thw, vision_config.spatial_merge_size, include_temporal=True)
    entry = torch.repeat_interleave(torch.arange(len(grid_thw), device=grid_thw.device), grid_thw.prod(-1))
    places = torch.cat([entry[:, None], thw.to(entry.device)], dim=1)
    return places[window_permutation(grid_thw, vision_config)]


# =============================================================================================
# adapters on the packed sequence
# =============================================================================================
class PackedPAdapter(nn.Module):
    """A P-Adapter (``p_adapter.PAdapter``, its parameters as they are) on a packed token sequence:
    token j attends to the spatial tokens of clip ``sample[j]`` only."""

    def __init__(self, adapter: PAdapter):
        super().__init__()
        self.adapter = adapter

    def forward(self, v: torch.Tensor, spatial: torch.Tensor, sample: torch.Tensor) -> torch.Tensor:
        """v: (T, C) packed tokens; spatial: B x N_sp x D_s; sample: (T,) clip of each token -> (T, C)."""
        b = spatial.shape[0]
        order = torch.argsort(sample, stable=True)
        s = sample[order]
        counts = torch.bincount(sample, minlength=b)
        if counts.numel() != b:
            raise ValueError(f"P-Adapter: tokens name clip {int(sample.max())} but I holds {b} clips")
        start = torch.cumsum(counts, 0) - counts
        pos = torch.arange(len(order), device=v.device) - start[s]
        dtype = self.adapter.norm_v.weight.dtype
        padded = v.new_zeros(b, int(counts.max()), v.shape[-1], dtype=dtype)
        padded[s, pos] = v[order].to(dtype)
        out = self.adapter(padded, spatial.to(dtype))                        # v + alpha * CrossAttn
        result = torch.empty_like(v)
        result[order] = out[s, pos].to(v.dtype)
        return result


class PackedSTAdapter(nn.Module):
    """An ST-Adapter (``st_adapter.STAdapter``) on a packed, window-ordered sequence: x + ST(x) with
    the temporal convolution over each token's real (t, h, w) neighbours of its own clip."""

    def __init__(self, adapter: STAdapter):
        super().__init__()
        self.adapter = adapter

    def forward(self, x: torch.Tensor, places: torch.Tensor, grid_thw: torch.Tensor) -> torch.Tensor:
        a = self.adapter
        dtype = a.down.weight.dtype
        h = a.down(x.to(dtype))                                              # T x r
        out = torch.empty_like(h)
        for e, (t, gh, gw) in enumerate(grid_thw.tolist()):
            idx = torch.nonzero(places[:, 0] == e).squeeze(1)
            tt, hh, ww = places[idx, 1], places[idx, 2], places[idx, 3]
            dense = h.new_zeros(t, gh, gw, h.shape[-1])
            dense[tt, hh, ww] = h[idx]
            y = a.conv(dense.permute(3, 0, 1, 2)[None])[0].permute(1, 2, 3, 0)   # t x gh x gw x r
            out[idx] = y[tt, hh, ww]
        return x + a.up(out).to(x.dtype)


class QwenVisionAdapters(nn.Module):
    """HiLM-D's adapters on Qwen2.5-VL's vision tower, attached with hooks (the tower is not changed).

    A pre-hook on the tower reads ``grid_thw`` and computes every token's (clip, t, h, w); P-Adapter
    hooks on block outputs, ST-Adapter pre-hooks on block inputs. The spatial tokens I and which clip
    each grid entry belongs to are given for one call with :meth:`bind`."""

    def __init__(self, visual: nn.Module, p_adapters: dict[int, PAdapter] | None = None,
                 st_adapters: dict[int, STAdapter] | None = None):
        super().__init__()
        n = len(visual.blocks)
        for name, given in (("P-Adapter", p_adapters), ("ST-Adapter", st_adapters)):
            bad = [k for k in (given or {}) if not 0 <= k < n]
            if bad:
                raise ValueError(f"{name} blocks {bad} outside Qwen's {n} vision blocks")
        self.p_adapters = nn.ModuleDict({str(k): PackedPAdapter(v) for k, v in sorted((p_adapters or {}).items())})
        self.st_adapters = nn.ModuleDict({str(k): PackedSTAdapter(v) for k, v in sorted((st_adapters or {}).items())})
        self.vision_config = visual.config
        self._spatial: torch.Tensor | None = None
        self._entry_sample: torch.Tensor | None = None
        self._grid: torch.Tensor | None = None
        self._places: torch.Tensor | None = None
        self._handles = [visual.register_forward_pre_hook(self._read_grid, with_kwargs=True)]
        for k in range(n):
            if str(k) in self.st_adapters:
                self._handles.append(visual.blocks[k].register_forward_pre_hook(self._st_hook(str(k)),
                                                                                with_kwargs=True))
            if str(k) in self.p_adapters:
                self._handles.append(visual.blocks[k].register_forward_hook(self._p_hook(str(k))))

    def remove(self) -> None:
        for h in self._handles:
            h.remove()
        self._handles = []

    @contextlib.contextmanager
    def bind(self, spatial: torch.Tensor | None, entry_sample: torch.Tensor | None = None) -> Iterator[None]:
        """For the tower calls inside: the spatial tokens I (B x N_sp x D_s) and the clip of each grid
        entry (default: entry e is clip e, one video per clip)."""
        if self.p_adapters and spatial is None:
            raise ValueError("P-Adapters are built on Qwen's tower but no spatial tokens I were given")
        self._spatial, self._entry_sample = spatial, entry_sample
        try:
            yield
        finally:
            self._spatial = self._entry_sample = self._grid = self._places = None

    def _read_grid(self, module, args, kwargs):
        grid = kwargs.get("grid_thw", args[1] if len(args) > 1 else None)
        if grid is None:
            raise RuntimeError("Qwen's vision tower was called without grid_thw")
        self._grid = grid
        self._places = token_places(grid, self.vision_config) if (self.p_adapters or self.st_adapters) else None
        return None

    def _sample_of_tokens(self) -> torch.Tensor:
        entry = self._places[:, 0]
        if self._entry_sample is None:
            return entry
        return self._entry_sample.to(entry.device)[entry]

    def _p_hook(self, key: str):
        def hook(module, args, output):
            if self._spatial is None:
                raise RuntimeError("P-Adapters are built on Qwen's tower but it runs outside bind(spatial)")
            hidden = output[0] if isinstance(output, tuple) else output
            new = self.p_adapters[key](hidden, self._spatial, self._sample_of_tokens())
            return (new, *output[1:]) if isinstance(output, tuple) else new

        return hook

    def _st_hook(self, key: str):
        def hook(module, args, kwargs):
            if self._places is None:
                raise RuntimeError("ST-Adapter hook ran before the tower's grid was read")
            if args:
                return (self.st_adapters[key](args[0], self._places, self._grid), *args[1:]), kwargs
            kwargs = dict(kwargs)
            kwargs["hidden_states"] = self.st_adapters[key](kwargs["hidden_states"], self._places, self._grid)
            return args, kwargs

        return hook


def default_p_adapter_blocks(vision_config) -> list[int]:
    """Qwen's full-attention blocks (7, 15, 23, 31 in the 7B): where a token sees its whole frame."""
    return [int(b) for b in vision_config.fullatt_block_indexes]


def make_adapters(visual: nn.Module, spatial_dim: int | None = None, num_heads: int = 8, alpha_gate: bool = True,
                  p_blocks: list[int] | None = None, st_blocks: list[int] | None = None, st_dim: int = 384,
                  st_kernel_t: int = 3) -> QwenVisionAdapters:
    """The adapters of one HiLM-D model on Qwen's tower: P-Adapters (dim = the tower's width, keys of
    ``spatial_dim``) at ``p_blocks`` (None: the full-attention blocks; [] or spatial_dim None: none),
    ST-Adapters at ``st_blocks`` (None: none)."""
    dim = visual.config.hidden_size
    if spatial_dim is None:
        p = {}
    else:
        blocks = default_p_adapter_blocks(visual.config) if p_blocks is None else list(p_blocks)
        p = {k: PAdapter(dim, spatial_dim, num_heads, gated=alpha_gate) for k in blocks}
    st = {k: STAdapter(dim, st_dim, st_kernel_t) for k in (st_blocks or [])}
    return QwenVisionAdapters(visual, p, st)


def visual_tokens(model: nn.Module, adapters: QwenVisionAdapters | None, inputs: dict[str, torch.Tensor],
                  spatial: torch.Tensor | None = None) -> list[torch.Tensor]:
    """Each clip's visual tokens after the patch merger (the LLM's width), in the model's own order:
    the model's ``get_video_features`` with the adapters bound to I."""
    qwen = model.model
    ctx = adapters.bind(spatial) if adapters is not None else contextlib.nullcontext()
    with ctx:
        out = qwen.get_video_features(inputs["pixel_values_videos"], inputs["video_grid_thw"])
    return list(out.pooler_output)


def scatter_visual(model: nn.Module, input_ids: torch.Tensor, placeholder_id: int,
                   tokens: list[torch.Tensor]) -> torch.Tensor:
    """Text embeddings with the clips' visual tokens at the placeholders (counts checked per row)."""
    emb = model.get_input_embeddings()(input_ids)
    mask = input_ids == placeholder_id
    per_row = mask.sum(1).tolist()
    want = [len(t) for t in tokens]
    if per_row != want:
        raise ValueError(f"qwen2_5_vl: visual placeholders {per_row} per row do not match the clips' visual "
                         f"tokens {want} (t*h*w/merge^2 of video_grid_thw)")
    return emb.masked_scatter(mask[..., None], torch.cat(tokens).to(emb.dtype))


# =============================================================================================
# the LLM side: placeholders and mRoPE positions from the model's own rope index
# =============================================================================================
def mm_token_types(input_ids: torch.Tensor, placeholder_id: int) -> torch.Tensor:
    """Qwen's ``mm_token_type_ids``: 2 (video) at the visual placeholders, 0 (text) elsewhere."""
    return (input_ids == placeholder_id).to(torch.int32) * 2


def position_ids(model: nn.Module, input_ids: torch.Tensor, attention_mask: torch.Tensor, placeholder_id: int,
                 video_grid_thw: torch.Tensor, second_per_grid_ts: torch.Tensor | None) -> tuple[torch.Tensor,
                                                                                                    torch.Tensor]:
    """3 x B x T mRoPE positions and the rope deltas (B x 1), from the model's own ``get_rope_index``."""
    qwen = model.model if hasattr(model, "model") and hasattr(model.model, "get_rope_index") else model
    return qwen.get_rope_index(input_ids, mm_token_type_ids=mm_token_types(input_ids, placeholder_id),
                               video_grid_thw=video_grid_thw, second_per_grid_ts=second_per_grid_ts,
                               attention_mask=attention_mask)
