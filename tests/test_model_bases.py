"""The bases start from their releases' weights: converted Q-Former folders load whole, frozen parts
stay frozen and in eval mode, InstructBLIP's Q-Former reads the instruction, Video-LLaMA's video
Q-Former reads the frames in order.

The folders are written here in the layout ``python -m hilmd.checkpoints convert`` writes
(``config.json`` + ``model.safetensors`` + ``hilmd_projection.safetensors``), at tiny sizes.
"""

from __future__ import annotations

from pathlib import Path

import pytest
import torch
from safetensors.torch import save_file

from hilmd.model.projection import EXTRA_FILE, QFormerProjection, VideoQFormerProjection
from hilmd.model.tokenizer import builtin_tokenizer
from tests.model_helpers import TINY, tiny_batch, tiny_model

VIT_DIM = TINY["vision"]["config"]["hidden_size"]          # 32
LLM_DIM = TINY["llm"]["config"]["hidden_size"]             # 32
QF = {"hidden_size": 16, "num_hidden_layers": 2, "num_attention_heads": 2, "intermediate_size": 32,
      "hidden_dropout_prob": 0.5, "attention_probs_dropout_prob": 0.5}   # dropout on: eval mode must matter


def _extra(folder: Path, **tensors) -> dict[str, torch.Tensor]:
    tensors = {k.replace("__", "."): v.contiguous() for k, v in tensors.items()}
    save_file(tensors, str(folder / EXTRA_FILE))
    return tensors


def write_qformer(folder: Path, seed: int = 0, proj_dim: int | None = LLM_DIM, queries: int = 4,
                  encoder_dim: int = VIT_DIM, instruct: bool = False, **config) -> dict[str, torch.Tensor]:
    torch.manual_seed(seed)
    if instruct:
        from transformers import InstructBlipQFormerConfig, InstructBlipQFormerModel

        tok = builtin_tokenizer()
        model = InstructBlipQFormerModel(InstructBlipQFormerConfig(
            **(QF | config), encoder_hidden_size=encoder_dim, vocab_size=len(tok)))
        tok.save_pretrained(folder)
    else:
        from transformers import Blip2QFormerConfig, Blip2QFormerModel

        model = Blip2QFormerModel(Blip2QFormerConfig(**(QF | config), encoder_hidden_size=encoder_dim))
    model.save_pretrained(folder)
    width = model.config.hidden_size
    extra = {"query_tokens": torch.randn(1, queries, width)}
    if proj_dim is not None:
        extra |= {"proj__weight": torch.randn(proj_dim, width), "proj__bias": torch.randn(proj_dim)}
    return {"model": {k: v.clone() for k, v in model.state_dict().items()}, **_extra(folder, **extra)}


def _minigpt4(folder: Path, **projection) -> torch.nn.Module:
    return tiny_model(spatial={"enabled": False}, vision={"st_adapter": False},
                      projection={"type": "qformer", "pretrained": str(folder), "num_query_tokens": 4} | projection)


def test_minigpt4_qformer_query_tokens_and_llama_proj_come_from_the_folder(tmp_path):
    src = write_qformer(tmp_path)
    m = _minigpt4(tmp_path)
    p = m.projection
    assert isinstance(p, QFormerProjection)
    assert torch.equal(p.query_tokens.detach(), src["query_tokens"])
    assert torch.equal(p.proj.weight.detach(), src["proj.weight"]) and torch.equal(p.proj.bias.detach(), src["proj.bias"])
    qstate = p.qformer.state_dict()
    assert set(qstate) == set(src["model"])
    assert all(torch.equal(qstate[k], v) for k, v in src["model"].items())


def test_minigpt4_freezes_the_qformer_and_its_queries_and_keeps_them_in_eval(tmp_path):
    write_qformer(tmp_path)
    m = _minigpt4(tmp_path)
    groups = {n: m._param_group(n) for n, _ in m.named_parameters() if n.startswith("projection.")}
    assert groups["projection.query_tokens"] is None
    assert all(g is None for n, g in groups.items() if n.startswith("projection.qformer."))
    assert groups["projection.proj.weight"] == "mllm"
    assert not m.projection.query_tokens.requires_grad
    m.train()
    assert not any(mod.training for mod in m.projection.qformer.modules())
    batch = tiny_batch(m)
    with torch.no_grad():
        a, _ = m.encode_visual(batch)
        b, _ = m.encode_visual(batch)
    assert torch.equal(a, b)        # dropout 0.5 in the Q-Former: only eval mode makes these equal


def test_blip2_trains_its_qformer_when_told(tmp_path):
    write_qformer(tmp_path)
    m = _minigpt4(tmp_path, frozen=False)
    assert m.projection.query_tokens.requires_grad
    assert all(p.requires_grad for p in m.projection.qformer.parameters())
    m.train()
    assert m.projection.qformer.training


def test_a_folder_without_the_query_tokens_is_an_error_naming_the_file(tmp_path):
    write_qformer(tmp_path)
    (tmp_path / EXTRA_FILE).unlink()
    with pytest.raises(FileNotFoundError, match=EXTRA_FILE):
        _minigpt4(tmp_path)
    _extra(tmp_path, proj__weight=torch.zeros(LLM_DIM, 16), proj__bias=torch.zeros(LLM_DIM))
    with pytest.raises(KeyError, match="query_tokens"):
        _minigpt4(tmp_path)


def test_a_projection_of_another_llm_width_is_refused_unless_load_proj_is_off(tmp_path):
    write_qformer(tmp_path, proj_dim=48)     # e.g. MiniGPT-4's llama_proj (4096) beside OPT-1.3B (2048)
    with pytest.raises(ValueError, match="load_proj"):
        _minigpt4(tmp_path)
    m = _minigpt4(tmp_path, load_proj=False)
    assert m.projection.proj.weight.shape == (LLM_DIM, 16)
    with pytest.raises(ValueError, match="query_tokens"):
        _minigpt4(tmp_path, num_query_tokens=8)


def test_instructblip_qformer_reads_the_instruction_with_its_own_tokenizer(tmp_path):
    src = write_qformer(tmp_path, instruct=True)
    m = _minigpt4(tmp_path, instruction_aware=True, pretrained=None, instruct_pretrained=str(tmp_path))
    p = m.projection
    assert p.instruction_aware and p.tokenizer is not m.llm.tokenizer
    words = p.qformer.embeddings.word_embeddings.weight
    assert torch.equal(words.detach(), src["model"]["embeddings.word_embeddings.weight"])
    assert words.shape[0] == len(p.tokenizer)
    m.eval()
    batch = tiny_batch(m)
    with torch.no_grad():
        a, _ = m.encode_visual(batch)
        same, _ = m.encode_visual(dict(batch))
        other, _ = m.encode_visual(dict(batch, prompt=["Where is the cyclist going?"] * len(batch["prompt"])))
    assert torch.equal(a, same)
    assert not torch.allclose(a, other, atol=1e-4)   # the instruction reaches the queries


def _video_llama(tmp_path: Path, **projection):
    image, video = tmp_path / "qformer", tmp_path / "video_qformer"
    image.mkdir()
    video.mkdir()
    write_qformer(image, seed=0, proj_dim=None)
    # initializer_range 0.5: attention sharp enough to tell key orders apart (with near-uniform attention
    # any cross-attention returns the keys' mean, the same in every order)
    src = write_qformer(video, seed=1, encoder_dim=16, num_hidden_layers=2, cross_attention_frequency=1,
                        initializer_range=0.5)
    torch.manual_seed(2)
    tensors = {"query_tokens": torch.randn(1, 4, 16), "frame_position_embedding": torch.randn(32, 16),
               "proj.weight": torch.randn(LLM_DIM, 16), "proj.bias": torch.randn(LLM_DIM)}
    save_file(tensors, str(video / EXTRA_FILE))
    m = tiny_model(spatial={"enabled": False}, vision={"st_adapter": False, "video": True},
                   projection={"type": "video_qformer", "pretrained": str(image), "video_pretrained": str(video),
                               "num_query_tokens": 4, "num_video_query_tokens": 4} | projection)
    return m, src, tensors


def test_video_llama_loads_both_qformers_and_trains_only_the_video_side(tmp_path):
    m, src, tensors = _video_llama(tmp_path)
    p = m.projection
    assert isinstance(p, VideoQFormerProjection)
    assert m.vision.st_adapters is None and m.vision.num_frames == TINY["vision"]["num_frames"]
    assert torch.equal(p.video_query_tokens.detach(), tensors["query_tokens"])
    assert torch.equal(p.frame_position.weight.detach(), tensors["frame_position_embedding"])
    assert torch.equal(p.proj.weight.detach(), tensors["proj.weight"])
    vstate = p.video_qformer.state_dict()
    assert all(torch.equal(vstate[k], v) for k, v in src["model"].items())
    assert p.video_qformer.config.cross_attention_frequency == 1
    trains = {n: m._param_group(n) for n, _ in m.named_parameters() if n.startswith("projection.")}
    assert all(g is None for n, g in trains.items() if n.startswith("projection.image_qformer."))
    assert all(g == "mllm" for n, g in trains.items() if not n.startswith("projection.image_qformer."))
    m.train()
    assert not p.image_qformer.qformer.training and p.video_qformer.training


def test_video_llama_reads_the_frames_in_order(tmp_path):
    m, _, _ = _video_llama(tmp_path)
    m.eval()
    batch = tiny_batch(m)
    with torch.no_grad():
        z, _ = m.encode_visual(batch)
        z_rev, _ = m.encode_visual(dict(batch, video=batch["video"].flip(1)))
    assert z.shape == (2, 4, LLM_DIM)
    assert not torch.allclose(z, z_rev, atol=1e-4)   # the frame position embedding tells frames apart


@pytest.mark.parametrize("base", ["hilmd", "minigpt4", "blip2", "instructblip", "video_llama"])
def test_every_frozen_module_is_in_eval_mode_in_training(base):
    video_cfg = {"num_hidden_layers": 1, "num_attention_heads": 2, "intermediate_size": 32}
    overrides = {
        "hilmd": {},
        "minigpt4": {"spatial": {"enabled": False}, "vision": {"st_adapter": False},
                     "projection": {"type": "qformer", "frozen": True}},
        "blip2": {"spatial": {"enabled": False}, "vision": {"st_adapter": False}, "projection": {"type": "qformer"}},
        "instructblip": {"spatial": {"enabled": False}, "vision": {"st_adapter": False},
                         "projection": {"type": "qformer", "instruction_aware": True}},
        "video_llama": {"spatial": {"enabled": False}, "vision": {"st_adapter": False, "video": True},
                        "projection": {"type": "video_qformer", "frozen": True, "video_config": video_cfg}},
    }[base]
    m = tiny_model(**overrides)
    m.train()
    # every dropout / batch norm whose enclosing module has only frozen weights must act as in eval
    checked = 0
    modules = dict(m.named_modules())
    for name, mod in modules.items():
        if isinstance(mod, (torch.nn.Dropout, torch.nn.modules.batchnorm._BatchNorm)) and "." in name:
            parent = modules[name.rsplit(".", 1)[0]]
            params = list(parent.parameters())
            if params and not any(p.requires_grad for p in params):
                assert not mod.training, f"{base}: {name} is in train mode inside a frozen module"
                checked += 1
    assert (checked > 0) == (base in ("minigpt4", "video_llama"))   # the frozen Q-Formers hold dropout
    assert not any(x.training for x in m.vision.vit.modules())
    assert not any(x.training for x in m.llm.model.modules())
    if getattr(m.projection, "frozen", False):
        assert not m.projection.qformer.training


def test_lora_at_paper_size_is_the_configured_rank_on_vicuna_7b():
    """Table training: LoRA's trainable weights at Vicuna-7B shapes (meta device, no weights)."""
    from dataclasses import asdict

    import yaml

    from hilmd.model.llm import LanguageModel, build_causal_lm
    from hilmd.model.settings import LLMSettings

    cfg = yaml.safe_load((Path(__file__).resolve().parents[1] / "configs/hilmd.yaml").read_text())
    llm = asdict(LLMSettings()) | cfg["model"]["init_args"]["llm"]     # the paper config as resolved
    vicuna = {"model_type": "llama", "hidden_size": 4096, "intermediate_size": 11008, "num_hidden_layers": 32,
              "num_attention_heads": 32, "num_key_value_heads": 32, "vocab_size": 32000}
    with torch.device("meta"):
        lm = LanguageModel(build_causal_lm(vicuna), None, "lora", llm["lora_r"], llm["lora_alpha"],
                           llm["lora_dropout"], llm["lora_target_modules"])
        lm.apply_training_mode()
    lora = sum(p.numel() for n, p in lm.named_parameters() if "lora_" in n and p.requires_grad)
    assert (llm["lora_r"], llm["lora_target_modules"]) == (16, ["q_proj", "v_proj"])
    assert lora == 32 * 2 * 16 * (4096 + 4096) == 8_388_608          # the paper: 115.7M - 106.8M = 8.9M
    assert abs(lora - 8.9e6) / 8.9e6 < 0.06
