"""Qwen2.5-VL as a HiLM-D base (llm / vision.kind qwen2_5_vl, projection qwen2_5_vl_merger): a tiny random
release in Qwen's own Hugging Face format (config dicts, save_pretrained into tmp_path), loaded through the
hilmd settings with from_pretrained, against transformers' own Qwen2_5_VLForConditionalGeneration."""

from __future__ import annotations

import pytest
import torch
from model_helpers import assert_h_read_at_answer_end, tiny_batch, tiny_settings

from hilmd.model import HiLMD
from hilmd.model.bases import qwen2_5_vl as q
from hilmd.model.tokenizer import builtin_tokenizer

SIDE = 112          # 8 x 8 patches: 2 x 2 windows of 2 x 2 merge groups, so the window order scrambles


def write_release(folder, seed: int = 0) -> str:
    """A tiny Qwen2.5-VL-shaped release: model and tokenizer with Qwen's chat / vision tokens."""
    tok = builtin_tokenizer()
    tok.add_special_tokens({"additional_special_tokens": list(q.SPECIAL_TOKENS)}, replace_extra_special_tokens=False)
    ids = tok.convert_tokens_to_ids
    cfg = q.tiny_config(vocab_size=len(tok))
    cfg.update(image_token_id=ids("<|image_pad|>"), video_token_id=ids("<|video_pad|>"),
               vision_start_token_id=ids("<|vision_start|>"), vision_end_token_id=ids("<|vision_end|>"))
    torch.manual_seed(seed)
    q.build(cfg).save_pretrained(folder)
    tok.save_pretrained(folder)
    return str(folder)


@pytest.fixture(scope="module")
def release(tmp_path_factory):
    return write_release(tmp_path_factory.mktemp("qwen") / "qwen-tiny")


def qwen_settings(llm: dict, num_p: int = 2, **over) -> dict:
    groups = dict(
        vision={"kind": "qwen2_5_vl", "pretrained": None, "config": None, "pool_tokens": None, "st_adapter": False,
                "num_frames": 5, "input_size": SIDE},
        spatial={"num_p_adapters": num_p}, projection={"type": "qwen2_5_vl_merger"},
        llm={"kind": "qwen2_5_vl", "config": None, **llm}, prompt={"template": "qwen2_5_vl"})
    for k, v in over.items():
        groups[k] = {**groups.get(k, {}), **v}
    return tiny_settings(**groups)


def qwen_model(folder: str, **over) -> HiLMD:
    torch.manual_seed(0)
    return HiLMD(**qwen_settings({"pretrained": folder}, **over)).eval()


def reference(folder: str):
    from transformers import Qwen2_5_VLForConditionalGeneration

    return Qwen2_5_VLForConditionalGeneration.from_pretrained(folder).eval()


def as_qwen_ids(model: HiLMD, ids: torch.Tensor, ref) -> torch.Tensor:
    """HiLM-D's prompt with Qwen's own <|video_pad|> at the visual placeholders (what its processor writes)."""
    return ids.masked_fill(ids == model.text_processor.image_token_id, ref.config.video_token_id)


def ref_inputs(model: HiLMD, batch: dict, ref, ids_key: str, mask_key: str) -> dict:
    ids = as_qwen_ids(model, batch[ids_key], ref)
    return dict(input_ids=ids, attention_mask=batch[mask_key],
                mm_token_type_ids=q.mm_token_types(ids, ref.config.video_token_id),
                **q.video_inputs(batch["video"], ref.config.vision_config, side=SIDE))


@torch.no_grad()
def test_alpha_zero_visual_tokens_and_logits_equal_transformers(release):
    """Every alpha = 0 (P-Adapters at Qwen's full-attention blocks): Z_v and the logits are the
    release's own forward of the same folder, exactly (mRoPE positions included)."""
    model, ref = qwen_model(release), reference(release)
    assert sorted(int(k) for k in model.vision.p_adapters) == [1, 3]
    assert all(float(a.adapter.alpha) == 0 for a in model.vision.p_adapters.values())
    batch = tiny_batch(model)
    z_v, _ = model.encode_visual(batch)
    inputs = ref_inputs(model, batch, ref, "input_ids", "attention_mask")
    want = torch.cat(ref.model.get_video_features(inputs["pixel_values_videos"], inputs["video_grid_thw"]).pooler_output)
    assert z_v.shape == (2, 3 * 16, 32) == (2, model.num_visual_tokens, 32)
    assert torch.equal(z_v.flatten(0, 1), want)
    out = model.llm(model.embed_with_visual(batch["input_ids"], z_v), batch["attention_mask"])
    ref_out = ref(**inputs)
    mask = batch["attention_mask"].bool()
    vocab = ref.config.text_config.vocab_size
    assert torch.equal(out.logits[..., :vocab][mask], ref_out.logits[mask])


@torch.no_grad()
def test_generation_equals_transformers_and_h_is_the_answer_s_state(release):
    """Greedy decoding through HiLM-D (its embeddings, its mRoPE positions, transformers' generate) writes the
    release's own tokens; H from the decoding equals the teacher-forced state at the same token."""
    model, ref = qwen_model(release, generation={"max_new_tokens": 6}), reference(release)
    batch = tiny_batch(model)
    seen = {}
    hook = model.detector.register_forward_pre_hook(lambda _m, args: seen.update(h=args[0]))
    preds = model.generate(batch)
    hook.remove()
    inputs = ref_inputs(model, batch, ref, "gen_input_ids", "gen_attention_mask")
    tp = model.text_processor
    want = ref.generate(**inputs, max_new_tokens=6, do_sample=False, eos_token_id=tp.eos_token_id,
                        pad_token_id=tp.pad_token_id)[:, inputs["input_ids"].shape[1]:]
    z_v, _ = model.encode_visual(batch)
    emb = model.embed_with_visual(batch["gen_input_ids"], z_v)
    got = model.llm.generate(emb, batch["gen_attention_mask"], max_new_tokens=6, do_sample=False,
                             eos_token_id=tp.eos_token_id, pad_token_id=tp.pad_token_id)
    assert torch.equal(got, want)
    assert len(preds) == 2
    # H: the state at each answer's last token, teacher-forced over prompt + the decoded answer
    for i in range(2):
        row = got[i].tolist()
        n = row.index(tp.eos_token_id) + 1 if tp.eos_token_id in row else len(row)
        ids = torch.cat([batch["gen_input_ids"][i:i + 1], got[i:i + 1, :n]], dim=1)
        mask = torch.cat([batch["gen_attention_mask"][i:i + 1], torch.ones(1, n, dtype=torch.long)], dim=1)
        emb = model.embed_with_visual(ids, z_v[i:i + 1])
        h = model.llm(emb, mask).hidden_states[-1][0, -1]
        torch.testing.assert_close(seen["h"][i], h.float(), rtol=1e-4, atol=1e-5)


def test_h_is_read_at_im_end_under_qwens_chat_template(release):
    """The prompt is Qwen's chat format; each answer is closed by <|im_end|>, supervised, and H is the
    last-layer state there (found in input_ids, not through the TextProcessor's bookkeeping)."""
    model = qwen_model(release, detector={"token": "answer_end"})
    tok, tp = model.text_processor.tokenizer, model.text_processor
    text = tok.decode(tp.prompt_ids(), skip_special_tokens=False)
    assert text.startswith("<s><|im_start|>system\nYou are a helpful assistant.<|im_end|>\n<|im_start|>user\n"
                           "<|vision_start|><image>")
    assert text.endswith("<|vision_end|>" + tp.prompt + "<|im_end|>\n<|im_start|>assistant\n")
    batch = tiny_batch(model)
    end = tok.convert_tokens_to_ids("<|im_end|>")
    assert end != tok.eos_token_id                # the template's token, not the tokenizer's eos
    assert_h_read_at_answer_end(model, batch, end)


def test_p_adapters_are_placed_among_the_full_attention_blocks(release):
    for k, want in ((1, [3]), (2, [1, 3]), (3, [0, 2, 3])):
        model = qwen_model(release, num_p=k)
        assert sorted(int(b) for b in model.vision.p_adapters) == want, k
    model = qwen_model(release, spatial={"p_adapter_blocks": [0]})
    assert list(model.vision.p_adapters) == ["0"]


def test_bad_settings_name_the_key(release):
    with pytest.raises(ValueError, match="vision.input_size: Qwen2.5-VL needs the frame side"):
        qwen_model(release, vision={"input_size": 100})
    assert qwen_model(release, vision={"pool_tokens": 4}).num_visual_tokens == 48   # not read: the merger's
    with pytest.raises(ValueError, match="llm.kind is not qwen2_5_vl"):
        HiLMD(**tiny_settings(vision={"kind": "qwen2_5_vl", "pretrained": None, "config": None},
                              projection={"type": "linear"}))
    with pytest.raises(ValueError, match="outside Qwen's 4 vision blocks"):
        qwen_model(release, spatial={"p_adapter_blocks": [4]})


def test_random_release_from_config_dicts_trains_a_step():
    """Smoke: llm.config is the release's config as a dict; ST-Adapters on; one LoRA step, every
    trainable part gets a gradient, the tower stays frozen."""
    from model_helpers import perturb_zero_init

    cfg = q.tiny_config()
    cfg["text_config"].pop("vocab_size")
    torch.manual_seed(0)
    model = HiLMD(**qwen_settings({"config": cfg, "training": "lora", "pretrained": None},
                                  vision={"st_adapter": True, "st_adapter_blocks": [0, 2]}))
    assert sorted(model.vision.st_adapters) == ["0", "2"]
    perturb_zero_init(model)
    model.train()
    losses, _ = model(tiny_batch(model))
    losses["loss"].backward()
    named = [(n, p) for n, p in model.named_parameters() if p.requires_grad]
    assert any("lora_" in n for n, _ in named) and any(n.startswith("projection.merger.") for n, _ in named)
    assert any(n.startswith("vision.st_adapters.") for n, _ in named)
    assert any(n.startswith("vision.p_adapters.") for n, _ in named)
    assert not any(n.startswith("vision.vit.") for n, _ in named)
    missing = [n for n, p in named if p.grad is None or not p.grad.any()]
    assert not missing, missing


def test_qwen_rows_carry_the_base_config_s_keys():
    """The modern-bases Qwen rows are configs/base/qwen2_5_vl.yaml's keys (so that scale_values reach
    them), each differing only on its axis."""
    import yaml
    from model_helpers import ROOT

    def flat(d, prefix=""):
        out = {}
        for k, v in d.items():
            if isinstance(v, dict) and k != "config":
                out.update(flat(v, f"{prefix}{k}."))
            else:
                out[f"{prefix}{k}"] = v
        return out

    base = flat(yaml.safe_load((ROOT / "configs/base/qwen2_5_vl.yaml").read_text()))
    axes = {"qwen2_5_vl-448": {}, "qwen2_5_vl-448-sps": {"model.init_args.spatial.enabled": True},
            "qwen2_5_vl-native": {"data.init_args.video_size": 1000, "model.init_args.vision.input_size": 1008}}
    for name, axis in axes.items():
        row = yaml.safe_load((ROOT / f"sweeps/rows/modern-bases/{name}.yaml").read_text())
        assert {**base, **axis} == row, name
    assert q.frame_side(1000) == 1008


def test_the_base_config_with_its_smoke_overlay_builds_through_the_cli_parser():
    """configs/base/qwen2_5_vl.yaml + configs/base/qwen2_5_vl.smoke.yaml, resolved as the CLI composes
    them: a random release from config dicts, 48 visual tokens per 112² clip, P-Adapters at [1, 3]."""
    from model_helpers import ROOT

    from hilmd.sweeps.check import resolve

    files = ["configs/hilmd.yaml", "configs/data/drama.yaml", "configs/scale/smoke.yaml",
             "configs/base/qwen2_5_vl.yaml", "configs/base/qwen2_5_vl.smoke.yaml"]
    config = resolve(["fit"] + [w for f in files for w in ("--config", f)] +
                     ["--model.init_args.spatial.enabled=true"], ROOT)
    args = config["model"]["init_args"]
    torch.manual_seed(0)
    model = HiLMD(**{k: v for k, v in args.items()})
    assert model.num_visual_tokens == 48 and config["data"]["init_args"]["video_size"] == 112
    assert sorted(int(b) for b in model.vision.p_adapters) == [1, 3]
    assert model.text_processor.eos_token_id == model.text_processor.tokenizer.convert_tokens_to_ids("<|im_end|>")
