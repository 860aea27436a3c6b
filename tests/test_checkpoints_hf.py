"""BLIP-2 / InstructBLIP Hugging Face folders -> vision/, qformer/, llm/: tiny random models saved with
save_pretrained, converted, reloaded part by part; every part computes what the original model's
part computes on the same input, and every tensor is the original's."""

from __future__ import annotations

import json

import pytest
import torch
import yaml
from safetensors.torch import load_file
from transformers import (
    AutoModelForCausalLM,
    AutoTokenizer,
    BertTokenizerFast,
    Blip2Config,
    Blip2ForConditionalGeneration,
    Blip2QFormerModel,
    Blip2VisionModel,
    InstructBlipConfig,
    InstructBlipForConditionalGeneration,
    InstructBlipQFormerModel,
)

from hilmd.checkpoints import CheckpointError, convert
from hilmd.model.tokenizer import builtin_tokenizer

VISION = dict(hidden_size=32, intermediate_size=48, num_hidden_layers=2, num_attention_heads=4, image_size=28,
              patch_size=14)
QFORMER = dict(hidden_size=24, num_hidden_layers=2, num_attention_heads=4, intermediate_size=40,
               encoder_hidden_size=32, vocab_size=40, max_position_embeddings=32)
OPT = dict(model_type="opt", vocab_size=1024, hidden_size=16, num_hidden_layers=2, ffn_dim=32, num_attention_heads=2,
           max_position_embeddings=64, word_embed_proj_dim=16, pad_token_id=1, bos_token_id=2, eos_token_id=2)


def _bert_tokenizer(folder):
    folder.mkdir(parents=True, exist_ok=True)
    words = ["[PAD]", "[UNK]", "[CLS]", "[SEP]", "[MASK]", "which", "object", "is", "at", "the", "highest", "risk", "?"]
    tok = BertTokenizerFast(vocab={w: i for i, w in enumerate(words)})
    tok.save_pretrained(folder)
    return tok


def _save(model, folder, qformer_tokenizer=False):
    model.save_pretrained(folder)
    builtin_tokenizer().save_pretrained(folder)
    if qformer_tokenizer:
        _bert_tokenizer(folder / "qformer_tokenizer")
    return folder


@pytest.fixture
def blip2_folder(tmp_path):
    torch.manual_seed(0)
    cfg = Blip2Config(vision_config=VISION, qformer_config=QFORMER, text_config=OPT, num_query_tokens=4)
    model = Blip2ForConditionalGeneration(cfg).eval()
    with torch.no_grad():  # nothing left at an init value that a skipped copy would also give
        model.query_tokens.normal_()
        for p in model.parameters():
            p.add_(torch.randn_like(p) * 0.01)
    return model, _save(model, tmp_path / "blip2-opt")


@pytest.fixture
def instructblip_folder(tmp_path):
    torch.manual_seed(1)
    cfg = InstructBlipConfig(vision_config=VISION, qformer_config=QFORMER, text_config=OPT, num_query_tokens=4)
    model = InstructBlipForConditionalGeneration(cfg).eval()
    with torch.no_grad():
        model.query_tokens.normal_()
        for p in model.parameters():
            p.add_(torch.randn_like(p) * 0.01)
    return model, _save(model, tmp_path / "instructblip-opt", qformer_tokenizer=True)


def _same_tensors(got: dict, want: dict):
    assert set(got) == set(want)
    for k in want:
        assert torch.equal(got[k], want[k]), k


def _check_common(model, out, qformer_cls):
    vision, info = Blip2VisionModel.from_pretrained(out / "vision", output_loading_info=True)
    assert not any(info.values()), info
    _same_tensors(vision.state_dict(), model.vision_model.state_dict())
    qformer, info = qformer_cls.from_pretrained(out / "qformer", output_loading_info=True)
    assert not any(info.values()), info
    _same_tensors(qformer.state_dict(), model.qformer.state_dict())
    extra = load_file(out / "qformer" / "hilmd_projection.safetensors")
    _same_tensors(extra, {"query_tokens": model.query_tokens.detach(), "proj.weight": model.language_projection.weight,
                          "proj.bias": model.language_projection.bias})
    llm, info = AutoModelForCausalLM.from_pretrained(out / "llm", output_loading_info=True)
    assert not any(info.values()), info
    _same_tensors(llm.state_dict(), model.language_model.state_dict())
    tok = AutoTokenizer.from_pretrained(out / "llm")
    assert tok("the ego car").input_ids == builtin_tokenizer()("the ego car").input_ids

    pixels = torch.randn(2, 3, 28, 28, generator=torch.Generator().manual_seed(3))
    ids = torch.tensor([[2, 5, 9, 11, 7]])
    with torch.no_grad():
        v0 = model.vision_model(pixels).last_hidden_state
        assert torch.equal(vision.eval()(pixels).last_hidden_state, v0)
        assert torch.equal(llm.eval()(ids).logits, model.language_model(ids).logits)
    overlay = yaml.safe_load((out / "hilmd_paths.yaml").read_text())["model"]["init_args"]
    qkey = "instruct_pretrained" if isinstance(model, InstructBlipForConditionalGeneration) else "pretrained"
    assert overlay == {"vision": {"pretrained": str(out / "vision")}, "projection": {qkey: str(out / "qformer")},
                       "llm": {"pretrained": str(out / "llm")}}
    return qformer.eval(), extra, v0


def test_blip2_parts_equal_the_original(blip2_folder, tmp_path):
    model, folder = blip2_folder
    out = convert("blip2", tmp_path / "ckpt", hf=folder, echo=lambda *_: None)
    qformer, extra, v0 = _check_common(model, out, Blip2QFormerModel)
    with torch.no_grad():
        q = extra["query_tokens"].expand(2, -1, -1)
        z = torch.nn.functional.linear(qformer(query_embeds=q, encoder_hidden_states=v0).last_hidden_state,
                                       extra["proj.weight"], extra["proj.bias"])
        z0 = model.get_image_features(torch.randn(2, 3, 28, 28, generator=torch.Generator().manual_seed(3)))
        z0 = z0.pooler_output if hasattr(z0, "pooler_output") else z0
    assert torch.allclose(z, z0, atol=1e-6, rtol=0)
    rec = json.loads((out / "conversion.json").read_text())
    assert rec["base"] == "blip2" and rec["source_class"] == "Blip2ForConditionalGeneration"
    groups = rec["counts"]["groups"]
    assert groups["llm"]["loaded"] == len(model.language_model.state_dict())
    assert groups["vision"]["loaded"] == len(model.vision_model.state_dict())
    assert all(not g["missing"] for g in groups.values())
    files = {f["path"] for f in rec["inputs"]["--hf"]["files"]}
    assert "config.json" in files and "model.safetensors" in files


def test_instructblip_parts_and_qformer_tokenizer(instructblip_folder, tmp_path):
    model, folder = instructblip_folder
    out = convert("instructblip", tmp_path / "ckpt", hf=folder, echo=lambda *_: None)
    qformer, extra, v0 = _check_common(model, out, InstructBlipQFormerModel)
    assert qformer.embeddings.word_embeddings.weight.shape[0] == QFORMER["vocab_size"]
    qtok = AutoTokenizer.from_pretrained(out / "qformer")
    text = qtok(["which object is at the highest risk ?"], return_tensors="pt")
    assert text.input_ids.tolist() == [[2, 5, 6, 7, 8, 9, 10, 11, 12, 3]]
    q = extra["query_tokens"].expand(1, -1, -1)
    mask = torch.cat([torch.ones(1, q.shape[1], dtype=torch.long), text.attention_mask], 1)
    with torch.no_grad():
        got = qformer(input_ids=text.input_ids, attention_mask=mask, query_embeds=q,
                      encoder_hidden_states=v0[:1]).last_hidden_state
        want = model.qformer(input_ids=text.input_ids, attention_mask=mask, query_embeds=q,
                             encoder_hidden_states=v0[:1]).last_hidden_state
    assert torch.equal(got, want)


def test_t5_language_model_is_refused(tmp_path):
    t5 = dict(model_type="t5", vocab_size=64, d_model=16, d_kv=4, d_ff=32, num_layers=1, num_heads=2)
    folder = tmp_path / "blip2-flan-t5"
    Blip2Config(vision_config=VISION, qformer_config=QFORMER, text_config=t5).save_pretrained(folder)
    with pytest.raises(CheckpointError, match=r"blip2-flan-t5/config.json: the language model is 't5'.*causal LM"):
        convert("blip2", tmp_path / "out", hf=folder, echo=lambda *_: None)
    assert not (tmp_path / "out").exists() and not (tmp_path / "out.tmp").exists()


def test_wrong_base_for_the_folder(instructblip_folder, tmp_path):
    _, folder = instructblip_folder
    with pytest.raises(CheckpointError, match=r"instructblip-opt/config.json: model_type 'instructblip'.*--base instructblip"):
        convert("blip2", tmp_path / "out", hf=folder, echo=lambda *_: None)


def test_truncated_shard_is_named(blip2_folder, tmp_path):
    _, folder = blip2_folder
    shard = folder / "model.safetensors"
    data = shard.read_bytes()
    shard.write_bytes(data[: len(data) // 2])
    with pytest.raises(CheckpointError, match=r"blip2-opt/model.safetensors: truncated"):
        convert("blip2", tmp_path / "out", hf=folder, echo=lambda *_: None)
    assert not (tmp_path / "out").exists()


def test_missing_and_mismatched_tensors_in_the_folder(blip2_folder, tmp_path):
    from safetensors.torch import save_file

    _, folder = blip2_folder
    state = load_file(folder / "model.safetensors")
    key = next(k for k in state if k.startswith("qformer.") and k.endswith("crossattention.attention.key.weight"))
    absent = dict(state)
    del absent[key]
    save_file(absent, folder / "model.safetensors", metadata={"format": "pt"})
    with pytest.raises(CheckpointError, match=rf"blip2-opt: {key.replace('.', '[.]')}"):
        convert("blip2", tmp_path / "out", hf=folder, echo=lambda *_: None)
    wrong = dict(state)
    wrong[key] = torch.zeros(wrong[key].shape[0], wrong[key].shape[1] + 1)
    save_file(wrong, folder / "model.safetensors", metadata={"format": "pt"})
    with pytest.raises(CheckpointError, match=r"blip2-opt: tensors whose shape does not fit.*crossattention"):
        convert("blip2", tmp_path / "out", hf=folder, echo=lambda *_: None)
    assert not (tmp_path / "out").exists() and not (tmp_path / "out.tmp").exists()
