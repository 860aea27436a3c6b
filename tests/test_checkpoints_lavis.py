"""MiniGPT-4 and Video-LLaMA releases (LAVIS layouts) -> transformers folders: every output tensor
equals its source after the documented mapping, the converted models compute what the release
layout computes (independent reference forwards), and the paper-size shape map is exact."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import torch
import yaml
from checkpoints_helpers import (
    PAPER,
    TINY,
    blip2_stage1_checkpoint,
    eva_vit_state,
    lavis_qformer_forward,
    lavis_vit_forward,
    minigpt4_checkpoint,
    release_files,
    video_llama_checkpoint,
)
from safetensors.torch import load_file
from transformers import Blip2QFormerModel, Blip2VisionModel

from hilmd.checkpoints import convert
from hilmd.checkpoints.common import Source, expected_state
from hilmd.checkpoints.minigpt4 import plan_minigpt4
from hilmd.checkpoints.video_llama import plan_video_llama

ARCH = {"vit_layers": 2, "vit_heads": 4, "qformer_heads": 4}


@pytest.fixture
def files(tmp_path):
    return release_files(tmp_path)


def _convert_minigpt4(files, out, **kw):
    return convert("minigpt4", out, eva_vit=files["eva"], qformer=files["stage1"], minigpt4=files["minigpt4"],
                   echo=lambda *_: None, **ARCH, **kw)


def _vision_source(eva: dict, stage1: dict, layers: int) -> dict:
    """The documented EVA -> Blip2VisionModel map, written out by hand."""
    out = {"embeddings.class_embedding": eva["cls_token"], "embeddings.position_embedding": eva["pos_embed"],
           "embeddings.patch_embedding.weight": eva["patch_embed.proj.weight"],
           "embeddings.patch_embedding.bias": eva["patch_embed.proj.bias"],
           "post_layernorm.weight": stage1["ln_vision.weight"], "post_layernorm.bias": stage1["ln_vision.bias"]}
    for i in range(layers):
        b, d = f"blocks.{i}.", f"encoder.layers.{i}."
        for src, dst in [("norm1", "layer_norm1"), ("norm2", "layer_norm2"), ("attn.proj", "self_attn.projection"),
                         ("mlp.fc1", "mlp.fc1"), ("mlp.fc2", "mlp.fc2")]:
            out[f"{d}{dst}.weight"] = eva[f"{b}{src}.weight"]
            out[f"{d}{dst}.bias"] = eva[f"{b}{src}.bias"]
        out[d + "self_attn.qkv.weight"] = eva[b + "attn.qkv.weight"]
        q, v = eva[b + "attn.q_bias"], eva[b + "attn.v_bias"]
        out[d + "self_attn.qkv.bias"] = torch.cat([q, torch.zeros_like(q), v])
    return out


def _qformer_source(st: dict, prefix: str) -> dict:
    """The documented LAVIS Q-Former -> Blip2QFormerModel map (query path only)."""
    out = {}
    for k, v in st.items():
        if not k.startswith(prefix):
            continue
        r = k[len(prefix):]
        if r.startswith("embeddings.LayerNorm."):
            out["layernorm." + r.rsplit(".", 1)[1]] = v
        elif r.startswith("encoder.") and ".intermediate." not in r and ".output." not in r.replace("attention.output.", ""):
            out[r.replace("attention.self.", "attention.attention.")] = v
    return out


def test_minigpt4_every_tensor_from_its_source(files, tmp_path):
    out = _convert_minigpt4(files, tmp_path / "ckpt")
    eva, stage1 = eva_vit_state(), blip2_stage1_checkpoint()["model"]
    proj = minigpt4_checkpoint()["model"]

    vision, info = Blip2VisionModel.from_pretrained(out / "vision", output_loading_info=True)
    assert not any(info.values()), info
    assert vision.config.num_hidden_layers == 2 and vision.config.hidden_act == "gelu"
    assert vision.config.layer_norm_eps == 1e-6
    got = vision.state_dict()
    want = _vision_source(eva, stage1, 2)
    assert set(got) == set(want)
    for k in want:
        assert torch.equal(got[k], want[k]), k

    qformer, info = Blip2QFormerModel.from_pretrained(out / "qformer", output_loading_info=True)
    assert not any(info.values()), info
    assert qformer.config.cross_attention_frequency == 2 and qformer.config.encoder_hidden_size == TINY["vit_width"]
    got = qformer.state_dict()
    want = _qformer_source(stage1, "Qformer.bert.")
    assert set(got) == set(want) and len(want) > 50
    for k in want:
        assert torch.equal(got[k], want[k]), k
    assert not hasattr(qformer.encoder.layer[1], "crossattention")

    extra = load_file(out / "qformer" / "hilmd_projection.safetensors")
    assert set(extra) == {"query_tokens", "proj.weight", "proj.bias"}
    assert torch.equal(extra["query_tokens"], stage1["query_tokens"])
    assert torch.equal(extra["proj.weight"], proj["llama_proj.weight"])
    assert torch.equal(extra["proj.bias"], proj["llama_proj.bias"])

    overlay = yaml.safe_load((out / "hilmd_paths.yaml").read_text())["model"]["init_args"]
    assert overlay == {"vision": {"pretrained": str(out / "vision")}, "projection": {"pretrained": str(out / "qformer")}}
    assert not (tmp_path / "ckpt.tmp").exists()


def test_minigpt4_counts_and_record(files, tmp_path, capsys):
    convert("minigpt4", tmp_path / "c", eva_vit=files["eva"], qformer=files["stage1"], minigpt4=files["minigpt4"],
            **ARCH)
    printed = capsys.readouterr().out
    rec = json.loads((tmp_path / "c" / "conversion.json").read_text())
    groups = rec["counts"]["groups"]
    eva, stage1 = eva_vit_state(), blip2_stage1_checkpoint()["model"]
    block2 = [k for k in eva if k.startswith("blocks.2.")]
    assert groups["vision"]["loaded"] == len(eva) - len(block2) + 2  # + ln_vision
    assert sum(groups["vision"]["ignored"].values()) == len(block2)
    assert groups["qformer"]["loaded"] == len(_qformer_source(stage1, "Qformer.bert."))
    assert groups["projection"]["loaded"] == 3  # query_tokens, llama_proj.weight, llama_proj.bias
    # every tensor of the stage-1 file is accounted for: Q-Former, ignored, query_tokens, ln_vision
    ignored_q = sum(groups["qformer"]["ignored"].values())
    assert groups["qformer"]["loaded"] + ignored_q + 1 + 2 == len(stage1)
    assert all(not g["missing"] for g in groups.values())
    assert "MiniGPT-4 drops it" in printed and "vision " in printed
    assert rec["inputs"]["--eva-vit"]["bytes"] == files["eva"].stat().st_size
    assert len(rec["inputs"]["--qformer"]["sha256"]) == 64


def test_vision_matches_lavis_reference_forward(files, tmp_path):
    out = _convert_minigpt4(files, tmp_path / "ckpt")
    eva, stage1 = eva_vit_state(), blip2_stage1_checkpoint()["model"]
    vision = Blip2VisionModel.from_pretrained(out / "vision", attn_implementation="eager").eval()
    pixels = torch.randn(2, 3, 28, 28, generator=torch.Generator().manual_seed(5))
    with torch.no_grad():
        hf = vision(pixels)
        enc = vision.encoder(vision.embeddings(pixels)).last_hidden_state  # before post_layernorm
        blocks = lavis_vit_forward(eva, stage1, pixels, 2, 4, apply_ln_vision=False)
        ref = lavis_vit_forward(eva, stage1, pixels, 2, 4)
    assert (enc - blocks).abs().max() < 2e-6
    # post_layernorm = ln_vision: same weights, eps 1e-6 in transformers vs LAVIS's 1e-5
    diff = (hf.last_hidden_state - ref).abs().max().item()
    assert diff < 1e-4
    vision.post_layernorm.eps = 1e-5
    with torch.no_grad():
        exact = vision(pixels).last_hidden_state
    assert (exact - ref).abs().max() < 2e-6


def test_qformer_matches_lavis_reference_forward(files, tmp_path):
    out = _convert_minigpt4(files, tmp_path / "ckpt")
    stage1 = blip2_stage1_checkpoint()["model"]
    qformer = Blip2QFormerModel.from_pretrained(out / "qformer", attn_implementation="eager").eval()
    extra = load_file(out / "qformer" / "hilmd_projection.safetensors")
    image = torch.randn(2, 5, TINY["vit_width"], generator=torch.Generator().manual_seed(6))
    queries = extra["query_tokens"].expand(2, -1, -1)
    with torch.no_grad():
        hf = qformer(query_embeds=queries, encoder_hidden_states=image).last_hidden_state
        ref = lavis_qformer_forward(stage1, "Qformer.bert.", queries, image, TINY["q_layers"], 2, 4)
        # float64: the mapping is exact, what is left is float32 rounding (a few ulps over 4 layers)
        st64 = {k: v.double() if v.is_floating_point() else v for k, v in stage1.items()}
        hf64 = qformer.double()(query_embeds=queries.double(), encoder_hidden_states=image.double()).last_hidden_state
        ref64 = lavis_qformer_forward(st64, "Qformer.bert.", queries.double(), image.double(), TINY["q_layers"], 2, 4)
    assert hf.shape == (2, TINY["n_query"], TINY["q_width"])
    assert (hf64 - ref64).abs().max() < 1e-12
    assert (hf - ref).abs().max() < 4e-6


def test_video_llama_every_tensor_and_forward(files, tmp_path):
    out = convert("video_llama", tmp_path / "v", eva_vit=files["eva"], qformer=files["stage1"],
                  video_llama=files["video"], echo=lambda *_: None, **ARCH)
    stage1, video = blip2_stage1_checkpoint()["model"], video_llama_checkpoint()["model"]
    image_extra = load_file(out / "qformer" / "hilmd_projection.safetensors")
    assert set(image_extra) == {"query_tokens"}
    assert torch.equal(image_extra["query_tokens"], stage1["query_tokens"])

    vq, info = Blip2QFormerModel.from_pretrained(out / "video_qformer", output_loading_info=True,
                                                 attn_implementation="eager")
    assert not any(info.values()), info
    cfg = vq.config
    assert (cfg.num_hidden_layers, cfg.cross_attention_frequency, cfg.encoder_hidden_size) == (2, 1, TINY["q_width"])
    got, want = vq.state_dict(), _qformer_source(video, "video_Qformer.bert.")
    assert set(got) == set(want)
    for k in want:
        assert torch.equal(got[k], want[k]), k
    extra = load_file(out / "video_qformer" / "hilmd_projection.safetensors")
    assert set(extra) == {"query_tokens", "frame_position_embedding", "proj.weight", "proj.bias"}
    assert torch.equal(extra["query_tokens"], video["video_query_tokens"])
    assert torch.equal(extra["frame_position_embedding"], video["video_frame_position_embedding.weight"])
    assert torch.equal(extra["proj.weight"], video["llama_proj.weight"])
    assert torch.equal(extra["proj.bias"], video["llama_proj.bias"])

    frames = torch.randn(1, 3 * TINY["n_query"], TINY["q_width"], generator=torch.Generator().manual_seed(7))
    queries = extra["query_tokens"]
    with torch.no_grad():
        hf = vq.eval()(query_embeds=queries, encoder_hidden_states=frames).last_hidden_state
        ref = lavis_qformer_forward(video, "video_Qformer.bert.", queries, frames, 2, 1, 4)
    assert (hf - ref).abs().max() < 1e-6

    overlay = yaml.safe_load((out / "hilmd_paths.yaml").read_text())["model"]["init_args"]
    assert overlay["projection"] == {"type": "video_qformer", "pretrained": str(out / "qformer"),
                                     "video_pretrained": str(out / "video_qformer")}
    assert overlay["vision"] == {"pretrained": str(out / "vision")}
    rec = json.loads((out / "conversion.json").read_text())
    assert sum(rec["counts"]["groups"]["audio"]["ignored"].values()) == sum(k.startswith("audio_") for k in video)


def test_llm_folder_is_recorded_and_checked(files, tmp_path):
    from hilmd.checkpoints import CheckpointError

    llm = tmp_path / "vicuna"
    llm.mkdir()
    (llm / "config.json").write_text(json.dumps({"model_type": "llama", "hidden_size": TINY["llm"]}))
    out = _convert_minigpt4(files, tmp_path / "c", llm=llm)
    overlay = yaml.safe_load((out / "hilmd_paths.yaml").read_text())["model"]["init_args"]
    assert overlay["llm"] == {"pretrained": str(llm)}
    assert not (out / "llm").exists()
    (llm / "config.json").write_text('{"model_type": "llama", "hidden_size": 5120}')
    with pytest.raises(CheckpointError, match=r"vicuna/config.json: hidden_size 5120.*pretrained_minigpt4.pth"):
        _convert_minigpt4(files, tmp_path / "d", llm=llm)


# -- paper size, on the meta device ----------------------------------------------------------------------


def _meta_sources():
    return (Source("--eva-vit", Path("eva_vit_g.pth"), eva_vit_state(PAPER, meta=True)),
            Source("--qformer", Path("blip2_pretrained_flant5xxl.pth"),
                   blip2_stage1_checkpoint(PAPER, meta=True)["model"]))


def test_paper_size_shape_map_minigpt4():
    eva, stage1 = _meta_sources()
    assert eva.state["pos_embed"].shape == (1, 257, 1408) and eva.state["blocks.39.mlp.fc1.weight"].shape == (6144, 1408)
    mg = Source("--minigpt4", Path("pretrained_minigpt4.pth"), minigpt4_checkpoint(PAPER, meta=True)["model"])
    plan = plan_minigpt4(eva, stage1, mg)  # the defaults: 39 blocks, 16 heads, 12 Q-Former heads
    vision, qformer = plan.parts
    vc = vision.config
    assert (vc.hidden_size, vc.intermediate_size, vc.num_hidden_layers, vc.num_attention_heads, vc.image_size,
            vc.patch_size) == (1408, 6144, 39, 16, 224, 14)
    for part in plan.parts:  # exactly the shapes of the transformers modules of these configs
        want = expected_state(part.model_cls, part.config)
        assert {k: tuple(v.shape) for k, v in part.state.items()} == {k: tuple(v) for k, v in want.items()}
    assert vision.state["embeddings.position_embedding"].shape == (1, 257, 1408)
    assert vision.state["encoder.layers.38.mlp.fc1.weight"].shape == (6144, 1408)
    assert vision.state["encoder.layers.38.self_attn.qkv.bias"].shape == (3 * 1408,)
    assert "encoder.layers.39.mlp.fc1.weight" not in vision.state
    qc = qformer.config
    assert (qc.hidden_size, qc.num_hidden_layers, qc.num_attention_heads, qc.cross_attention_frequency,
            qc.encoder_hidden_size, qc.intermediate_size) == (768, 12, 12, 2, 1408, 3072)
    assert qformer.state["encoder.layer.10.crossattention.attention.key.weight"].shape == (768, 1408)
    proj = qformer.extra_files["hilmd_projection.safetensors"]
    assert proj["query_tokens"].shape == (1, 32, 768) and proj["proj.weight"].shape == (4096, 768)
    assert sum(plan.report.groups["vision"].ignored.values()) == 13  # block 39


def test_paper_size_shape_map_video_llama():
    eva, stage1 = _meta_sources()
    vl = Source("--video-llama", Path("finetune-vicuna7b-v2.pth"),
                video_llama_checkpoint(PAPER, meta=True)["model"])
    plan = plan_video_llama(eva, stage1, vl)
    video = plan.parts[2]
    vc = video.config
    assert (vc.num_hidden_layers, vc.cross_attention_frequency, vc.encoder_hidden_size, vc.num_attention_heads) == (2, 1, 768, 12)
    for part in plan.parts:
        want = expected_state(part.model_cls, part.config)
        assert {k: tuple(v.shape) for k, v in part.state.items()} == {k: tuple(v) for k, v in want.items()}
    extra = video.extra_files["hilmd_projection.safetensors"]
    assert extra["query_tokens"].shape == (1, 32, 768)
    assert extra["frame_position_embedding"].shape == (32, 768)
    assert extra["proj.weight"].shape == (4096, 768)
    assert set(plan.parts[1].extra_files["hilmd_projection.safetensors"]) == {"query_tokens"}
