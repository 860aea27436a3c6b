"""The evaluation step encodes each clip once and reads H from the decoding: the same losses,
captions and boxes as a teacher-forced pass + generation with its own encoding + one more LLM pass
over prompt and answer (the implementation before), at every kind of answer end (eos inside the
decoding, eos as the last decoded token, cut by max_new_tokens)."""

from __future__ import annotations

import pytest
import torch
from model_helpers import tiny_batch, tiny_model

from hilmd.model.hidden import TOKENS
from hilmd.text import BoxText


def reference_generate(model, batch) -> tuple[list[dict], list[int]]:
    """Generation as it was: its own encoding, plain decoding, H from a second full pass."""
    g, tp = model.settings["generation"], model.text_processor
    z_v, scales = model.encode_visual(batch)
    ids, attn = batch["gen_input_ids"], batch["gen_attention_mask"]
    emb = model.embed_with_visual(ids, z_v)
    gen = model.llm.generate(emb, attn, max_new_tokens=g.max_new_tokens, num_beams=g.num_beams, do_sample=False,
                             repetition_penalty=g.repetition_penalty, eos_token_id=tp.eos_token_id,
                             pad_token_id=tp.pad_token_id, suppress_tokens=[tp.image_token_id], use_cache=True)
    lengths = [r.index(tp.eos_token_id) + 1 if tp.eos_token_id in r else len(r) for r in gen.tolist()]
    h = model._hidden_after_generation(emb, attn, gen, lengths) if model.detector.uses_query else None
    boxes = model.detector.predict(model._run_detector(h, *model._detector_features(z_v, scales))).clamp(0, 1)
    preds = []
    for i in range(len(lengths)):
        caption, _ = tp.decode(gen[i, : lengths[i]])
        caption, _ = BoxText().parse(caption)
        preds.append({"id": batch["id"][i], "image_id": batch["image_id"][i], "caption": caption,
                      "boxes": [float(v) for v in boxes[i]]})
    return preds, lengths


def _set_eos(model, batch, step: int, max_new_tokens: int) -> None:
    """Make the token row 0 decodes at ``step`` the eos, and cut decoding at ``max_new_tokens``."""
    g, tp = model.settings["generation"], model.text_processor
    with torch.no_grad():
        z_v, _ = model.encode_visual(batch)
        emb = model.embed_with_visual(batch["gen_input_ids"], z_v)
        gen = model.llm.generate(emb, batch["gen_attention_mask"], max_new_tokens=g.max_new_tokens,
                                 eos_token_id=tp.eos_token_id, pad_token_id=tp.pad_token_id,
                                 suppress_tokens=[tp.image_token_id], use_cache=True)
    tp.eos_token_id = int(gen[0, step])
    g.max_new_tokens = max_new_tokens


# (eos step in row 0, max_new_tokens): None = the model's own eos (never reached here: every row cut)
ENDS = [None, (2, 8), (4, 5), (0, 3)]


@pytest.mark.parametrize("token", TOKENS.names())
@pytest.mark.parametrize("end", ENDS)
def test_eval_outputs_equal_the_separate_passes(token, end):
    model = tiny_model(detector={"token": token}).eval()
    batch = tiny_batch(model)
    if end is not None:
        _set_eos(model, batch, *end)
    with torch.no_grad():
        want, lengths = reference_generate(model, batch)
        want_loss = model(batch)[0]
        encodes = []
        encode = model.encode_visual
        model.encode_visual = lambda b: encodes.append(1) or encode(b)
        losses, got = model.eval_outputs(batch)
    assert len(encodes) == 1     # the clip is encoded once for the loss and the generation
    if end is not None:   # the case asked for happened: row 0 ends with the eos at its step
        assert lengths[0] == end[0] + 1 and max(lengths) <= end[1]
    else:
        assert lengths == [model.settings["generation"].max_new_tokens] * 2
    assert {k: float(v) for k, v in losses.items()} == {k: float(v) for k, v in want_loss.items()}
    assert [p["caption"] for p in got] == [p["caption"] for p in want]
    assert [p["id"] for p in got] == [p["id"] for p in want]
    for p, q in zip(got, want):   # H through the KV cache vs a full pass: float round-off only
        assert p["boxes"] == pytest.approx(q["boxes"], abs=1e-5)


def test_h_from_decoding_is_the_state_training_reads():
    """H read from the decoding at answer_end == the teacher-forced pass's H over prompt + generated answer."""
    model = tiny_model(detector={"token": "answer_end"}).eval()
    batch = tiny_batch(model)
    _set_eos(model, batch, 2, 6)
    tp, g = model.text_processor, model.settings["generation"]
    captured = []
    run = model._run_detector
    model._run_detector = lambda h, *args: captured.append(h) or run(h, *args)
    with torch.no_grad():
        model.generate(batch)
        (h,) = captured
        z_v, _ = model.encode_visual(batch)
        attn = batch["gen_attention_mask"]
        emb = model.embed_with_visual(batch["gen_input_ids"], z_v)
        gen = model.llm.generate(emb, attn, max_new_tokens=g.max_new_tokens, eos_token_id=tp.eos_token_id,
                                 pad_token_id=tp.pad_token_id, suppress_tokens=[tp.image_token_id], use_cache=True)
        rows = gen.tolist()
        lengths = [r.index(tp.eos_token_id) + 1 if tp.eos_token_id in r else len(r) for r in rows]
        for i, n in enumerate(lengths):
            # the row alone, unpadded, through the LLM as training runs it (position ids from the mask)
            keep = attn[i].bool()
            seq = torch.cat([emb[i, keep], model.llm.embed(gen[i, :n])], dim=0)[None]
            ref = model.llm(seq, torch.ones(seq.shape[:2], dtype=torch.long)).hidden_states[-1][0, -1]
            assert torch.allclose(h[i], ref, atol=1e-5), (i, n, (h[i] - ref).abs().max())
    assert lengths[0] == 3 and rows[0][2] == tp.eos_token_id


@pytest.mark.parametrize("overrides", [{"llm": {"training": "lora"}}, {"detector": {"type": "mlp"}}])
def test_other_models_read_h_from_the_decoding_too(overrides):
    model = tiny_model(**overrides).eval()
    batch = tiny_batch(model)
    _set_eos(model, batch, 3, 6)
    with torch.no_grad():
        want, _ = reference_generate(model, batch)
        _, got = model.eval_outputs(batch)
    assert [p["caption"] for p in got] == [p["caption"] for p in want]
    for p, q in zip(got, want):
        assert p["boxes"] == pytest.approx(q["boxes"], abs=1e-5)


def test_beam_search_keeps_the_full_pass():
    model = tiny_model(generation={"num_beams": 2, "max_new_tokens": 5}).eval()
    batch = tiny_batch(model)
    with torch.no_grad():
        want, _ = reference_generate(model, batch)
        got = model.generate(batch)
    assert got == want
