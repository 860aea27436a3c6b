"""Stage 0 on a miniature recipe: deterministic, saved with save_pretrained, loaded by the model."""

from __future__ import annotations

import json

import pytest
import torch
from stage0_helpers import MINI

from hilmd.artifacts import Stage0Recipe, build, ensure_artifacts


@pytest.fixture(scope="module")
def mini_artifacts(tmp_path_factory):
    out = tmp_path_factory.mktemp("stage0") / "tiny-v3"
    record = build(out, Stage0Recipe(**MINI), progress=False)
    return out, record


def test_stage0_writes_every_artifact_with_its_record(mini_artifacts):
    out, record = mini_artifacts
    for name in ("tokenizer", "llm", "clip", "clip_vision", "projection", "llava15", "resnet50", "vit_b"):
        assert (out / name).is_dir(), name
    saved = json.loads((out / "stage0.json").read_text())
    assert saved["recipe"]["version"] == "tiny-v3" and saved["recipe"]["clips"] == 16
    assert set(saved["times_s"]) >= {"render", "tokenizer", "llm", "clip", "resnet50", "vit_b", "total"}
    assert not out.with_name(out.name + ".partial").exists()


def test_tokenizer_round_trips_rolisp_text(mini_artifacts):
    from transformers import AutoTokenizer

    tok = AutoTokenizer.from_pretrained(mini_artifacts[0] / "tokenizer")
    text = "there is red car cutting into the ego lane. The location is at [0.465, 0.495, 0.490, 0.614]."
    ids = tok(text)["input_ids"]
    assert ids[0] == tok.bos_token_id
    assert tok.decode(ids, skip_special_tokens=True) == text  # byte-level: exact


def test_stage0_is_deterministic(mini_artifacts, tmp_path):
    out, _ = mini_artifacts
    again = tmp_path / "tiny-v3"
    build(again, Stage0Recipe(**MINI), progress=False)
    from safetensors.torch import load_file

    for name in ("llm", "clip_vision", "projection", "resnet50", "llava15"):
        a, b = load_file(out / name / "model.safetensors"), load_file(again / name / "model.safetensors")
        assert a.keys() == b.keys()
        for k in a:
            assert torch.equal(a[k], b[k]), f"{name}:{k} differs between two builds"


def test_model_loads_stage0_weights_through_from_pretrained(mini_artifacts):
    from transformers import CLIPVisionModel

    from hilmd.model import HiLMD

    out, _ = mini_artifacts
    model = HiLMD(
        vision={"kind": "clip", "pretrained": str(out / "clip_vision"), "st_adapter_dim": 8, "pool_tokens": 4},
        spatial={"config": {"widths": [8, 16, 32, 64], "depths": [1, 1, 1, 1]}, "dim": 16, "num_heads": 2,
                 "encoder": "resnet50", "pretrained": str(out / "resnet50"), "num_p_adapters": 2},
        projection={"type": "linear", "proj_pretrained": str(out / "projection")},
        llm={"pretrained": str(out / "llm")},
        detector={"dim": 16, "num_heads": 2},
    )
    ref = dict(CLIPVisionModel.from_pretrained(out / "clip_vision").named_parameters())
    # the frozen ViT inside the model holds exactly the stage-0 weights
    found = 0
    for name, p in model.named_parameters():
        for key, q in ref.items():
            if name.endswith("." + key) and p.shape == q.shape and "adapter" not in name:
                assert torch.equal(p.detach(), q.detach()), name
                found += 1
    assert found >= len(ref) - 2  # every ViT tensor (a pooler-free tower) is found in the model
    assert model.llm.tokenizer.bos_token_id is not None
    from safetensors.torch import load_file

    proj = load_file(out / "projection" / "model.safetensors")
    assert torch.equal(model.projection.proj.weight.detach(), proj["weight"])   # the aligned projection
    assert torch.equal(model.projection.proj.bias.detach(), proj["bias"])
    assert model.projection.proj.weight.requires_grad                          # ... and it keeps training


def test_stage0_visual_tokens_are_the_models_own(mini_artifacts):
    """The projection is aligned on the tokens the fine-tuned model will compute for the same frame."""
    import numpy as np

    from hilmd.artifacts import keyframe_features
    from hilmd.model import HiLMD

    out, _ = mini_artifacts
    rng = np.random.default_rng(0)
    frames = rng.integers(0, 256, (2 * 3, 64, 64, 3), dtype=np.uint8)          # 2 clips x 3 frames
    feats = keyframe_features({"images": frames}, out / "clip_vision", Stage0Recipe(**MINI))
    model = HiLMD(vision={"kind": "clip", "pretrained": str(out / "clip_vision"), "st_adapter": False,
                          "pool_tokens": 4, "num_frames": 1},
                  spatial={"config": {"widths": [8, 16, 32, 64], "depths": [1, 1, 1, 1]}, "dim": 16,
                           "num_heads": 2, "num_p_adapters": 2},
                  projection={"type": "linear"}, llm={"pretrained": str(out / "llm")},
                  detector={"dim": 16, "num_heads": 2}).eval()
    video = torch.from_numpy(frames[2::3]).permute(0, 3, 1, 2).float()[:, None] / 255.0
    hr = torch.rand(2, 1, 3, 64, 64)
    with torch.no_grad():
        spatial = torch.cat(model.spatial_encoder(hr), dim=1)
        v = model.vision(video, spatial)                 # P-Adapters start at alpha = 0: the identity
    assert feats.shape == v.shape == (2, 4, model.vision.dim)
    assert torch.allclose(feats, v, atol=1e-5)


def test_linear_projection_loads_a_minigpt4_checkpoint_and_rejects_a_wrong_shape(tmp_path):
    from hilmd.model.projection import LinearProjection

    w, b = torch.randn(6, 4), torch.randn(6)
    torch.save({"model": {"llama_proj.weight": w, "llama_proj.bias": b, "other": torch.zeros(1)}},
               tmp_path / "minigpt4.pth")
    proj = LinearProjection(4, 6, num_tokens=2)
    proj.load_pretrained(tmp_path / "minigpt4.pth")
    assert torch.equal(proj.proj.weight.detach(), w) and torch.equal(proj.proj.bias.detach(), b)
    with pytest.raises(ValueError, match="does not fit"):
        LinearProjection(5, 6, num_tokens=2).load_pretrained(tmp_path / "minigpt4.pth")
    with pytest.raises(FileNotFoundError, match="model.safetensors"):
        LinearProjection(4, 6, num_tokens=2).load_pretrained(tmp_path)


def test_ensure_artifacts_is_cached(mini_artifacts, monkeypatch):
    out, _ = mini_artifacts
    calls = []
    monkeypatch.setattr("hilmd.artifacts.build", lambda *a, **k: calls.append(a))
    assert ensure_artifacts("tiny", out.parent) == out
    assert calls == []  # stage0.json present: nothing rebuilt
    assert ensure_artifacts("smoke", out.parent) is None


def test_lm_conversations_have_the_text_processors_token_boundaries(mini_artifacts):
    """The frozen LM must later see the token boundaries it was trained on: the template's text is
    split around the visual slot exactly as the TextProcessor splits it around its placeholders."""
    from transformers import AutoTokenizer

    from hilmd.artifacts import encode
    from hilmd.text import DEFAULT_PROMPT, IMAGE_TOKEN, TextProcessor

    tok = AutoTokenizer.from_pretrained(mini_artifacts[0] / "tokenizer")
    answer = "there is red car cutting into the ego lane. The ego car may move straight ahead. Please need to halt."
    lm = encode(tok, "red car on the left near cutting in", DEFAULT_PROMPT, answer)
    tp = TextProcessor(tok, num_visual_tokens=3)
    enc = tp.encode(answer)
    image_id = tok.convert_tokens_to_ids(IMAGE_TOKEN)
    first = enc.input_ids.index(image_id)
    before, after = enc.input_ids[:first], enc.input_ids[first + 3:]
    slot = tok(" red car on the left near cutting in ", add_special_tokens=False)["input_ids"]
    assert lm == before + slot + after


def test_answer_only_loss_targets_the_answer_and_its_eos(mini_artifacts):
    from transformers import AutoTokenizer

    from hilmd.artifacts import encode, text_labels
    from hilmd.text import DEFAULT_PROMPT, IGNORE_INDEX

    tok = AutoTokenizer.from_pretrained(mini_artifacts[0] / "tokenizer")
    answer = "there is red car cutting into the ego lane. The ego car may move straight ahead. Please need to halt."
    ids, start = encode(tok, "red car on the left near cutting in", DEFAULT_PROMPT, answer, with_start=True)
    assert ids == encode(tok, "red car on the left near cutting in", DEFAULT_PROMPT, answer)
    assert tok.decode(ids[start:-1]) == answer and ids[-1] == tok.eos_token_id
    labels = text_labels(ids, start, "answer")
    assert labels[:start] == [IGNORE_INDEX] * start and labels[start:] == ids[start:]
    assert text_labels(ids, start, "all") == ids
    with pytest.raises(ValueError, match="llm_loss"):
        text_labels(ids, start, "prompt")


def test_stage0_reading_benchmark_scores_text_visual_and_empty_slots(mini_artifacts, tmp_path):
    from run_helpers import benchmark

    mod = benchmark("stage0_reading")
    out = tmp_path / "reading.json"
    assert mod.main(["--artifacts", str(mini_artifacts[0]), "--clips", "3", "--render", "128x80", "--json", str(out)]) == 0
    res = json.loads(out.read_text())
    assert set(res) >= {"text", "visual", "empty"} and res["clips"] == 3
    for slot in ("text", "visual", "empty"):
        assert 0.0 <= res[slot]["risk"] <= 100.0 and res[slot]["missing"] == 0
    # the same slot for every clip: one caption for all of them
    assert res["empty"]["distinct"] == 1 and res["empty"]["mode_share"] == 100.0


def test_recipe_variants_get_their_own_folder_and_bad_keys_fail():
    from hilmd.artifacts import RECIPE_VERSION, custom_recipe

    recipe, name = custom_recipe(['llm_loss="answer"', "llm_mix=[4, 4, 1]", "llm_steps=600"])
    assert (recipe.llm_loss, recipe.llm_mix, recipe.llm_steps) == ("answer", (4, 4, 1), 600)
    assert name.startswith(RECIPE_VERSION + "-") and name != RECIPE_VERSION
    assert custom_recipe(["llm_loss=answer", "llm_mix=[4,4,1]", "llm_steps=600"])[1] == name   # same changes, same folder
    assert custom_recipe(["llm_steps=601"])[1] != name
    for bad in ("llm_stepz=3", "version=x", "llm_steps"):
        with pytest.raises(ValueError, match="recipe field"):
            custom_recipe([bad])


def test_weighted_answer_forms_change_the_lm_and_uniform_weights_do_not(tmp_path):
    """llm_mix (1, 1, 1) is the uniform draw of tiny-v3 (same weights as leaving it out); (4, 4, 1)
    draws other conversations, so the LM differs."""
    from safetensors.torch import load_file

    from hilmd.artifacts import corpus, render_world, train_llm, train_tokenizer

    recipe = Stage0Recipe(**{**MINI, "llm_steps": 4})
    world = render_world(recipe, progress=False)
    conv = corpus(world)
    tok = train_tokenizer([" ".join(c) for c in conv], [], recipe.vocab_size, tmp_path / "tok")
    outs = {}
    for name, mix, loss in (("a", (1, 1, 1), "all"), ("b", (2, 2, 2), "all"), ("c", (4, 4, 1), "all"),
                            ("d", (1, 1, 1), "answer")):
        r = Stage0Recipe(**{**MINI, "llm_steps": 4, "llm_mix": mix, "llm_loss": loss})
        train_llm(conv, tok, r, tmp_path / name, lambda m: None)
        outs[name] = load_file(tmp_path / name / "model.safetensors")
    same = lambda x, y: all(torch.equal(outs[x][k], outs[y][k]) for k in outs[x])  # noqa: E731
    assert same("a", "b")
    assert not same("a", "c") and not same("a", "d")
    for bad in ((1, 1), (1, -1, 1), (0, 0, 0)):
        with pytest.raises(ValueError, match="llm_mix"):
            train_llm(conv, tok, Stage0Recipe(**{**MINI, "llm_steps": 1, "llm_mix": bad}), tmp_path / "bad", lambda m: None)
