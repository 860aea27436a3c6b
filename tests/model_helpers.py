"""Tiny random HiLM-D models and batches for the model tests (CPU, seconds)."""

from __future__ import annotations

import copy

import torch

from hilmd.model import HiLMD

TINY = {
    "vision": {"config": {"hidden_size": 32, "intermediate_size": 64, "num_hidden_layers": 4,
                          "num_attention_heads": 2, "image_size": 32, "patch_size": 8},
               "num_frames": 3, "st_adapter_dim": 8, "pool_tokens": 4},
    "spatial": {"config": {"widths": [8, 16, 32, 64], "depths": [1, 1, 1, 1]}, "dim": 16, "num_heads": 2,
                "num_p_adapters": 2},
    "projection": {"num_query_tokens": 4,
                   "config": {"hidden_size": 16, "num_hidden_layers": 1, "num_attention_heads": 2,
                              "intermediate_size": 32}},
    "llm": {"config": {"model_type": "llama", "hidden_size": 32, "intermediate_size": 64,
                       "num_hidden_layers": 2, "num_attention_heads": 2, "num_key_value_heads": 2,
                       "max_position_embeddings": 256}, "lora_r": 2, "lora_alpha": 4},
    "detector": {"dim": 16, "num_heads": 2, "num_bins": 32},
    "generation": {"max_new_tokens": 8},
}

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
