"""Video-LLaMA (DAMO-NLP-SG, ``video_llama/models/video_llama.py``), vision-language branch: the image
tower of BLIP-2 (EVA ViT-g + the stage-1 Q-Former, both frozen), then per frame a learned frame
position embedding (``video_frame_position_embedding``, 32 x 768) added to the 32 query outputs, a
2-layer video Q-Former (``video_Qformer.bert.*``, cross-attention in every layer, reading the 768-wide
frame queries) with its own 32 queries, and ``llama_proj`` (768 -> 4096).

Inputs: ``eva_vit_g.pth`` and ``blip2_pretrained_flant5xxl.pth`` as for MiniGPT-4 (Video-LLaMA loads its
image Q-Former from BLIP-2's stage-1 file), and the Video-LLaMA checkpoint (e.g.
``finetune-vicuna7b-v2.pth``), loaded last with ``strict=False``. The audio branch (ImageBind, the
audio Q-Former) is left out by design.
"""

from __future__ import annotations

from pathlib import Path

from transformers import Blip2QFormerModel

from .common import (
    CheckpointError,
    Part,
    Plan,
    Source,
    build_state,
    classify_leftovers,
    expected_state,
)
from .lavis import (
    STAGE1_HEADS,
    STAGE2_LLM,
    image_tower,
    llm_hidden_size,
    projection_state,
    qformer_config,
    qformer_rule,
    qformer_text_reason,
    vit_block_reason,
)

VIDEO = "video_Qformer.bert."


def plan_video_llama(eva_vit: Source, qformer: Source, video_llama: Source, llm: str | None = None,
                     vit_layers: int | None = None, vit_heads: int | None = None,
                     qformer_heads: int | None = None) -> Plan:
    report, names, home, used, vision, qcfg, qstate = image_tower(
        eva_vit, qformer, video_llama, "video_llama", "--video-llama", ("video_", "llama_proj."),
        vit_layers, vit_heads, qformer_heads)
    nq = names["query_tokens"][1].shape[1]
    image_proj = projection_state("projection", names, {
        "query_tokens": ("query_tokens", (1, nq, qcfg.hidden_size))}, report, used, home)

    vfile = str(video_llama.path)
    vcfg = qformer_config(names, VIDEO, "video_query_tokens", vfile, 1, qformer_heads)
    if vcfg.encoder_hidden_size != qcfg.hidden_size:
        raise CheckpointError(f"{vfile}: the video Q-Former reads {vcfg.encoder_hidden_size}-wide frame queries, "
                              f"the image Q-Former in {qformer.path} writes {qcfg.hidden_size}-wide ones")
    vstate = build_state("video_qformer", expected_state(Blip2QFormerModel, vcfg), qformer_rule(VIDEO),
                         names, report, used, home)
    if "video_frame_position_embedding.weight" not in names:
        raise CheckpointError(f"{vfile}: no video_frame_position_embedding.weight")
    if "llama_proj.weight" not in names:
        raise CheckpointError(f"{vfile}: no llama_proj.weight")
    nv = names["video_query_tokens"][1].shape[1]
    frames = names["video_frame_position_embedding.weight"][1].shape[0]
    llm_dim = names["llama_proj.weight"][1].shape[0]
    w = vcfg.hidden_size
    video_proj = projection_state("video_projection", names, {
        "query_tokens": ("video_query_tokens", (1, nv, w)),
        "frame_position_embedding": ("video_frame_position_embedding.weight", (frames, qcfg.hidden_size)),
        "proj.weight": ("llama_proj.weight", (llm_dim, w)),
        "proj.bias": ("llama_proj.bias", (llm_dim,)),
    }, report, used, home)
    meta = llm_hidden_size(llm, llm_dim, vfile)
    unknown = classify_leftovers(names, used, [
        vit_block_reason(vision.config.num_hidden_layers),
        qformer_text_reason("qformer", "Qformer.bert.", "Video-LLaMA"),
        (*STAGE1_HEADS[:2], STAGE1_HEADS[2] + ": Video-LLaMA drops them"),
        (*STAGE2_LLM[:2], STAGE2_LLM[2] + ": Video-LLaMA uses its own llama_proj and LLaMA"),
        qformer_text_reason("video_qformer", VIDEO, "Video-LLaMA"),
        ("audio", r"audio_", "Video-LLaMA's audio branch (ImageBind, audio Q-Former): left out by design"),
    ], report)
    parts = [
        vision,
        Part("qformer", Blip2QFormerModel, qcfg, qstate, {"hilmd_projection.safetensors": image_proj}),
        Part("video_qformer", Blip2QFormerModel, vcfg, vstate, {"hilmd_projection.safetensors": video_proj}),
    ]
    paths = {"vision": {"pretrained": "DIR/vision"},
             "projection": {"type": "video_qformer", "pretrained": "DIR/qformer",
                            "video_pretrained": "DIR/video_qformer"}}
    if llm is not None:
        paths["llm"] = {"pretrained": str(Path(llm).resolve())}
    return Plan("video_llama", parts, report,
                {"--eva-vit": eva_vit.path, "--qformer": qformer.path, "--video-llama": video_llama.path},
                paths, meta | {"unrecognised": unknown})
