"""MiniGPT-4 (Vision-CAIR, ``minigpt4/models/mini_gpt4.py``): LAVIS's EVA ViT-g + BLIP-2's stage-1
Q-Former + MiniGPT-4's own ``llama_proj`` (768 -> the Vicuna width), Vicuna kept as it is.

Inputs: ``eva_vit_g.pth`` (the bare EVA ViT-g state dict), ``blip2_pretrained_flant5xxl.pth`` (BLIP-2's
stage-1 file: ``Qformer.bert.*``, ``query_tokens``, ``ln_vision.*``, and the heads MiniGPT-4 drops),
``pretrained_minigpt4*.pth`` (MiniGPT-4's training checkpoint, only the trainable ``llama_proj.*``).
MiniGPT-4 loads them in this order with ``strict=False``; so do we.
"""

from __future__ import annotations

from pathlib import Path

from transformers import Blip2QFormerModel

from .common import Part, Plan, Source, classify_leftovers
from .lavis import (
    STAGE1_HEADS,
    STAGE2_LLM,
    image_tower,
    llm_hidden_size,
    projection_state,
    qformer_text_reason,
    vit_block_reason,
)


def plan_minigpt4(eva_vit: Source, qformer: Source, minigpt4: Source, llm: str | None = None,
                  vit_layers: int | None = None, vit_heads: int | None = None,
                  qformer_heads: int | None = None) -> Plan:
    report, names, home, used, vision, qcfg, qstate = image_tower(
        eva_vit, qformer, minigpt4, "minigpt4", "--minigpt4", ("llama_proj.",), vit_layers, vit_heads, qformer_heads)
    nq = names["query_tokens"][1].shape[1]
    llm_dim = names["llama_proj.weight"][1].shape[0]
    proj = projection_state("projection", names, {
        "query_tokens": ("query_tokens", (1, nq, qcfg.hidden_size)),
        "proj.weight": ("llama_proj.weight", (llm_dim, qcfg.hidden_size)),
        "proj.bias": ("llama_proj.bias", (llm_dim,)),
    }, report, used, home)
    meta = llm_hidden_size(llm, llm_dim, str(minigpt4.path))
    unknown = classify_leftovers(names, used, [
        vit_block_reason(vision.config.num_hidden_layers),
        qformer_text_reason("qformer", "Qformer.bert.", "MiniGPT-4"),
        (*STAGE1_HEADS[:2], STAGE1_HEADS[2] + ": MiniGPT-4 drops them"),
        (*STAGE2_LLM[:2], STAGE2_LLM[2] + ": MiniGPT-4 uses its own llama_proj and Vicuna"),
    ], report)
    qformer_part = Part("qformer", Blip2QFormerModel, qcfg, qstate, {"hilmd_projection.safetensors": proj})
    paths = {"vision": {"pretrained": "DIR/vision"}, "projection": {"pretrained": "DIR/qformer"}}
    if llm is not None:
        paths["llm"] = {"pretrained": str(Path(llm).resolve())}
    return Plan("minigpt4", [vision, qformer_part], report,
                {"--eva-vit": eva_vit.path, "--qformer": qformer.path, "--minigpt4": minigpt4.path},
                paths, meta | {"unrecognised": unknown})
