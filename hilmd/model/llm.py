"""The language model that reads [Z_v, Z_t] and writes the answer (paper §3.3, Eq. 3).

``LanguageModel`` wraps any transformers causal LM (Llama / Vicuna, OPT, ...), random from a
config or ``from_pretrained(local_path)``, trained one of three ways:

* ``frozen`` — the paper's default (Table training "Frozen");
* ``lora``   — peft LoRA adapters on ``lora_target_modules`` (Table training "LoRA");
* ``full``   — every weight trains; used by ``kind: text_decoder``.

``kind: text_decoder`` (Table generator) is the non-LLM caption generator: a small decoder-only
transformer with *random* initialisation trained from scratch on the task, reading the same
visual tokens as a prefix. It stands in for the task-specific caption decoders of ADAPT (a
vision-language transformer whose text side generates the caption autoregressively) and DRAMA
(an LSTM-style decoder): it has the same capacity to fit ROLISP's closed language but none of an
LLM's pretraining.

Tokens the TextProcessor adds to the tokenizer (the ``<image>`` placeholder, VisionLLM's
``<bin_k>``) get their own rows in ``AddedTokens``: a small embedding table and output head beside
the LLM's own, so that the base vocabulary can stay frozen while only the new rows train
(``llm_vocab``). The placeholder's row is never used as input (visual features replace it) and
is suppressed at generation.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import torch
from torch import nn

from .paths import local_path
from .registry import Registry


class AddedTokens(nn.Module):
    """Embeddings and output-head rows for ``n`` tokens appended after the base vocabulary."""

    def __init__(self, base_embed: nn.Embedding, n: int):
        super().__init__()
        w = base_embed.weight.detach().float()   # trainable rows in fp32 beside a half-precision LLM (cast at use)
        mean, std = w.mean(0), w.std(0)
        g = torch.Generator().manual_seed(0)
        noise = torch.randn(n, w.shape[1], generator=g).to(w) * std * 0.1
        self.embed = nn.Parameter(mean.expand(n, -1).clone() + noise)
        self.head = nn.Parameter(mean.expand(n, -1).clone() + noise)
        self.base_vocab = w.shape[0]


class ExtendedEmbedding(nn.Module):
    def __init__(self, base: nn.Embedding, added: AddedTokens):
        super().__init__()
        self.base = base
        self.added = [added]     # a plain list: the parameters are registered on LanguageModel

    @property
    def weight(self):            # some HF utilities read .weight (dtype / device); the base's is right
        return self.base.weight

    def forward(self, ids: torch.Tensor) -> torch.Tensor:
        added = self.added[0]
        is_new = ids >= added.base_vocab
        out = self.base(ids.clamp(max=added.base_vocab - 1))
        if is_new.is_meta or is_new.any():
            new = added.embed.to(out.dtype)[(ids - added.base_vocab).clamp(min=0)]
            out = torch.where(is_new[..., None], new, out)
        return out


class ExtendedHead(nn.Module):
    def __init__(self, base: nn.Module, added: AddedTokens):
        super().__init__()
        self.base = base
        self.added = [added]

    @property
    def weight(self):
        return self.base.weight

    def forward(self, h: torch.Tensor) -> torch.Tensor:
        return torch.cat([self.base(h), h @ self.added[0].head.to(h.dtype).T], dim=-1)


class LanguageModel(nn.Module):
    """The LLM and its tokenizer, trained ``frozen`` / ``lora`` / ``full``."""

    def __init__(self, model: nn.Module, tokenizer, training: str = "frozen", lora_r: int = 8,
                 lora_alpha: int = 16, lora_dropout: float = 0.05,
                 lora_target_modules: list[str] | None = None):
        super().__init__()
        if training not in ("frozen", "lora", "full"):
            raise ValueError(f"llm.training must be frozen | lora | full, got {training!r}")
        self.training_mode = training
        self.tokenizer = tokenizer
        self.base_vocab = model.get_input_embeddings().num_embeddings
        self.model = model
        self.added: AddedTokens | None = None
        self._lora = dict(r=lora_r, alpha=lora_alpha, dropout=lora_dropout,
                          targets=list(lora_target_modules or ["q_proj", "v_proj"]))
        self._lora_applied = False
        # a one-folder base (hilmd.model.bases): the release's other parts, for HiLMD to hand to the
        # vision / projection factories (a plain attribute: its modules register where they are taken)
        self.release = None
        # ... and the release's whole config (its text half is this model's), kept after the parts are taken
        self.release_config = None

    @property
    def dim(self) -> int:
        return self.model.config.get_text_config().hidden_size

    def extend_vocab(self, vocab_size: int) -> None:
        """Give every token id in [base_vocab, vocab_size) its own trainable-capable rows."""
        n = vocab_size - self.base_vocab
        if n <= 0:
            return
        if self._lora_applied:
            raise RuntimeError("extend the vocabulary before applying LoRA")
        base_embed = self.model.get_input_embeddings()
        self.added = AddedTokens(base_embed, n)
        self.model.set_input_embeddings(ExtendedEmbedding(base_embed, self.added))
        self.model.set_output_embeddings(ExtendedHead(self.model.get_output_embeddings(), self.added))

    def apply_training_mode(self) -> None:
        if self.training_mode == "lora" and not self._lora_applied:
            from peft import LoraConfig, get_peft_model

            cfg = LoraConfig(r=self._lora["r"], lora_alpha=self._lora["alpha"], lora_dropout=self._lora["dropout"],
                             target_modules=self._lora["targets"], bias="none")
            self.model = get_peft_model(self.model, cfg)
            self._lora_applied = True

    def embed(self, ids: torch.Tensor) -> torch.Tensor:
        return self.model.get_input_embeddings()(ids)

    def forward(self, inputs_embeds, attention_mask, position_ids=None):
        if position_ids is None:
            position_ids = (attention_mask.long().cumsum(-1) - 1).clamp(min=0)
        return self.model(inputs_embeds=inputs_embeds, attention_mask=attention_mask, position_ids=position_ids,
                          output_hidden_states=True, use_cache=False, return_dict=True)

    def generate(self, inputs_embeds, attention_mask, **kwargs) -> torch.Tensor:
        return self.model.generate(inputs_embeds=inputs_embeds, attention_mask=attention_mask, **kwargs)


def build_causal_lm(config: dict | None = None, pretrained: str | None = None, vocab_size: int | None = None,
                    dtype: str | None = None):
    from transformers import AutoConfig, AutoModelForCausalLM

    torch_dtype = getattr(torch, dtype) if dtype else None
    if pretrained:
        return AutoModelForCausalLM.from_pretrained(pretrained, dtype=torch_dtype)
    kw = dict(config or {})
    model_type = kw.pop("model_type", "llama")
    if vocab_size is not None:
        kw.setdefault("vocab_size", vocab_size)
    cfg = AutoConfig.for_model(model_type, **kw)
    model = AutoModelForCausalLM.from_config(cfg)
    return model.to(torch_dtype) if torch_dtype else model


def build_tokenizer(path: str | None):
    if path:
        from transformers import AutoTokenizer

        return AutoTokenizer.from_pretrained(path)
    from .tokenizer import builtin_tokenizer

    return builtin_tokenizer()


@dataclass(frozen=True)
class LanguageModelSpec:
    """One ``llm.kind``: ``build(LLMSettings)`` -> the ``LanguageModel`` (tokenizer included).
    ``pretrained``: whether it takes ``llm.pretrained`` weights (the meta builder leaves a path beside a
    kind that takes none for the model to refuse). ``llm.config`` is read by ``AutoConfig``
    (``model_type``), which the preflight checks."""

    build: Callable[[object], LanguageModel]
    pretrained: bool = True

    def __call__(self, *args, **kwargs):
        """The entry called as the bare factory it was before it was a spec (``REG.get(name)(...)``)."""
        return self.build(*args, **kwargs)


LANGUAGE_MODELS: Registry[LanguageModelSpec] = Registry("llm.kind", LanguageModelSpec)


def _causal_lm(s) -> LanguageModel:
    """A pretrained causal LM from a local folder (Vicuna-7B, OPT-1.3B), or a random one of ``llm.config``."""
    pretrained = local_path(s.pretrained)
    if not pretrained and not s.config:
        raise ValueError("llm: neither llm.pretrained (a local folder) nor llm.config (the size of a random LM) "
                         "is set; a random LM of the default config would be a 7B Llama")
    tokenizer = build_tokenizer(local_path(s.tokenizer) or pretrained)
    lm = build_causal_lm(s.config, pretrained, vocab_size=len(tokenizer), dtype=s.dtype)
    return LanguageModel(lm, tokenizer, s.training, s.lora_r, s.lora_alpha, s.lora_dropout, s.lora_target_modules)


def _text_decoder(s) -> LanguageModel:
    """Table generator's non-LLM caption decoder: a small decoder-only transformer trained from scratch."""
    if s.pretrained:
        raise ValueError("llm.kind text_decoder is trained from scratch: llm.pretrained must be null")
    if not s.config:
        raise ValueError("llm.kind text_decoder needs its size in llm.config (e.g. the row file of "
                         "sweeps/rows/ablation-generator/text-decoder.yaml)")
    tokenizer = build_tokenizer(local_path(s.tokenizer))
    lm = build_causal_lm(s.config, None, vocab_size=len(tokenizer), dtype=s.dtype)
    return LanguageModel(lm, tokenizer, "full")


LANGUAGE_MODELS.register("causal_lm", LanguageModelSpec(_causal_lm))
LANGUAGE_MODELS.register("text_decoder", LanguageModelSpec(_text_decoder, pretrained=False))
