"""Projection of visual tokens into the LLM's embedding space: Z_v = project(V^K) (paper §3.3).

* ``LinearProjection`` — MiniGPT-4-style single linear layer over every visual token.
* ``QFormerProjection`` — BLIP-2's Q-Former (transformers ``Blip2QFormerModel``) + linear:
  ``num_query_tokens`` learned queries cross-attend all tokens of all frames (a learned frame
  embedding is added so that the Q-Former can tell frames apart), and a linear layer maps them to
  the LLM width. With ``instruction_aware`` (InstructBLIP) the prompt's tokens join the queries in
  the Q-Former's self-attention (``use_qformer_text_input``). InstructBLIP embeds the instruction
  with the Q-Former's own BERT vocabulary; we embed it with the LLM's (frozen) input embeddings
  and a trainable linear map to the Q-Former width, so that no second tokenizer is needed.
"""

from __future__ import annotations

from pathlib import Path

import torch
from torch import nn


class LinearProjection(nn.Module):
    def __init__(self, vision_dim: int, llm_dim: int, num_tokens: int):
        super().__init__()
        self.proj = nn.Linear(vision_dim, llm_dim)
        self.num_tokens = num_tokens
        self.instruction_aware = False

    def load_pretrained(self, path: str | Path) -> None:
        """Start from an aligned projection (MiniGPT-4's ``llama_proj``; stage 0's ``projection/``).

        ``path``: a folder with ``model.safetensors`` (keys ``weight``, ``bias``; stage 0 writes it) or
        a ``.safetensors`` / ``.pth`` file; a MiniGPT-4 checkpoint (``{"model": {"llama_proj.weight": ...}}``)
        works as it is. The layer keeps training (MiniGPT-4 fine-tunes its projection).
        """
        path = Path(path)
        file = path / "model.safetensors" if path.is_dir() else path
        if not file.is_file():
            raise FileNotFoundError(f"projection.pretrained: no {file}")
        if file.suffix == ".safetensors":
            from safetensors.torch import load_file

            state = load_file(str(file))
        else:
            state = torch.load(file, map_location="cpu", weights_only=True)
            state = state.get("model", state)
        for prefix in ("", "llama_proj.", "proj."):
            if f"{prefix}weight" in state and f"{prefix}bias" in state:
                w, b = state[f"{prefix}weight"], state[f"{prefix}bias"]
                break
        else:
            raise KeyError(f"{file}: no weight/bias (or llama_proj.weight/bias) among {sorted(state)[:8]}")
        if tuple(w.shape) != tuple(self.proj.weight.shape):
            raise ValueError(f"{file}: projection weight {tuple(w.shape)} does not fit this model's "
                             f"{tuple(self.proj.weight.shape)} (ViT width -> LLM width)")
        with torch.no_grad():
            self.proj.weight.copy_(w)
            self.proj.bias.copy_(b)

    def forward(self, v: torch.Tensor, instruction: torch.Tensor | None = None,
                instruction_mask: torch.Tensor | None = None) -> torch.Tensor:
        assert v.shape[1] == self.num_tokens, (v.shape, self.num_tokens)
        return self.proj(v)


class QFormerProjection(nn.Module):
    def __init__(self, qformer: nn.Module, vision_dim: int, llm_dim: int, num_query_tokens: int,
                 num_frames: int, instruction_aware: bool = False):
        super().__init__()
        cfg = qformer.config
        if cfg.encoder_hidden_size != vision_dim:
            raise ValueError(f"Q-Former encoder_hidden_size {cfg.encoder_hidden_size} != ViT width {vision_dim}")
        if instruction_aware and not cfg.use_qformer_text_input:
            raise ValueError("an instruction-aware Q-Former needs use_qformer_text_input=True in its config")
        self.qformer = qformer
        self.query_tokens = nn.Parameter(torch.randn(1, num_query_tokens, cfg.hidden_size) * 0.02)
        self.frame_embed = nn.Parameter(torch.zeros(num_frames, vision_dim)) if num_frames > 1 else None
        self.instruction_proj = nn.Linear(llm_dim, cfg.hidden_size) if instruction_aware else None
        self.proj = nn.Linear(cfg.hidden_size, llm_dim)
        self.num_frames = num_frames
        self.num_tokens = num_query_tokens
        self.instruction_aware = instruction_aware

    def forward(self, v: torch.Tensor, instruction: torch.Tensor | None = None,
                instruction_mask: torch.Tensor | None = None) -> torch.Tensor:
        """v: B x (L * n) x C visual tokens; instruction: B x T x D_t prompt embeddings."""
        b, n, c = v.shape
        if self.frame_embed is not None:
            assert n % self.num_frames == 0, (n, self.num_frames)
            v = (v.view(b, self.num_frames, n // self.num_frames, c) + self.frame_embed[None, :, None]).view(b, n, c)
        queries = self.query_tokens.expand(b, -1, -1)
        mask = None
        if self.instruction_aware:
            if instruction is None or instruction_mask is None:
                raise ValueError("the instruction-aware Q-Former needs the prompt embeddings and mask")
            queries = torch.cat([queries, self.instruction_proj(instruction)], dim=1)
            ones = torch.ones(b, self.num_tokens, dtype=instruction_mask.dtype, device=v.device)
            mask = torch.cat([ones, instruction_mask], dim=1)
        out = self.qformer(
            query_embeds=queries, query_length=self.num_tokens, attention_mask=mask, encoder_hidden_states=v,
        ).last_hidden_state[:, : self.num_tokens]
        return self.proj(out)


def build_qformer(vision_dim: int, config: dict | None = None, pretrained: str | None = None,
                  instruction_aware: bool = False):
    from transformers import Blip2QFormerConfig, Blip2QFormerModel

    if pretrained:
        return Blip2QFormerModel.from_pretrained(pretrained)
    kw = {"encoder_hidden_size": vision_dim, "use_qformer_text_input": instruction_aware} | dict(config or {})
    return Blip2QFormerModel(Blip2QFormerConfig(**kw))
