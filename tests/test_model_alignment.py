"""Token alignment: the label mask, the caption loss against the LM's own ``labels=`` loss, and the
detector's H at ``answer_end`` read at the same token in training and after generation."""

from __future__ import annotations

import pytest
import torch
from model_helpers import BOXES, CAPTIONS, tiny_batch, tiny_model

from hilmd.model.loss import Criterion
from hilmd.text import IGNORE_INDEX


@pytest.fixture(scope="module")
def model():
    return tiny_model(seed=0).eval()


def test_label_mask_is_exactly_the_answer_and_its_eos(model):
    tp = model.text_processor
    batch = tp(CAPTIONS, BOXES)
    for i, caption in enumerate(CAPTIONS):
        keep = batch["attention_mask"][i].bool()
        ids, labels = batch["input_ids"][i, keep], batch["labels"][i, keep]
        prompt = batch["gen_input_ids"][i, batch["gen_attention_mask"][i].bool()]
        answer = tp.tokenizer(tp.answer_text(caption, BOXES[i]), add_special_tokens=False)["input_ids"]
        n = len(prompt)
        assert torch.equal(ids[:n], prompt)                           # the training input starts with the prompt
        assert (labels[:n] == IGNORE_INDEX).all(), "a prompt token is supervised"
        assert labels[n:].tolist() == answer + [tp.eos_token_id], "the first answer token or the eos is not"


def test_caption_loss_is_the_lms_own_labels_loss(model):
    """transformers' causal LM shifts the labels itself (position t predicts token t+1): given the same
    inputs and labels, its loss is L_cap exactly."""
    batch = tiny_batch(model)
    with torch.no_grad():
        losses, _ = model(batch)
        z_v, _ = model.encode_visual(batch)
        emb = model.embed_with_visual(batch["input_ids"], z_v)
        attn = batch["attention_mask"]
        pos = (attn.cumsum(-1) - 1).clamp(min=0)
        lm = model.llm.model
        out = lm(inputs_embeds=emb, attention_mask=attn, position_ids=pos)
        # the LM's own loss for ``labels=`` (its vocab_size is the base one; the added tokens widen the logits)
        base = lm.get_base_model() if hasattr(lm, "get_base_model") else lm
        own = base.loss_function(out.logits, batch["labels"], vocab_size=out.logits.shape[-1])
        direct = Criterion.caption_loss(out.logits, batch["labels"])
    assert torch.isfinite(own) and own > 1.0  # random weights: near log(vocab)
    torch.testing.assert_close(losses["loss_cap"], own, rtol=1e-5, atol=1e-6)
    torch.testing.assert_close(direct, own, rtol=1e-5, atol=1e-6)


def _capture_h(model):
    """Record the H the model hands its detector (forward and generate both go through _run_detector)."""
    seen = []
    original = model._run_detector

    def run(h, feats, positions):
        seen.append(h.detach().clone())
        return original(h, feats, positions)

    model._run_detector = run
    return seen


def test_answer_end_query_is_the_same_in_training_and_after_generation(monkeypatch):
    """detector.token: answer_end -- H is the last-layer state at the answer's eos: in the teacher-forced
    pass, and in the pass after generation when the model 'generates' the reference answer."""
    model = tiny_model(seed=0, detector={"token": "answer_end"}, generation={"max_new_tokens": 64}).eval()
    batch = tiny_batch(model)
    tp = model.text_processor
    seen = _capture_h(model)
    with torch.no_grad():
        model(batch)
        h_train = seen.pop()
        # the reference: the state at the eos, from an unpadded teacher-forced pass of each row alone
        z_v, _ = model.encode_visual(batch)
        ref = []
        for i in range(len(CAPTIONS)):
            keep = batch["attention_mask"][i].bool()
            ids = batch["input_ids"][i : i + 1, keep]
            assert ids[0, -1] == tp.eos_token_id
            hidden = model.llm(model.embed_with_visual(ids, z_v[i : i + 1]), torch.ones_like(ids)).hidden_states[-1]
            ref.append(hidden[0, -1])
            assert not torch.allclose(hidden[0, -1], hidden[0, -2], atol=1e-3)  # neighbouring states differ
        ref = torch.stack(ref)
        # real decoding, forced to write the reference answers (eos, then padding): the states H is
        # read from are the ones the LM computes while it decodes
        answers = [batch["labels"][i][batch["labels"][i] != IGNORE_INDEX] for i in range(len(CAPTIONS))]
        width = max(len(a) for a in answers) + 2
        gen = torch.full((len(answers), width), tp.pad_token_id, dtype=torch.long)
        for i, a in enumerate(answers):
            gen[i, : len(a)] = a

        def force(input_ids, scores):       # input_ids: the tokens generated so far (inputs_embeds)
            step = input_ids.shape[1]
            out = torch.full_like(scores, float("-inf"))
            out[torch.arange(len(scores)), gen[:, step]] = 0.0
            return out

        real = model.llm.generate
        monkeypatch.setattr(model.llm, "generate", lambda *a, **k: real(*a, logits_processor=[force], **k))
        preds = model.generate(batch)
        h_gen = seen.pop()
    assert [p["id"] for p in preds] == batch["id"]
    torch.testing.assert_close(h_train, ref, rtol=1e-4, atol=1e-5)
    torch.testing.assert_close(h_gen, ref, rtol=1e-4, atol=1e-5)
