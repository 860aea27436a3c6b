"""Tiny release checkpoints in the releases' exact key layouts, and independent reference forwards.

The layouts follow the releases' own source: LAVIS ``lavis/models/eva_vit.py`` (EVA ViT-g),
``lavis/models/blip2_models/Qformer.py`` + ``blip2.py`` (BLIP-2's stage-1 Q-Former file), MiniGPT-4
``minigpt4/models/mini_gpt4.py``, Video-LLaMA ``video_llama/models/video_llama.py``. Training
checkpoints keep their tensors under ``["model"]`` beside the optimizer state etc., and keep the
Q-Formers' ``position_ids`` buffers (LAVIS's save drops frozen *parameters* only). ``shapes=True``
gives meta tensors of the same layout (the paper-size shape checks).
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F

# EVA ViT-g / BLIP-2 / MiniGPT-4 / Video-LLaMA at their release sizes
PAPER = dict(vit_width=1408, vit_blocks=40, vit_mlp=6144, patch=14, grid=16, q_width=768, q_layers=12,
             q_inter=3072, n_query=32, vocab=30522, max_pos=512, llm=4096, frames=32, v_layers=2)
TINY = dict(vit_width=32, vit_blocks=3, vit_mlp=48, patch=14, grid=2, q_width=24, q_layers=4,
            q_inter=40, n_query=6, vocab=50, max_pos=16, llm=20, frames=8, v_layers=2)


class _Maker:
    def __init__(self, seed: int, meta: bool):
        self.g = torch.Generator().manual_seed(seed)
        self.meta = meta

    def __call__(self, *shape, scale: float = 0.2, offset: float = 0.0):
        if self.meta:
            return torch.empty(*shape, device="meta")
        return torch.randn(*shape, generator=self.g) * scale + offset

    def ln(self, d: str, n: int) -> dict:
        return {f"{d}.weight": self(n, scale=0.1, offset=1.0), f"{d}.bias": self(n, scale=0.1)}

    def lin(self, d: str, n_out: int, n_in: int) -> dict:
        return {f"{d}.weight": self(n_out, n_in, scale=1 / math.sqrt(n_in)), f"{d}.bias": self(n_out, scale=0.1)}


def eva_vit_state(s=TINY, seed=0, meta=False) -> dict:
    """``eva_vit_g.pth``: a bare state dict, ``vit_blocks`` blocks (the release file has 40)."""
    m, w = _Maker(seed, meta), s["vit_width"]
    st = {"cls_token": m(1, 1, w), "pos_embed": m(1, s["grid"] ** 2 + 1, w),
          "patch_embed.proj.weight": m(w, 3, s["patch"], s["patch"], scale=0.05),
          "patch_embed.proj.bias": m(w, scale=0.1)}
    for i in range(s["vit_blocks"]):
        b = f"blocks.{i}."
        st |= m.ln(b + "norm1", w) | m.ln(b + "norm2", w)
        st[b + "attn.qkv.weight"] = m(3 * w, w, scale=1 / math.sqrt(w))
        st[b + "attn.q_bias"] = m(w, scale=0.1)
        st[b + "attn.v_bias"] = m(w, scale=0.1)
        st |= m.lin(b + "attn.proj", w, w) | m.lin(b + "mlp.fc1", s["vit_mlp"], w) | m.lin(b + "mlp.fc2", w, s["vit_mlp"])
    return st


def lavis_qformer_state(prefix: str, s: dict, layers: int, cross_freq: int, enc: int, m: _Maker,
                        text_path: bool) -> dict:
    """LAVIS's ``BertLMHeadModel`` Q-Former (``Qformer.bert.*``) with ``layers`` layers."""
    h, inter = s["q_width"], s["q_inter"]
    st = m.ln(prefix + "embeddings.LayerNorm", h)
    st[prefix + "embeddings.position_ids"] = (torch.empty(1, s["max_pos"], dtype=torch.long, device="meta") if m.meta
                                              else torch.arange(s["max_pos"])[None])
    if text_path:
        st[prefix + "embeddings.word_embeddings.weight"] = m(s["vocab"], h)
        st[prefix + "embeddings.position_embeddings.weight"] = m(s["max_pos"], h)
    for i in range(layers):
        lp = f"{prefix}encoder.layer.{i}."
        kinds = [("attention", h)] + ([("crossattention", enc)] if i % cross_freq == 0 else [])
        for kind, kv in kinds:
            st |= m.lin(f"{lp}{kind}.self.query", h, h) | m.lin(f"{lp}{kind}.self.key", h, kv)
            st |= m.lin(f"{lp}{kind}.self.value", h, kv)
            st |= m.lin(f"{lp}{kind}.output.dense", h, h) | m.ln(f"{lp}{kind}.output.LayerNorm", h)
        st |= m.lin(lp + "intermediate_query.dense", inter, h) | m.lin(lp + "output_query.dense", h, inter)
        st |= m.ln(lp + "output_query.LayerNorm", h)
        if text_path:
            st |= m.lin(lp + "intermediate.dense", inter, h) | m.lin(lp + "output.dense", h, inter)
            st |= m.ln(lp + "output.LayerNorm", h)
    if text_path:
        cls = prefix[: -len("bert.")] + "cls.predictions."
        st |= m.lin(cls + "transform.dense", h, h) | m.ln(cls + "transform.LayerNorm", h)
        st[cls + "decoder.weight"] = m(s["vocab"], h)
        st[cls + "bias"] = m(s["vocab"])
    return st


def blip2_stage1_checkpoint(s=TINY, seed=1, meta=False) -> dict:
    """``blip2_pretrained_flant5xxl.pth``: ``{"model": ...}`` with the Q-Former, its queries, ln_vision and
    the stage-1 heads (ITC projections, ITM head, temperature)."""
    m = _Maker(seed, meta)
    h = s["q_width"]
    st = lavis_qformer_state("Qformer.bert.", s, s["q_layers"], 2, s["vit_width"], m, text_path=True)
    st["query_tokens"] = m(1, s["n_query"], h)
    st |= m.ln("ln_vision", s["vit_width"])
    st |= m.lin("vision_proj", 16, h) | m.lin("text_proj", 16, h) | m.lin("itm_head", 2, h)
    st["temp"] = m(1).reshape(()) if not meta else torch.empty((), device="meta")
    return {"model": st, "config": {"arch": "blip2"}, "epoch": 9}


def minigpt4_checkpoint(s=TINY, seed=2, meta=False) -> dict:
    """``pretrained_minigpt4.pth``: only ``llama_proj`` was trained; the Q-Former's buffer comes along."""
    m = _Maker(seed, meta)
    st = m.lin("llama_proj", s["llm"], s["q_width"])
    st["Qformer.bert.embeddings.position_ids"] = (torch.empty(1, s["max_pos"], dtype=torch.long, device="meta")
                                                  if meta else torch.arange(s["max_pos"])[None])
    return {"model": st, "optimizer": {"state": {}, "param_groups": [{"lr": 1e-4}]}, "epoch": 3}


def video_llama_checkpoint(s=TINY, seed=3, meta=False, audio=True) -> dict:
    """``finetune-vicuna7b-v2.pth``: the video Q-Former (2 layers, cross-attention in every layer, reading
    the image Q-Former's outputs; its text path set to None), video queries, frame positions,
    llama_proj, and audio-branch tensors."""
    m = _Maker(seed, meta)
    h = s["q_width"]
    st = lavis_qformer_state("video_Qformer.bert.", s, s["v_layers"], 1, h, m, text_path=False)
    st["video_query_tokens"] = m(1, s["n_query"], h)
    st["video_frame_position_embedding.weight"] = m(s["frames"], h)
    st |= m.lin("llama_proj", s["llm"], h)
    if audio:
        st |= lavis_qformer_state("audio_Qformer.bert.", s, 1, 1, 12, m, text_path=False)
        st["audio_query_tokens"] = m(1, 4, h)
        st |= m.lin("audio_llama_proj", s["llm"], h)
        st["audio_position_embedding.weight"] = m(8, 12)
    return {"model": st, "epoch": 1}


# -- reference forwards, written from the releases' source (not from transformers) ----------------------


def release_files(folder) -> dict:
    """The four LAVIS-layout release files, tiny, under their release names in ``folder``."""
    paths = {"eva": folder / "eva_vit_g.pth", "stage1": folder / "blip2_pretrained_flant5xxl.pth",
             "minigpt4": folder / "pretrained_minigpt4.pth", "video": folder / "finetune-vicuna7b-v2.pth"}
    torch.save(eva_vit_state(), paths["eva"])
    torch.save(blip2_stage1_checkpoint(), paths["stage1"])
    torch.save(minigpt4_checkpoint(), paths["minigpt4"])
    torch.save(video_llama_checkpoint(), paths["video"])
    return paths


def lavis_vit_forward(eva: dict, ln_vision: dict, pixels, layers: int, heads: int, block_eps=1e-6,
                      ln_eps=1e-5, apply_ln_vision=True):
    """EVA ViT (eva_vit.py ``VisionTransformer.forward_features``) then BLIP-2's ``ln_vision``."""
    w = eva["cls_token"].shape[-1]
    p = eva["patch_embed.proj.weight"].shape[-1]
    x = F.conv2d(pixels, eva["patch_embed.proj.weight"], eva["patch_embed.proj.bias"], stride=p)
    x = x.flatten(2).transpose(1, 2)
    x = torch.cat([eva["cls_token"].expand(x.shape[0], -1, -1), x], dim=1) + eva["pos_embed"]
    b, n, _ = x.shape
    for i in range(layers):
        k = f"blocks.{i}."
        y = F.layer_norm(x, (w,), eva[k + "norm1.weight"], eva[k + "norm1.bias"], block_eps)
        bias = torch.cat([eva[k + "attn.q_bias"], torch.zeros_like(eva[k + "attn.v_bias"]), eva[k + "attn.v_bias"]])
        qkv = F.linear(y, eva[k + "attn.qkv.weight"], bias).reshape(b, n, 3, heads, -1).permute(2, 0, 3, 1, 4)
        q, kk, v = qkv[0] * (w // heads) ** -0.5, qkv[1], qkv[2]
        a = (q @ kk.transpose(-2, -1)).softmax(-1) @ v
        x = x + F.linear(a.transpose(1, 2).reshape(b, n, w), eva[k + "attn.proj.weight"], eva[k + "attn.proj.bias"])
        y = F.layer_norm(x, (w,), eva[k + "norm2.weight"], eva[k + "norm2.bias"], block_eps)
        y = F.linear(F.gelu(F.linear(y, eva[k + "mlp.fc1.weight"], eva[k + "mlp.fc1.bias"])),
                     eva[k + "mlp.fc2.weight"], eva[k + "mlp.fc2.bias"])
        x = x + y
    if not apply_ln_vision:
        return x
    return F.layer_norm(x, (w,), ln_vision["ln_vision.weight"], ln_vision["ln_vision.bias"], ln_eps)


def lavis_qformer_forward(st: dict, prefix: str, queries, image_embeds, layers: int, cross_freq: int, heads: int,
                          eps=1e-12):
    """The query path of LAVIS's Q-Former (``Qformer.bert(query_embeds=..., encoder_hidden_states=...)``)."""
    h = queries.shape[-1]

    def lin(x, name):
        return F.linear(x, st[name + ".weight"], st[name + ".bias"])

    def ln(x, name):
        return F.layer_norm(x, (h,), st[name + ".weight"], st[name + ".bias"], eps)

    def attend(x, kv, name):
        b, n, _ = x.shape

        def split(t):
            return t.reshape(b, t.shape[1], heads, -1).transpose(1, 2)

        q, k, v = split(lin(x, name + ".self.query")), split(lin(kv, name + ".self.key")), split(lin(kv, name + ".self.value"))
        a = ((q @ k.transpose(-2, -1)) / math.sqrt(h // heads)).softmax(-1) @ v
        return ln(lin(a.transpose(1, 2).reshape(b, n, h), name + ".output.dense") + x, name + ".output.LayerNorm")

    x = ln(queries, prefix + "embeddings.LayerNorm")
    for i in range(layers):
        lp = f"{prefix}encoder.layer.{i}."
        x = attend(x, x, lp + "attention")
        if i % cross_freq == 0:
            x = attend(x, image_embeds, lp + "crossattention")
        y = lin(F.gelu(lin(x, lp + "intermediate_query.dense")), lp + "output_query.dense")
        x = ln(y + x, lp + "output_query.LayerNorm")
    return x
