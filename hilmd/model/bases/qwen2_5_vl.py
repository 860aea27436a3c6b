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
  Why the window order matters at all: Qwen's windows never cross a temporal patch and order every
  patch alike, so HiLM-D's kernel (3, 1, 1) alone would survive a wrong spatial order; a kernel with
  spatial extent would not (both are tested).
* With every alpha = 0 (and ST-Adapters at their zero initialisation) the visual tokens and the
  logits equal transformers' own ``Qwen2_5_VLForConditionalGeneration`` forward exactly
  (``tests/test_qwen2_5_vl.py``, and through ``HiLMD`` in ``tests/test_base_qwen2_5_vl.py``).
* The LLM (:class:`QwenLanguageModel`) reads the visual tokens at HiLM-D's placeholders (an added
  ``<image>`` token where Qwen's processor writes ``<|video_pad|>``: the embeddings there are replaced
  by the visual tokens either way) with mRoPE positions from the model's own ``get_rope_index``.

As registry entries (``llm.kind`` / ``vision.kind: qwen2_5_vl``, ``projection.type:
qwen2_5_vl_merger``, ``prompt.template: qwen2_5_vl``): the LLM kind does the one ``from_pretrained``
and hands the tower (merger replaced by :class:`GroupTokens`) and the merger over (``bases.Release``);
the vision kind brings its own stream (:class:`QwenVisionStream`, ``VisionTower.stream``). Random
(smoke / tiny): ``llm.config`` is the release's config as a dict (``text_config``, ``vision_config``);
the scale's tokenizer gets Qwen's chat / vision tokens added.
"""

from __future__ import annotations

import contextlib
from collections.abc import Iterator
from dataclasses import dataclass
from types import SimpleNamespace

import torch
import torch.nn.functional as F
from torch import nn

from hilmd.text import IMAGE_TOKEN

from ..llm import LANGUAGE_MODELS, LanguageModel, build_tokenizer
from ..p_adapter import PAdapter, p_adapter_blocks
from ..paths import local_path
from ..projection import PROJECTIONS, ProjectionInputs
from ..st_adapter import STAdapter
from ..vision import VISION_TOWERS, VisionTower
from .release import BASES, BaseSpec, Release, require_release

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


def frame_side(size: int, vision_config=None, min_pixels: int = RELEASE_MIN_PIXELS,
               max_pixels: int = RELEASE_MAX_PIXELS) -> int:
    """The side Qwen's processor resizes a size x size frame to: its own ``smart_resize`` (a multiple of
    patch x merge = 28 nearest to ``size``, within the pixel bounds; with the release's bounds
    1000 -> 1008, 448 -> 448). ``vision_config`` None: the releases' patch 14, merge 2."""
    from transformers.models.qwen2_vl.image_processing_pil_qwen2_vl import smart_resize

    factor = vision_config.patch_size * vision_config.spatial_merge_size if vision_config is not None else 28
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
def _on(index: torch.Tensor, device: torch.device) -> torch.Tensor:
    """An index tensor (built on the CPU from grid_thw) where the tokens are; meta tensors take CPU indices."""
    return index if device.type == "meta" else index.to(device)


class PackedPAdapter(nn.Module):
    """A P-Adapter (``p_adapter.PAdapter``, its parameters as they are) on a packed token sequence:
    token j attends to the spatial tokens of clip ``sample[j]`` only."""

    def __init__(self, adapter: PAdapter):
        super().__init__()
        self.adapter = adapter

    def forward(self, v: torch.Tensor, spatial: torch.Tensor, sample: torch.Tensor) -> torch.Tensor:
        """v: (T, C) packed tokens; spatial: B x N_sp x D_s; sample: (T,) CPU, clip of each token -> (T, C)."""
        b = spatial.shape[0]
        sample = sample.cpu()
        if len(sample) != v.shape[0]:
            raise ValueError(f"P-Adapter: {len(sample)} token places for {v.shape[0]} packed tokens")
        counts = torch.bincount(sample, minlength=b)
        if counts.numel() != b:
            raise ValueError(f"P-Adapter: tokens name clip {int(sample.max())} but I holds {b} clips")
        order = torch.argsort(sample, stable=True)
        s = sample[order]
        pos = torch.arange(len(order)) - (torch.cumsum(counts, 0) - counts)[s]
        order, s, pos = (_on(t, v.device) for t in (order, s, pos))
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
        """x: (T, C) packed tokens; places: (T, 4) CPU (clip entry, t, h, w); grid_thw: E x 3."""
        a = self.adapter
        dtype = a.down.weight.dtype
        places = places.cpu()
        h = a.down(x.to(dtype))                                              # T x r
        out = torch.empty_like(h)
        for e, (t, gh, gw) in enumerate(grid_thw.tolist()):
            idx = torch.nonzero(places[:, 0] == e).squeeze(1)
            tt, hh, ww = (_on(places[idx, k], x.device) for k in (1, 2, 3))
            idx = _on(idx, x.device)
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
        self._grid = grid.cpu()
        if self.p_adapters or self.st_adapters:
            self._places = token_places(self._grid, self.vision_config)
        return None

    def _sample_of_tokens(self) -> torch.Tensor:
        entry = self._places[:, 0]
        if self._entry_sample is None:
            return entry
        return self._entry_sample.cpu()[entry]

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


# =============================================================================================
# HiLM-D's parts: vision.kind / projection.type / llm.kind qwen2_5_vl (one release folder)
# =============================================================================================
BASE = "qwen2_5_vl"
# Qwen's chat-format tokens a random (smoke) model's built-in tokenizer is given, as the release has them.
SPECIAL_TOKENS = ("<|im_start|>", "<|im_end|>", "<|vision_start|>", "<|vision_end|>", "<|image_pad|>",
                  "<|video_pad|>")
CLIP_SECONDS = 2.0   # a DRAMA clip: 2 s, its L frames uniform over it, the last included


@dataclass
class VideoLayout:
    """What the LLM's mRoPE needs of the clip, written by the vision part: every clip's grid (t, h, w
    in patches) and seconds per temporal patch (``second_per_grid_ts``)."""

    grid: tuple[int, int, int] | None = None
    second_per_grid: float = 1.0

    def grid_thw(self, b: int) -> torch.Tensor:
        if self.grid is None:
            raise RuntimeError("qwen2_5_vl: the LLM reads visual tokens but vision.kind qwen2_5_vl was never built")
        return torch.tensor([self.grid] * b, dtype=torch.long)


class GroupTokens(nn.Module):
    """Stands in the tower for its patch merger (which moves to ``projection.type: qwen2_5_vl_merger``):
    each 2x2 merge group's tokens side by side, so the tower hands over (groups, m^2 * C) in the
    order the merger's output has (its ``argsort(window_index)`` is applied to the groups)."""

    def __init__(self, unit: int):
        super().__init__()
        self.unit = unit

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return x.reshape(-1, self.unit * x.shape[-1])


class QwenTower(nn.Module):
    """The release's vision transformer as ``vision.kind: qwen2_5_vl`` takes it (merger replaced)."""

    def __init__(self, visual: nn.Module, layout: VideoLayout):
        super().__init__()
        self.visual = visual
        self.layout = layout

    @property
    def config(self):
        return self.visual.config

    @property
    def encoder(self):
        """Its blocks (the adapters' places)."""
        return SimpleNamespace(layers=self.visual.blocks)

    def place_p_adapters(self, k: int) -> list[int]:
        """``spatial.num_p_adapters`` -> blocks: k of the full-attention blocks (7, 15, 23, 31 in the 7B),
        spread the way ``p_adapter_blocks`` spreads them over a ViT (the last always among them); more
        adapters than full-attention blocks: spread over every block."""
        full = default_p_adapter_blocks(self.config)
        if k <= len(full):
            return [full[i] for i in p_adapter_blocks(len(full), k)]
        return p_adapter_blocks(len(self.visual.blocks), k)


class QwenVisionStream(QwenVisionAdapters):
    """The temporal stream on Qwen2.5-VL's own tower (``VisionTower.stream``; TemporalStream's arguments).

    video B x L x 3 x S x S in [0, 1] -> Qwen's video input (the odd frame: the last repeated; frames
    resized to ``vision.input_size``, a multiple of 28) -> the tower with the adapters -> B x N_v x
    (m^2 C): each merge group's tokens in the merger's output order, for the merger (the projection).
    ``video: false`` reads the last frame alone (an image: the frame twice in its temporal patch).
    ``vision.pool_tokens`` and ``vision.config`` are not read (the release's merger and tower fix them)."""

    def __init__(self, vit: QwenTower, kind: str, num_frames: int, st_adapter: bool = False,
                 st_adapter_blocks: list[int] | None = None, st_adapter_dim: int = 384, st_kernel_t: int = 3,
                 p_adapters: dict[int, PAdapter] | None = None, pool_tokens: int | None = None,
                 input_size: int | None = None, gradient_checkpointing: bool = False, video: bool | None = None):
        if not isinstance(vit, QwenTower):
            raise TypeError(f"vision.kind {kind}: the tower must come from llm.kind {BASE}'s release")
        cfg = vit.config
        n_blocks = len(vit.visual.blocks)
        st = None
        if st_adapter:
            blocks = list(range(n_blocks)) if st_adapter_blocks is None else list(st_adapter_blocks)
            st = {b: STAdapter(cfg.hidden_size, st_adapter_dim, st_kernel_t) for b in sorted(set(blocks))}
        super().__init__(vit.visual, p_adapters, st)
        self.vit = vit
        self.kind = kind
        # vision.pool_tokens is not read: Qwen's own 2x2 merger sets its tokens (a scale overlay's pooling
        # budget for the CLIP-like towers does not apply, as vision.config does not)
        factor = cfg.patch_size * cfg.spatial_merge_size
        if input_size is None or input_size % factor:
            raise ValueError(f"vision.input_size: Qwen2.5-VL needs the frame side it reads, a multiple of "
                             f"patch x merge = {factor} (e.g. 448, or 1008 for a 1000^2 frame: frame_side), "
                             f"got {input_size}")
        self.video = True if video is None else bool(video)
        if st_adapter and not self.video:
            raise ValueError("vision.video: false (the last frame only) leaves ST-Adapters nothing to mix over time")
        self.input_frames = num_frames
        frames = num_frames if self.video else 1
        self.image_size = int(input_size)
        g = self.image_size // cfg.patch_size
        t = pad_frames(frames, cfg.temporal_patch_size) // cfg.temporal_patch_size
        self.grid = (t, g, g)
        self.unit = cfg.spatial_merge_size ** 2
        self.dim = cfg.hidden_size * self.unit
        self.num_frames = t                                   # temporal patches
        self.tokens_per_frame = g * g // self.unit
        self.num_tokens = t * self.tokens_per_frame
        self.second_per_grid = cfg.temporal_patch_size * CLIP_SECONDS / max(frames - 1, 1)
        vit.layout.grid, vit.layout.second_per_grid = self.grid, self.second_per_grid
        self._precomputed: dict[int, dict] = {}
        if gradient_checkpointing:
            from ..vision import _checkpointed

            for blk in vit.visual.blocks:
                blk.forward = _checkpointed(blk.forward)

    def _tower_kwargs(self, b: int, device: torch.device) -> dict:
        """grid_thw and what the tower derives from it, computed once per batch size on the CPU and
        handed to it precomputed (transformers' vision_utils accept them): its own helpers run
        ``.tolist()`` on the grid, which a meta batch (``hilmd.profiling``) cannot."""
        if b not in self._precomputed:
            from transformers.vision_utils import (
                get_vision_attention_seqlens,
                get_vision_position_ids,
                get_vision_window_index,
            )

            cfg = self.vision_config
            grid = torch.tensor([self.grid] * b, dtype=torch.long)
            window_index, cu_window = get_vision_window_index(grid, cfg.spatial_merge_size, cfg.window_size,
                                                              cfg.patch_size)
            cu, _ = get_vision_attention_seqlens(grid, cfg)
            self._precomputed[b] = dict(grid_thw=grid, window_index=window_index, cu_window_seqlens=cu_window,
                                        cu_seqlens=cu, position_ids=get_vision_position_ids(grid, cfg.spatial_merge_size))
        pre = dict(self._precomputed[b])
        pre["position_ids"] = pre["position_ids"].to(device)   # rotary angles: computed where the tokens are
        for k in ("window_index", "cu_window_seqlens", "cu_seqlens"):
            pre[k] = _on(pre[k], device)
        return pre

    def forward(self, video: torch.Tensor, spatial: torch.Tensor | None = None) -> torch.Tensor:
        if video.ndim != 5 or video.shape[2] != 3:
            raise ValueError(f"video must be B x L x 3 x S x S, got {tuple(video.shape)}")
        b, n = video.shape[:2]
        if n != self.input_frames:
            raise ValueError(f"the model is built for {self.input_frames} frames, the batch has {n}")
        frames = video if self.video else video[:, -1:]
        inputs = video_inputs(frames, self.vision_config, CLIP_SECONDS, side=self.image_size)
        kwargs = self._tower_kwargs(b, video.device)
        with self.bind(spatial):
            out = self.vit.visual(inputs["pixel_values_videos"].to(self.vit.visual.dtype), **kwargs).pooler_output
        return out.reshape(b, self.num_tokens, self.dim)


def _vision_from_release(release) -> nn.Module:
    return require_release(release, BASE, "vision.kind").take("vision", BASE, f"vision.kind {BASE}")


VISION_TOWERS.register(BASE, VisionTower(None, final_norm_on_tokens=False, from_release=_vision_from_release,
                                         stream=QwenVisionStream))


class QwenMerger(nn.Module):
    """``projection.type: qwen2_5_vl_merger``: the release's patch merger (RMSNorm per token, then an MLP
    over each 2x2 group) on the groups the tower hands over -> B x N_v x D_llm."""

    instruction_aware = False

    def __init__(self, merger: nn.Module, num_tokens: int, frozen: bool):
        super().__init__()
        self.merger = merger
        self.num_tokens = num_tokens
        self.frozen = frozen

    def trainable(self, name: str) -> bool:
        return not self.frozen

    def frozen_modules(self) -> list[nn.Module]:
        return [self.merger] if self.frozen else []

    def forward(self, v: torch.Tensor, prompts=None) -> torch.Tensor:
        b, n, d = v.shape
        width = self.merger.ln_q.weight.shape[0]
        return self.merger(v.reshape(b * n * d // width, width)).reshape(b, n, -1)


@PROJECTIONS.register("qwen2_5_vl_merger")
def _qwen_merger(x: ProjectionInputs) -> nn.Module:
    s = x.settings
    for key in ("pretrained", "proj_pretrained"):
        if getattr(x, key):
            raise ValueError(f"projection.type qwen2_5_vl_merger takes the release's patch merger: "
                             f"projection.{key} must be null, got {getattr(x, key)!r}")
    if s.instruction_aware:
        raise ValueError("projection.type qwen2_5_vl_merger does not read the prompt: instruction_aware must be false")
    merger = require_release(x.release, BASE, "projection.type").take("projection", BASE,
                                                                      "projection.type qwen2_5_vl_merger")
    if merger.hidden_size != x.vision_dim or merger.mlp[-1].out_features != x.llm_dim:
        raise ValueError(f"qwen2_5_vl_merger: the merger maps {merger.hidden_size} -> {merger.mlp[-1].out_features}, "
                         f"the tower gives {x.vision_dim} and the LLM takes {x.llm_dim}")
    return QwenMerger(merger, x.num_frames * x.tokens_per_frame, bool(s.frozen))


class QwenLanguageModel(LanguageModel):
    """``llm.kind: qwen2_5_vl``: the release minus its vision transformer, reading mRoPE positions.

    The positions of a prompt come from the model's own ``get_rope_index`` on the prompt's token ids
    (recorded by :meth:`embed`, which HiLMD calls on every prompt before the LLM reads it) with the
    clip's grid; tokens after the recorded ids (a generated answer read again) and decoding steps
    continue as text at index + the rope delta, as transformers' own decoding does."""

    def __init__(self, model: nn.Module, tokenizer, layout: VideoLayout, s):
        super().__init__(model, tokenizer, s.training, s.lora_r, s.lora_alpha, s.lora_dropout, s.lora_target_modules)
        self.layout = layout
        self._qwen = (model.model,)       # a tuple: not registered a second time
        self._prompt_ids: torch.Tensor | None = None
        model.model.register_forward_pre_hook(self._step_positions, with_kwargs=True)

    @property
    def placeholder_id(self) -> int:
        return self.tokenizer.convert_tokens_to_ids(IMAGE_TOKEN)

    def embed(self, ids: torch.Tensor) -> torch.Tensor:
        if not ids.is_meta and bool((ids == self.placeholder_id).any()):
            self._prompt_ids = ids
        return super().embed(ids)

    def mrope_positions(self, attention_mask: torch.Tensor) -> torch.Tensor:
        """3 x B x T positions for a sequence whose first columns are the last prompt :meth:`embed` saw."""
        b, t = attention_mask.shape
        index = (attention_mask.long().cumsum(-1) - 1).clamp(min=0)
        qwen = self._qwen[0]
        ids = self._prompt_ids
        if attention_mask.is_meta or ids is None:       # text only (or shapes only: hilmd.profiling)
            qwen.rope_deltas = torch.zeros(b, 1, dtype=torch.long, device=index.device)
            return index[None].expand(3, -1, -1)
        k = ids.shape[1]
        if ids.shape[0] != b or k > t:
            raise RuntimeError(f"qwen2_5_vl: the LLM reads {b} x {t} tokens but the last prompt embedded was "
                               f"{tuple(ids.shape)}")
        pos, deltas = qwen.get_rope_index(ids, mm_token_type_ids=mm_token_types(ids, self.placeholder_id),
                                          video_grid_thw=self.layout.grid_thw(b).to(ids.device),
                                          second_per_grid_ts=torch.full((b,), self.layout.second_per_grid),
                                          attention_mask=attention_mask[:, :k])
        qwen.rope_deltas = deltas
        if k < t:
            rest = (index[:, k:] + deltas.to(index.device)).masked_fill(attention_mask[:, k:] == 0, 0)
            pos = torch.cat([pos, rest[None].expand(3, -1, -1)], dim=2)
        return pos

    def _step_positions(self, module, args, kwargs):
        """A decoding step HiLMD runs itself (1-D position of one new token): index + the rope delta."""
        pos = kwargs.get("position_ids")
        if pos is None or pos.ndim != 2:
            return None
        if pos.shape[1] != 1 or module.rope_deltas is None:
            raise RuntimeError(f"qwen2_5_vl: 1-D positions for {pos.shape[1]} tokens reached the LLM; its mRoPE "
                               "needs the 3-D positions of QwenLanguageModel.mrope_positions")
        kwargs = dict(kwargs)
        kwargs["position_ids"] = (pos + module.rope_deltas.to(pos.device))[None].expand(3, -1, -1)
        return args, kwargs

    def forward(self, inputs_embeds, attention_mask, position_ids=None):
        if position_ids is None:
            position_ids = self.mrope_positions(attention_mask)
        return super().forward(inputs_embeds, attention_mask, position_ids)

    def generate(self, inputs_embeds, attention_mask, **kwargs) -> torch.Tensor:
        positions = self.mrope_positions(attention_mask)
        return self.model.generate(inputs_embeds=inputs_embeds, attention_mask=attention_mask,
                                   position_ids=positions, **kwargs)


def load_release(s) -> tuple[nn.Module, object, str]:
    """-> (Qwen2_5_VLForConditionalGeneration, tokenizer, source) from ``llm.pretrained`` or ``llm.config``
    (the release's config as a dict with ``text_config`` and ``vision_config``; random weights)."""
    from transformers import Qwen2_5_VLConfig

    from .llava import expect_config

    folder = local_path(s.pretrained)
    if folder:
        # llm.config beside the folder: what the row expects of its config.json (e.g. model_type)
        expect_config(folder, Qwen2_5_VLConfig.from_pretrained(folder).to_dict(), s.config or {})
        tokenizer = build_tokenizer(local_path(s.tokenizer) or folder)
        model = build(pretrained=folder, dtype=s.dtype)
        source = folder
    elif s.config and set(s.config) - {"model_type"}:
        tokenizer = build_tokenizer(local_path(s.tokenizer))
        missing = [t for t in SPECIAL_TOKENS if t not in tokenizer.get_vocab()]
        if missing:
            tokenizer.add_special_tokens({"additional_special_tokens": missing}, replace_extra_special_tokens=False)
        cfg = dict(s.config)
        if cfg.pop("model_type", BASE) != BASE:
            raise ValueError(f"llm.kind {BASE}: llm.config names model_type {s.config['model_type']!r}")
        if "text_config" not in cfg or "vision_config" not in cfg:
            raise ValueError(f"llm.kind {BASE}: llm.config is the release's config as a dict, with text_config and "
                             f"vision_config (got keys {sorted(cfg)})")
        text = dict(cfg["text_config"])
        text["vocab_size"] = max(int(text.get("vocab_size", 0)), len(tokenizer))
        ids = tokenizer.convert_tokens_to_ids
        cfg.update(text_config=text, image_token_id=ids("<|image_pad|>"), video_token_id=ids("<|video_pad|>"),
                   vision_start_token_id=ids("<|vision_start|>"), vision_end_token_id=ids("<|vision_end|>"))
        model = build(cfg, dtype=s.dtype)
        source = "random config"
    else:
        raise ValueError(f"llm.kind {BASE}: neither llm.pretrained (the release folder, e.g. Qwen2.5-VL-7B-Instruct) "
                         "nor llm.config (the release's config as a dict) is set")
    if type(model).__name__ != "Qwen2_5_VLForConditionalGeneration":
        raise ValueError(f"{source}: {BASE} expects a Qwen2_5_VLForConditionalGeneration, got {type(model).__name__}")
    return model, tokenizer, source


@LANGUAGE_MODELS.register(BASE)
def _qwen_lm(s) -> LanguageModel:
    model, tokenizer, source = load_release(s)
    # llm.dtype is the LLM's: the tower and the merger run in float32, as the other bases' ViTs and
    # projections do (the adapters beside them are float32; a trained merger is updated in float32)
    visual = model.model.visual.float()
    merger = visual.merger
    visual.merger = GroupTokens(visual.spatial_merge_unit)
    model.model.visual = None                  # the tower is the vision part's now
    layout = VideoLayout()
    lm = QwenLanguageModel(model, tokenizer, layout, s)
    lm.release = Release(BASE, source, model.config, {"vision": QwenTower(visual, layout), "projection": merger})
    lm.release_config = model.config
    return lm


def _smoke_config() -> dict:
    cfg = tiny_config()
    cfg["text_config"].pop("vocab_size")   # the tokenizer's (hilmd's built-in one at the smoke scale)
    return cfg


# the base as a whole (hilmd.model.bases.BASES): its parts, and a random release at the smoke sizes
BASES.register(BASE, BaseSpec(
    parts={"llm": {"kind": BASE}, "vision": {"kind": BASE}, "projection": {"type": "qwen2_5_vl_merger"},
           "prompt": {"template": "qwen2_5_vl"}},
    smoke={"llm": {"pretrained": None, "config": _smoke_config()},
           "vision": {"pretrained": None, "config": None, "pool_tokens": None, "st_adapter": False,
                      "num_frames": 5, "input_size": 112}}))
