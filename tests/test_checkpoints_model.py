"""Released weights -> ``hilmd.checkpoints convert`` -> the HiLM-D model: the model the paper scale
builds from the converted folders holds the releases' tensors, not random ones (tiny files in the
releases' exact layouts, tests/checkpoints_helpers.py)."""

from __future__ import annotations

import pytest
import torch
import yaml
from checkpoints_helpers import TINY as REL
from checkpoints_helpers import (
    blip2_stage1_checkpoint,
    eva_vit_state,
    minigpt4_checkpoint,
    release_files,
    video_llama_checkpoint,
)
from test_checkpoints_hf import blip2_folder, instructblip_folder  # noqa: F401 (fixtures)

from hilmd.checkpoints import convert
from tests.model_helpers import tiny_batch, tiny_model

ARCH = {"vit_layers": 2, "vit_heads": 4, "qformer_heads": 4}
LLM = {"config": {"model_type": "llama", "hidden_size": REL["llm"], "intermediate_size": 40, "num_hidden_layers": 2,
                  "num_attention_heads": 2, "num_key_value_heads": 2, "max_position_embeddings": 256}}


@pytest.fixture
def files(tmp_path):
    return release_files(tmp_path)


def _model(overlay_file, **overrides):
    init = yaml.safe_load(overlay_file.read_text())["model"]["init_args"]
    vision = {"kind": "blip2", "config": None, "pool_tokens": None} | init["vision"]
    projection = {"type": "qformer", "num_query_tokens": REL["n_query"], "config": None} | init["projection"]
    groups = {"vision": vision, "projection": projection, "llm": LLM}
    for k, v in overrides.items():
        groups[k] = groups.get(k, {}) | v
    return tiny_model(**groups)


def test_hilmd_on_minigpt4_holds_the_released_vit_queries_and_llama_proj(files, tmp_path):
    out = convert("minigpt4", tmp_path / "ckpt", eva_vit=files["eva"], qformer=files["stage1"],
                  minigpt4=files["minigpt4"], echo=lambda *_: None, **ARCH)
    m = _model(out / "hilmd_paths.yaml")          # the paper's full model: ST-, P-Adapters, HRS, detector
    eva, stage1 = eva_vit_state(), blip2_stage1_checkpoint()["model"]
    llama_proj = minigpt4_checkpoint()["model"]
    vit = m.vision.vit
    assert len(vit.encoder.layers) == 2
    assert torch.equal(vit.embeddings.position_embedding.detach(), eva["pos_embed"])
    assert torch.equal(vit.encoder.layers[1].mlp.fc1.weight.detach(), eva["blocks.1.mlp.fc1.weight"])
    q, v = eva["blocks.0.attn.q_bias"], eva["blocks.0.attn.v_bias"]
    assert torch.equal(vit.encoder.layers[0].self_attn.qkv.bias.detach(), torch.cat([q, torch.zeros_like(q), v]))
    assert torch.equal(vit.post_layernorm.weight.detach(), stage1["ln_vision.weight"])
    p = m.projection
    assert torch.equal(p.query_tokens.detach(), stage1["query_tokens"])
    assert torch.equal(p.proj.weight.detach(), llama_proj["llama_proj.weight"])
    assert torch.equal(p.qformer.layernorm.weight.detach(), stage1["Qformer.bert.embeddings.LayerNorm.weight"])
    # MiniGPT-4's recipe: ViT, Q-Former and its queries frozen; llama_proj and HiLM-D's parts train
    assert not p.query_tokens.requires_grad and not any(x.requires_grad for x in p.qformer.parameters())
    assert p.proj.weight.requires_grad and m.vision.st_adapters is not None
    batch = tiny_batch(m, hr_size=64)
    losses, _ = m(batch)
    losses["loss"].backward()
    assert p.proj.weight.grad is not None and p.query_tokens.grad is None
    assert len(m.generate(batch)) == 2


def test_video_llama_base_holds_both_qformers_of_its_release(files, tmp_path):
    out = convert("video_llama", tmp_path / "v", eva_vit=files["eva"], qformer=files["stage1"],
                  video_llama=files["video"], echo=lambda *_: None, **ARCH)
    m = _model(out / "hilmd_paths.yaml", vision={"st_adapter": False, "video": True}, spatial={"enabled": False},
               projection={"num_video_query_tokens": REL["n_query"]})
    stage1, video = blip2_stage1_checkpoint()["model"], video_llama_checkpoint()["model"]
    p = m.projection
    assert torch.equal(p.image_qformer.query_tokens.detach(), stage1["query_tokens"])
    assert torch.equal(p.video_query_tokens.detach(), video["video_query_tokens"])
    assert torch.equal(p.frame_position.weight.detach(), video["video_frame_position_embedding.weight"])
    assert torch.equal(p.proj.weight.detach(), video["llama_proj.weight"])
    vq = p.video_qformer.encoder.layer[1].crossattention.attention.key.weight.detach()
    assert torch.equal(vq, video["video_Qformer.bert.encoder.layer.1.crossattention.self.key.weight"])
    assert not any(x.requires_grad for x in p.image_qformer.parameters())
    assert all(x.requires_grad for x in p.video_qformer.parameters())
    losses, _ = m(tiny_batch(m))
    assert torch.isfinite(losses["loss"])


def _hf_base_model(out, instruct: bool):
    init = yaml.safe_load((out / "hilmd_paths.yaml").read_text())["model"]["init_args"]
    return tiny_model(
        vision={"kind": "blip2", "config": None, "pool_tokens": None, "st_adapter": False} | init["vision"],
        spatial={"enabled": False},
        projection={"type": "qformer", "config": None, "num_query_tokens": 4, "frozen": False,
                    "instruction_aware": instruct} | init["projection"],
        llm={"config": None, "tokenizer": None} | init["llm"])


@pytest.mark.parametrize("base", ["blip2", "instructblip"])
def test_hilmd_visual_tokens_equal_transformers_own_blip2_and_instructblip(base, request):
    """Z_v of our model on the converted folders = the reference implementation's language-model
    inputs (transformers' Blip2 / InstructBlip ``get_image_features``) on the same frame."""
    reference, folder = request.getfixturevalue(f"{base}_folder")
    out = convert(base, folder.parent / f"{base}-converted", hf=folder, echo=lambda *_: None)
    m = _hf_base_model(out, base == "instructblip").eval()
    batch = tiny_batch(m)
    frame = batch["video"][:, -1]
    pixels = (frame - m.vision.mean) / m.vision.std
    with torch.no_grad():
        z_v, _ = m.encode_visual(batch)
        if base == "blip2":
            want = reference.get_image_features(pixel_values=pixels).pooler_output
        else:
            tok = m.projection.tokenizer(batch["prompt"], padding="longest", return_tensors="pt")
            want = reference.get_image_features(pixel_values=pixels, qformer_input_ids=tok["input_ids"],
                                                qformer_attention_mask=tok["attention_mask"]).pooler_output
    assert z_v.shape == want.shape
    assert (z_v - want).abs().max() < 1e-5
