"""Tiny random HiLM-D models and batches for the model tests (CPU, seconds)."""

from __future__ import annotations

import copy
from pathlib import Path

import torch
import yaml

from hilmd.model import HiLMD

ROOT = Path(__file__).resolve().parents[1]


def _smoke_model() -> dict:
    """The smoke scale's model settings (configs/scale/smoke.yaml): the one source of the tiny sizes."""
    return yaml.safe_load((ROOT / "configs/scale/smoke.yaml").read_text())["model"]["init_args"]


# The smoke scale's sizes, with 3 frames and 2 P-Adapters (the unit tests' own choice: fewer frames
# make the temporal tests cheap, 2 adapters over 4 blocks leave blocks without one).
TINY = _smoke_model()
TINY["vision"]["num_frames"] = 3
TINY["spatial"]["num_p_adapters"] = 2

CAPTIONS = [
    "there is a pedestrian crossing the road. The ego car may move straight ahead. Please need to halt.",
    "the white truck is slowing down. The ego car may turn left. Please kindly give way.",
]
BOXES = [[0.1, 0.2, 0.3, 0.5], [0.5, 0.4, 0.9, 0.8]]


def tiny_settings(**overrides) -> dict:
    """TINY with per-group overrides, e.g. tiny_settings(spatial={"num_p_adapters": 4})."""
    s = copy.deepcopy(TINY)
    for group, values in overrides.items():
        s.setdefault(group, {}).update(values)
    return s


def tiny_model(seed: int = 0, **overrides) -> HiLMD:
    torch.manual_seed(seed)
    return HiLMD(**tiny_settings(**overrides))


def tiny_batch(model: HiLMD, seed: int = 0, hr_size: int = 64, num_hr: int = 1) -> dict:
    """A batch as docs/architecture.md fixes it, tokens from the model's own TextProcessor."""
    g = torch.Generator().manual_seed(seed)
    b = len(CAPTIONS)
    v = model.settings["vision"]
    size = model.vision.image_size
    tokens = model.text_processor(CAPTIONS, BOXES)
    return {
        "video": torch.rand(b, v.num_frames, 3, size, size, generator=g),
        "hr": torch.rand(b, num_hr, 3, hr_size, hr_size, generator=g),
        "box": torch.tensor(BOXES, dtype=torch.float32),
        "has_box": torch.ones(b, dtype=torch.bool),
        **tokens,
        "id": list(range(b)),
        "image_id": [f"img{i}" for i in range(b)],
        "caption": list(CAPTIONS),
        "prompt": [model.text_processor.prompt] * b,
    }


def perturb_zero_init(model: HiLMD, seed: int = 1) -> None:
    """Give the zero-initialised trainable tensors (ST-Adapter conv / biases, alpha, LoRA B) small
    random values, so that every trainable parameter gets a non-zero gradient on the first step."""
    g = torch.Generator().manual_seed(seed)
    with torch.no_grad():
        for _, p in model.named_parameters():
            if p.requires_grad and not p.any():
                p.copy_(torch.randn(p.shape, generator=g) * 0.1)


def assert_h_read_at_answer_end(model, batch: dict, end: int) -> None:
    """In a teacher-forced pass, each answer of ``batch`` is closed by token ``end`` (the chat template's
    answer end), which is supervised, and the detector's query H is the LLM's last-layer state there
    (found in input_ids, not through the TextProcessor's bookkeeping), not the token's before it."""
    seen, states = {}, {}
    hook = model.detector.register_forward_pre_hook(lambda _m, args: seen.update(h=args[0]))
    hook2 = model.llm.model.register_forward_hook(lambda _m, _a, out: states.update(h=out.hidden_states[-1]))
    try:
        with torch.no_grad():
            model(batch)
    finally:
        hook.remove()
        hook2.remove()
    ids, mask = batch["input_ids"], batch["attention_mask"]
    for i in range(ids.shape[0]):
        n = int(mask[i].sum())
        assert int(ids[i, n - 1]) == end and int(batch["labels"][i, n - 1]) == end
        assert torch.equal(seen["h"][i], states["h"][i, n - 1].float())
        assert not torch.allclose(seen["h"][i], states["h"][i, n - 2].float())
