"""BLIP-2 and InstructBLIP as Hugging Face folders (``Blip2ForConditionalGeneration``,
``InstructBlipForConditionalGeneration``, e.g. ``Salesforce/blip2-opt-2.7b`` or
``Salesforce/instructblip-vicuna-7b`` downloaded beforehand): the model is loaded with
``from_pretrained`` (so transformers' own key conversions for folders saved by older versions
apply), checked complete, and split into its parts.

* ``vision/``: ``vision_model`` as a ``Blip2VisionModel`` (InstructBLIP's vision model is the same
  module under another name: its tensors and config are carried over one to one);
* ``qformer/``: ``qformer`` (``Blip2QFormerModel``; for InstructBLIP ``InstructBlipQFormerModel``, with
  its text embeddings, and the Q-Former's BERT tokenizer from the processor's ``qformer_tokenizer/``),
  ``hilmd_projection.safetensors`` = ``query_tokens`` and ``language_projection`` as ``proj.*``;
* ``llm/``: ``language_model`` (``save_pretrained``, an ``AutoModelForCausalLM`` folder) with the LLM
  tokenizer of the folder. Only causal LMs: BLIP-2's Flan-T5 variants are refused.
"""

from __future__ import annotations

import json
from pathlib import Path

import torch

from .common import CheckpointError, Part, Plan, Report, check_weight_files

MODEL_TYPES = {"blip2": "blip-2", "instructblip": "instructblip"}


def _read_config(folder: Path, base: str) -> dict:
    cfg_file = folder / "config.json"
    if not folder.is_dir():
        raise CheckpointError(f"--hf {folder}: no such folder")
    if not cfg_file.is_file():
        raise CheckpointError(f"--hf {folder}: no config.json (a save_pretrained folder is expected)")
    try:
        cfg = json.loads(cfg_file.read_text())
    except ValueError as e:
        raise CheckpointError(f"{cfg_file}: not valid JSON ({e})") from e
    mt = cfg.get("model_type")
    if mt != MODEL_TYPES[base]:
        other = {v: k for k, v in MODEL_TYPES.items()}.get(mt)
        hint = f"; use --base {other}" if other else ""
        raise CheckpointError(f"{cfg_file}: model_type {mt!r}, expected {MODEL_TYPES[base]!r} for --base {base}{hint}")
    text = cfg.get("text_config") or {}
    if text.get("is_encoder_decoder") or text.get("model_type") in ("t5", "mt5", "umt5"):
        raise CheckpointError(
            f"{cfg_file}: the language model is {text.get('model_type', 'an encoder-decoder')!r} (Flan-T5); HiLM-D "
            f"needs a causal LM (BLIP-2 OPT, InstructBLIP Vicuna / OPT)")
    return cfg


def _load(folder: Path, base: str):
    from transformers import Blip2ForConditionalGeneration, InstructBlipForConditionalGeneration

    cls = Blip2ForConditionalGeneration if base == "blip2" else InstructBlipForConditionalGeneration
    try:
        model, info = cls.from_pretrained(folder, dtype="auto", output_loading_info=True)
    except RuntimeError as e:
        if "ignore_mismatched_sizes" not in str(e):
            raise CheckpointError(f"--hf {folder}: {cls.__name__}.from_pretrained failed: {e}") from e
        _, info = cls.from_pretrained(folder, dtype="auto", output_loading_info=True, ignore_mismatched_sizes=True)
        bad = sorted(info.get("mismatched_keys") or [])
        raise CheckpointError(f"--hf {folder}: tensors whose shape does not fit its config.json: "
                              f"{[str(b) for b in bad][:8]}") from e
    except (OSError, ValueError) as e:
        raise CheckpointError(f"--hf {folder}: {cls.__name__}.from_pretrained failed: {e}") from e
    return model.eval(), info


GROUPS = (("vision", "vision_model."), ("qformer", "qformer."), ("projection", "query_tokens"),
          ("projection", "language_projection."), ("llm", "language_model."))


def _group(key: str) -> str:
    for name, prefix in GROUPS:
        if key.startswith(prefix):
            return name
    return "other"


def _save_tokenizer(src: Path, what: str):
    from transformers import AutoTokenizer

    if not src.is_dir() or not (any(src.glob("tokenizer*")) or any(src.glob("vocab*"))):
        raise CheckpointError(f"--hf {src}: no {what} files (tokenizer.json / tokenizer_config.json / vocab)")
    try:
        tok = AutoTokenizer.from_pretrained(src)
    except (OSError, ValueError) as e:
        raise CheckpointError(f"--hf {src}: the {what} does not load: {e}") from e
    return tok.save_pretrained


class _ModulePart(Part):
    """A part saved from a live module (the LLM: its own save_pretrained handles tied weights)."""

    def __init__(self, folder: str, module: torch.nn.Module, save_extra):
        super().__init__(folder, type(module), module.config, {}, save_extra=save_extra)
        self.module = module
        self.state = dict(module.state_dict())


def plan_hf(base: str, folder: str | Path) -> Plan:
    """``base``: blip2 | instructblip; ``folder``: the Hugging Face model (+ processor) folder."""
    from transformers import Blip2VisionConfig, Blip2VisionModel

    folder = Path(folder)
    _read_config(folder, base)
    check_weight_files(folder)
    save_llm_tok = _save_tokenizer(folder, "LLM tokenizer")
    save_q_tok = _save_tokenizer(folder / "qformer_tokenizer", "Q-Former tokenizer (the processor's "
                                 "qformer_tokenizer/)") if base == "instructblip" else None
    model, info = _load(folder, base)
    report = Report()
    missing = sorted(info.get("missing_keys") or [])
    for key in missing:
        report.miss(_group(key), f"{folder}: {key}")
    for key in sorted(info.get("unexpected_keys") or []):
        report.ignore(_group(key), f"not a parameter of {type(model).__name__} (transformers leaves it out)", key)
    state = model.state_dict()
    for key in state:
        if key not in missing:
            report.load(_group(key))
    if not model.config.use_decoder_only_language_model:
        raise CheckpointError(f"{folder}/config.json: not a causal language model; HiLM-D needs one")

    vm = model.vision_model
    vcfg = Blip2VisionConfig(**{k: v for k, v in vm.config.to_dict().items()
                                if k not in ("model_type", "architectures", "transformers_version")})
    vision = Part("vision", Blip2VisionModel, vcfg, dict(vm.state_dict()))
    proj = {"query_tokens": model.query_tokens.detach(),
            "proj.weight": model.language_projection.weight.detach(),
            "proj.bias": model.language_projection.bias.detach()}
    q = model.qformer
    qformer = Part("qformer", type(q), q.config, dict(q.state_dict()), {"hilmd_projection.safetensors": proj},
                   save_extra=save_q_tok)
    lm = model.language_model
    llm = _ModulePart("llm", lm, save_llm_tok)
    report.notes.append(f"llm: {type(lm).__name__} ({lm.config.model_type}, hidden {lm.config.hidden_size}) and the "
                        f"folder's tokenizer")
    # InstructBLIP's instruction-aware Q-Former is read from projection.instruct_pretrained
    qkey = "instruct_pretrained" if base == "instructblip" else "pretrained"
    paths = {"vision": {"pretrained": "DIR/vision"}, "projection": {qkey: "DIR/qformer"},
             "llm": {"pretrained": "DIR/llm"}}
    return Plan(base, [vision, qformer, llm], report, {"--hf": folder}, paths,
                {"source_class": type(model).__name__})
