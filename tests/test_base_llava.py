"""LLaVA-1.5 as a base (hilmd/model/bases/llava.py): a tiny random release in LLaVA's own Hugging Face
format (built from config dicts, save_pretrained into tmp_path), loaded through the hilmd config
with from_pretrained, against transformers' own LlavaForConditionalGeneration of the same folder."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from model_helpers import assert_h_read_at_answer_end, tiny_batch, tiny_settings

from hilmd.model import HiLMD
from hilmd.model.tokenizer import builtin_tokenizer
from hilmd.model.vision import CLIP_MEAN, CLIP_STD

PATCH, SIZE = 8, 32
TEXT = {"model_type": "llama", "hidden_size": 32, "intermediate_size": 64, "num_hidden_layers": 2,
        "num_attention_heads": 2, "num_key_value_heads": 2, "max_position_embeddings": 512}
VISION = {"model_type": "clip_vision_model", "hidden_size": 32, "intermediate_size": 64, "num_hidden_layers": 4,
          "num_attention_heads": 2, "image_size": SIZE, "patch_size": PATCH}


def write_release(folder, seed: int = 0, **top) -> str:
    """A tiny LLaVA-1.5-shaped release: model, tokenizer (with <image>) and LlavaProcessor."""
    from transformers import CLIPImageProcessor, LlavaConfig, LlavaForConditionalGeneration, LlavaProcessor

    tok = builtin_tokenizer()
    tok.add_special_tokens({"additional_special_tokens": ["<image>"]}, replace_extra_special_tokens=False)
    torch.manual_seed(seed)
    cfg = LlavaConfig(text_config={**TEXT, "vocab_size": len(tok)}, vision_config=VISION,
                      image_token_index=tok.convert_tokens_to_ids("<image>"), **top)
    LlavaForConditionalGeneration(cfg).save_pretrained(folder)
    images = CLIPImageProcessor(size={"shortest_edge": SIZE}, crop_size={"height": SIZE, "width": SIZE},
                                image_mean=list(CLIP_MEAN), image_std=list(CLIP_STD))
    LlavaProcessor(image_processor=images, tokenizer=tok, patch_size=PATCH, vision_feature_select_strategy="default",
                   num_additional_image_tokens=1).save_pretrained(folder)
    return str(folder)


@pytest.fixture(scope="module")
def release(tmp_path_factory):
    return write_release(tmp_path_factory.mktemp("llava") / "llava-tiny")


def llava_model(folder: str, num_frames: int = 3, st_adapter: bool = False, p_blocks=(0, 2), **over) -> HiLMD:
    torch.manual_seed(0)
    groups = dict(
        vision={"kind": "llava", "pretrained": None, "pool_tokens": None, "st_adapter": st_adapter,
                "num_frames": num_frames},
        spatial={"p_adapter_blocks": list(p_blocks)}, projection={"type": "llava_mlp"},
        llm={"kind": "llava", "pretrained": folder, "config": None}, prompt={"template": "llava15"})
    for group, values in over.items():
        groups[group] = {**groups.get(group, {}), **values}
    return HiLMD(**tiny_settings(**groups)).eval()


def reference(folder: str):
    from transformers import LlavaForConditionalGeneration

    return LlavaForConditionalGeneration.from_pretrained(folder).eval()


def pixels(frames: torch.Tensor) -> torch.Tensor:
    """Frames in [0, 1] -> the CLIP-normalised pixel_values both models get."""
    mean, std = torch.tensor(CLIP_MEAN).view(1, 3, 1, 1), torch.tensor(CLIP_STD).view(1, 3, 1, 1)
    return (frames - mean) / std


@torch.no_grad()
def test_alpha_zero_visual_tokens_and_logits_equal_transformers(release):
    """Every alpha = 0 (P-Adapters at blocks 0 and 2): Z_v and the logits are LLaVA's own, exactly."""
    model, ref = llava_model(release), reference(release)
    assert model.vision.p_adapters is not None and all(
        float(a.alpha) == 0 for a in model.vision.p_adapters.values())
    batch = tiny_batch(model)
    z_v, _ = model.encode_visual(batch)
    last = pixels(batch["video"][:, -1])
    want = torch.stack(ref.get_image_features(pixel_values=last).pooler_output)
    assert z_v.shape == (2, (SIZE // PATCH) ** 2, TEXT["hidden_size"])
    assert torch.equal(z_v, want)
    out = model.llm(model.embed_with_visual(batch["input_ids"], z_v), batch["attention_mask"])
    ref_out = ref(input_ids=batch["input_ids"], pixel_values=last, attention_mask=batch["attention_mask"])
    mask = batch["attention_mask"].bool()
    assert torch.equal(out.logits[mask], ref_out.logits[mask])


@torch.no_grad()
def test_st_adapters_at_zero_init_give_llava_features_of_every_frame(release):
    model, ref = llava_model(release, st_adapter=True), reference(release)
    assert model.vision.st_adapters is not None and len(model.vision.st_adapters) == 3   # the blocks before -2
    batch = tiny_batch(model)
    z_v, _ = model.encode_visual(batch)
    frames = pixels(batch["video"].flatten(0, 1))
    want = torch.stack(ref.get_image_features(pixel_values=frames).pooler_output).reshape(2, -1, TEXT["hidden_size"])
    assert torch.equal(z_v, want)
    # and a non-zero ST-Adapter does change them (the adapters are on the path)
    with torch.no_grad():
        for p in model.vision.st_adapters.parameters():
            p.add_(0.1)
    assert not torch.allclose(model.encode_visual(batch)[0], want)


def test_feature_layer_is_the_release_s(release):
    """-2: the second-to-last block's output (not the last block's, not after post_layernorm)."""
    model = llava_model(release, p_blocks=())
    tower = model.vision.vit
    assert tower.feature_layer == -2 and tower.num_blocks == 3 and not tower.keeps_cls
    x = pixels(torch.rand(1, 3, SIZE, SIZE, generator=torch.Generator().manual_seed(3)))
    with torch.no_grad():
        hs = tower.tower(pixel_values=x, output_hidden_states=True).hidden_states
        got = tower(x).last_hidden_state
    assert torch.equal(got, hs[-2][:, 1:]) and not torch.allclose(got, hs[-1][:, 1:])
    with pytest.raises(ValueError, match="outside the ViT's 3 blocks"):
        llava_model(release, p_blocks=(3,))   # block 3 never reaches the features


def test_image_tokens_match_the_processor_and_config(release):
    from transformers import LlavaConfig, LlavaProcessor

    model = llava_model(release, st_adapter=False)
    proc = LlavaProcessor.from_pretrained(release)
    image = (np.random.default_rng(0).random((SIZE, SIZE, 3)) * 255).astype(np.uint8)
    enc = proc(text="USER: <image>\nWhich object? ASSISTANT:", images=image, return_tensors="pt")
    cfg = LlavaConfig.from_pretrained(release)
    n_proc = int((enc["input_ids"] == cfg.image_token_index).sum())
    assert n_proc == (SIZE // PATCH) ** 2 == model.num_visual_tokens
    tp = model.text_processor
    assert tp.image_token_id == cfg.image_token_index
    assert tp.prompt_ids().count(tp.image_token_id) == n_proc
    # the processor's pixels are the ones the temporal stream computes from [0, 1] frames
    frame = torch.from_numpy(image).permute(2, 0, 1)[None].float() / 255
    assert torch.allclose(enc["pixel_values"], pixels(frame), atol=1e-5)


def test_prompt_is_the_llava15_chat_format(release):
    model = llava_model(release)
    tok, tp = model.text_processor.tokenizer, model.text_processor
    text = tok.decode(tp.prompt_ids(), skip_special_tokens=False)
    assert text.startswith("<s>USER: <image>") and text.endswith("\n" + tp.prompt + " ASSISTANT:")


def test_h_is_read_at_the_answer_end_of_the_chat_template(release):
    """H (detector.token answer_end) is the last-layer state at the </s> that closes each answer,
    found in input_ids here (not through the TextProcessor's own bookkeeping)."""
    model = llava_model(release, detector={"token": "answer_end"})
    batch = tiny_batch(model)
    tok = model.text_processor.tokenizer
    assert_h_read_at_answer_end(model, batch, tok.convert_tokens_to_ids("</s>"))


def test_answer_end_is_the_template_s_not_the_tokenizer_eos(release, tmp_path):
    """A tokenizer whose eos is another token: the llava15 answer is still closed by </s>."""
    from transformers import AutoTokenizer

    from hilmd.text import TextProcessor

    tok = AutoTokenizer.from_pretrained(release)
    tok.eos_token = "<pad>"
    tp = TextProcessor(tok, 4, template="llava15")
    enc = tp.encode("the ego car may turn left.")
    assert enc.input_ids[-1] == tok.convert_tokens_to_ids("</s>") == tp.eos_token_id
    with pytest.raises(ValueError, match="must name a chat template"):
        TextProcessor(tok, 4, template="llava-1.5")


def test_parts_come_from_one_release(release):
    with pytest.raises(ValueError, match="llm.kind is not llava"):
        HiLMD(**tiny_settings(vision={"kind": "llava", "pretrained": None},
                              projection={"type": "linear"}))
    with pytest.raises(ValueError, match="vision.pretrained must be null"):
        HiLMD(**tiny_settings(vision={"kind": "llava", "pretrained": release}, projection={"type": "llava_mlp"},
                              llm={"kind": "llava", "pretrained": release, "config": None}))


def test_random_release_from_config_dicts_trains_a_step():
    """Smoke: llm.config is the release's config as a dict; one step, every trainable part gets a gradient."""
    from model_helpers import perturb_zero_init

    torch.manual_seed(0)
    s = tiny_settings(vision={"kind": "llava", "pretrained": None, "pool_tokens": 4},
                      projection={"type": "llava_mlp"}, prompt={"template": "llava15"},
                      llm={"kind": "llava", "config": {"text_config": TEXT, "vision_config": VISION},
                           "training": "lora"})
    model = HiLMD(**s)
    perturb_zero_init(model)
    model.train()
    losses, _ = model(tiny_batch(model))
    losses["loss"].backward()
    named = [(n, p) for n, p in model.named_parameters() if p.requires_grad]
    assert any("lora_" in n for n, _ in named) and any(n.startswith("projection.mlp.") for n, _ in named)
    assert not any(n.startswith("vision.vit.") for n, _ in named)
    missing = [n for n, p in named if p.grad is None or not p.grad.any()]
    assert not missing, missing


def test_stage0_llava_is_stage0_s_parts_in_llava_format(tmp_path):
    """hilmd.artifacts.build_llava15 on stage-0-shaped folders: the tower is the CLIP tower, the text
    path is the Llama (logits on its vocabulary equal), and the 2-layer projector computes the aligned
    linear map; the folder loads through llm.kind llava (from_pretrained) as at the paper scale."""
    from transformers import CLIPVisionConfig, CLIPVisionModel, LlamaConfig, LlamaForCausalLM

    from hilmd.artifacts import build_llava15, save_linear_projection

    torch.manual_seed(0)
    tok = builtin_tokenizer()
    llama = LlamaForCausalLM(LlamaConfig(**{k: v for k, v in TEXT.items() if k != "model_type"}, vocab_size=len(tok),
                                         tie_word_embeddings=True)).eval()
    llama.save_pretrained(tmp_path / "llm")
    tok.save_pretrained(tmp_path / "llm")
    vision = {k: v for k, v in VISION.items() if k != "model_type"} | {"hidden_size": 16, "num_attention_heads": 2}
    tower = CLIPVisionModel(CLIPVisionConfig(**vision)).eval()
    tower.save_pretrained(tmp_path / "clip_vision")
    linear = torch.nn.Linear(16, TEXT["hidden_size"])
    save_linear_projection(linear, tmp_path / "projection")
    folder = build_llava15(tmp_path)

    model = llava_model(str(folder), p_blocks=())
    x = torch.randn(2, 5, 16)
    with torch.no_grad():
        assert torch.allclose(model.projection(x), linear(x), atol=1e-5)
        ids = torch.tensor([tok("the ego car may turn left.")["input_ids"]])
        got = model.llm(model.llm.embed(ids), torch.ones_like(ids)).logits
        want = llama(input_ids=ids).logits
    assert got.shape[-1] == len(tok) + 1                       # + <image>
    assert torch.equal(got[..., : len(tok)], want)
    state = model.vision.vit.tower.state_dict()
    assert all(torch.equal(v, state[k]) for k, v in tower.state_dict().items())


def test_llava_rows_carry_the_base_config_s_keys():
    """The modern-bases rows are configs/base/llava15.yaml's keys (so that scale_values reach them):
    each LLaVA row holds every key of the base config with its value, and differs only on its axis."""
    import yaml
    from model_helpers import ROOT

    def flat(d, prefix=""):
        out = {}
        for k, v in d.items():
            key = f"{prefix}{k}"
            if isinstance(v, dict) and k not in ("config",):
                out.update(flat(v, key + "."))
            else:
                out[key] = v
        return out

    base = flat(yaml.safe_load((ROOT / "configs/base/llava15.yaml").read_text()))
    axes = {"llava15": {}, "llava15-st": {"model.init_args.vision.st_adapter": True},
            "llava15-sps": {"model.init_args.spatial.enabled": True}}
    for name, axis in axes.items():
        row = yaml.safe_load((ROOT / f"sweeps/rows/modern-bases/{name}.yaml").read_text())
        assert {**base, **axis} == row, name


def test_stage0_llava_too_narrow_for_the_exact_projector_says_so(tmp_path):
    from transformers import LlavaConfig
    from transformers.models.llava.modeling_llava import LlavaMultiModalProjector

    from hilmd.artifacts import llava_projector

    cfg = LlavaConfig(text_config={**TEXT}, vision_config={**VISION})
    with pytest.raises(ValueError, match="2 x 32 <= 32"):
        llava_projector(torch.zeros(32, 32), torch.zeros(32), LlavaMultiModalProjector(cfg))


def test_llm_config_beside_the_folder_is_what_the_row_expects(release):
    """The rows name the release they expect (model_type, feature selection): another folder is refused."""
    ok = llava_model(release, llm={"kind": "llava", "pretrained": release,
                                   "config": {"model_type": "llava", "vision_feature_layer": -2}})
    assert ok.vision.vit.feature_layer == -2
    with pytest.raises(ValueError, match="vision_feature_layer = -2, llm.config expects -1"):
        llava_model(release, llm={"kind": "llava", "pretrained": release, "config": {"vision_feature_layer": -1}})
    with pytest.raises(ValueError, match=r"llm.config.vision_config expects 336"):
        llava_model(release, llm={"kind": "llava", "pretrained": release, "config": {"vision_config": {"image_size": 336}}})
