"""Trainable / frozen declaration, gradients, one optimisation step, parameter counts per axis."""

import re

import pytest
import torch
from model_helpers import perturb_zero_init, tiny_batch, tiny_model

from hilmd.model.detector import DETECTORS

# every detector type frozen, and LoRA with the two detectors whose trainable sets differ most
CASES = [(d, "frozen") for d in DETECTORS.names()]
CASES += [("query_aware", "lora"), ("llm_vocab", "lora")]


def _step(model, batch):
    model.optimizers = None
    opt = model.configure_optimizers()
    opt = opt["optimizer"] if isinstance(opt, dict) else opt
    model.train()
    losses, _ = model(batch)
    opt.zero_grad()
    losses["loss"].backward()
    return opt, losses


@pytest.mark.parametrize("det,training", CASES)
def test_gradients_reach_exactly_the_trainable_parameters_and_a_step_lowers_the_loss(det, training):
    # the loss is compared in train mode (BatchNorm on batch statistics, as in the step itself);
    # LoRA dropout is 0 so that the two evaluations are deterministic
    model = tiny_model(detector={"type": det}, llm={"training": training, "lora_dropout": 0.0},
                       optim={"lr_mllm": 1e-3, "lr_spatial": 1e-3, "max_steps": 10})
    perturb_zero_init(model)
    batch = tiny_batch(model)
    model.train()

    def objective(losses):
        # L_act's target (the best-IoU scale) moves with the boxes, so one step may flip it and raise
        # L_act by a discrete jump; the step must lower the rest of the objective, whose target is fixed.
        lam = model.criterion.lambda_det
        return float(losses["loss"] - lam * losses.get("loss_act", 0.0))

    with torch.no_grad():
        before = objective(model(batch)[0])
    opt, losses = _step(model, batch)
    if DETECTORS.get(det).build is not None:
        assert {"loss_cap", "loss_box"} <= set(losses)
    else:
        assert set(losses) == {"loss", "loss_cap"}
    groups = model.trainable_parameter_groups()
    trainable = {n for g in groups.values() for n, _ in g}
    for name, p in model.named_parameters():
        if name in trainable:
            assert p.requires_grad, name
            assert p.grad is not None and p.grad.abs().sum() > 0, f"no gradient for trainable {name}"
        else:
            assert not p.requires_grad and p.grad is None, f"frozen {name} got a gradient"
    assert all(not n.startswith("vision.vit.") for n in trainable)
    if training == "frozen":
        assert all(not n.startswith("llm.model.") for n in trainable)
    else:
        assert {n for n in trainable if n.startswith("llm.model.")} == {
            n for n, _ in model.named_parameters() if "lora_" in n}
    assert any(n.startswith("llm.added.") for n in trainable) == DETECTORS.get(det).trains_added_tokens
    opt.step()
    with torch.no_grad():
        after = objective(model(batch)[0])
    assert after < before, (before, after)


def test_frozen_parts_stay_in_eval_mode():
    model = tiny_model(llm={"training": "lora"})
    model.train()
    assert not model.vision.vit.training
    assert model.spatial_encoder.training and model.vision.st_adapters.training
    drop = [m for n, m in model.llm.model.named_modules() if "lora_dropout" in n]
    assert drop and all(m.training for m in drop)
    base = [m for n, m in model.llm.model.named_modules() if n.endswith("self_attn")]
    assert base and not any(m.training for m in base)


def test_text_decoder_trains_fully_from_scratch():
    model = tiny_model(llm={"kind": "text_decoder"})
    counts = model.parameter_counts()
    assert counts["llm"]["trainable"] == counts["llm"]["total"] > 0


def _grads_after_backward(model, batch):
    model.train()
    losses, det_out = model(batch)
    losses["loss"].backward()
    return losses, det_out


def _assert_exactly_the_trainable_get_gradients(model):
    """Every trainable parameter in the graph with a gradient (DDP runs without the unused-parameter
    search), none of the frozen ones. ``llm.added.embed``: the <image> row, overwritten by Z_v, gets 0."""
    for name, p in model.named_parameters():
        if p.requires_grad:
            assert p.grad is not None, f"trainable {name} is not in the objective's graph"
            assert name == "llm.added.embed" or p.grad.abs().sum() > 0, f"no gradient for trainable {name}"
        else:
            assert p.grad is None, f"frozen {name} got a gradient"


def test_caption_only_trains_on_the_caption_loss_alone_and_never_runs_the_detector():
    model = tiny_model(loss={"mode": "caption_only", "lambda_det": 1.0},
                       optim={"lr_mllm": 1e-3, "lr_spatial": 1e-3, "max_steps": 10})
    perturb_zero_init(model)
    batch = tiny_batch(model)
    init = {n: p.detach().clone() for n, p in model.detector.named_parameters()}
    opt, losses = _step(model, batch)
    assert set(losses) == {"loss", "loss_cap"} and torch.equal(losses["loss"], losses["loss_cap"])
    assert model.criterion.weights()["loss_box"] == 0.0
    det = [(n, p) for n, p in model.named_parameters() if n.startswith("detector.")]
    assert det and all(not p.requires_grad and p.grad is None for _, p in det)
    assert not any(n.startswith("detector.") for g in model.trainable_parameter_groups().values() for n, _ in g)
    # the spatial stream still learns, from L_cap through the P-Adapters
    assert model.vision.p_adapters is not None
    for prefix in ("spatial_encoder.", "vision.p_adapters.", "projection."):
        assert any(p.grad is not None and p.grad.abs().sum() > 0 for n, p in model.named_parameters()
                   if n.startswith(prefix)), prefix
    _assert_exactly_the_trainable_get_gradients(model)
    opt.step()
    assert all(torch.equal(p, init[n]) for n, p in model.detector.named_parameters())   # stays at init
    model.eval()
    preds = model.generate(batch)   # the same eval path: boxes from the untrained head
    assert all(p["boxes"] is not None and len(p["boxes"]) == 4 for p in preds)


def test_detection_only_total_is_lambda_det_times_the_detector_loss():
    lam = 3.0
    model = tiny_model(loss={"mode": "detection_only", "lambda_det": lam, "giou_weight": 0.5})
    perturb_zero_init(model)
    losses, det_out = _grads_after_backward(model, tiny_batch(model))
    assert det_out is not None and model.criterion.weights()["loss_cap"] == 0.0
    l_det = losses["loss_act"] + losses["loss_box"] + 0.5 * losses["loss_giou"]
    assert float(losses["loss"].detach()) == pytest.approx(lam * float(l_det.detach()), rel=1e-6)
    assert float(losses["loss_cap"]) > 0 and not losses["loss_cap"].requires_grad   # logged, detached
    # L_det reaches the projection, the spatial stream (HRS encoder, P-Adapters) and the detector
    for name in ("projection.proj.weight", "spatial_encoder.proj.0.weight", "detector.box_head.layers.0.weight"):
        assert dict(model.named_parameters())[name].grad.abs().sum() > 0, name
    assert any(n.startswith("vision.p_adapters.") and p.grad.abs().sum() > 0 for n, p in model.named_parameters())
    _assert_exactly_the_trainable_get_gradients(model)


def test_joint_total_is_the_caption_loss_plus_lambda_det_times_the_detector_loss():
    model = tiny_model(loss={"mode": "joint", "lambda_det": 3.0})
    perturb_zero_init(model)
    losses, _ = _grads_after_backward(model, tiny_batch(model))
    want = losses["loss_cap"] + 3.0 * (losses["loss_act"] + losses["loss_box"])
    assert float(losses["loss"].detach()) == pytest.approx(float(want.detach()), rel=1e-6)
    assert losses["loss_cap"].requires_grad
    _assert_exactly_the_trainable_get_gradients(model)


TEXT_DECODER = {"kind": "text_decoder", "config": {"model_type": "llama", "hidden_size": 64, "intermediate_size": 128,
                                                   "num_hidden_layers": 2, "num_attention_heads": 4,
                                                   "num_key_value_heads": 4}}


@pytest.mark.parametrize("mode, overrides, frozen_parts", [
    ("caption_only", {"spatial": {"num_p_adapters": 0}}, {"detector", "hrs_encoder"}),   # I feeds only the detector
    ("detection_only", {"detector": {"type": "detr"}}, {"projection", "st_adapters", "p_adapters"}),  # no H
    ("detection_only", {"detector": {"type": "mlp"}}, set()),
    ("detection_only", {"llm": {"training": "lora", "lora_dropout": 0.0}}, set()),
    ("detection_only", {"llm": TEXT_DECODER}, set()),   # the output head alone (below)
], ids=["caption_only-no-P", "detection_only-detr", "detection_only-mlp", "detection_only-lora",
        "detection_only-text_decoder"])
def test_each_task_freezes_what_its_objective_cannot_reach(mode, overrides, frozen_parts):
    model = tiny_model(loss={"mode": mode}, **overrides)
    perturb_zero_init(model)
    _grads_after_backward(model, tiny_batch(model))
    counts = model.parameter_counts()
    for part in frozen_parts:
        assert counts[part]["trainable"] == 0 < counts[part]["total"], part
    _assert_exactly_the_trainable_get_gradients(model)
    if overrides.get("llm", {}).get("kind") == "text_decoder":   # H is read before the output head
        head = {n for n, p in model.named_parameters() if "lm_head" in n or n == "llm.added.head"}
        assert head and all(not p.requires_grad for n, p in model.named_parameters() if n in head)
        assert counts["llm"]["trainable"] > 0
    if "hrs_encoder" in frozen_parts:   # frozen: its BatchNorm statistics stay the initial ones too
        model.train()
        assert not model.spatial_encoder.training


@pytest.mark.parametrize("mode", ["caption_only", "detection_only"])
@pytest.mark.parametrize("det", [n for n, s in DETECTORS.items() if s.box_text is not None])
def test_a_task_alone_needs_a_detector_head(mode, det):
    with pytest.raises(ValueError, match=rf"loss.mode {mode}: detector.type {det} writes its boxes as text"):
        tiny_model(loss={"mode": mode}, detector={"type": det})


def test_loss_mode_weights():
    from hilmd.model.loss import Criterion

    terms = ("loss_act", "loss_box")
    assert Criterion(2.0, "joint", 0.0, terms).weights() == {"loss_cap": 1.0, "loss_act": 2.0, "loss_box": 2.0}
    assert Criterion(2.0, "caption_only", 0.0, terms).weights() == {"loss_cap": 1.0, "loss_act": 0.0, "loss_box": 0.0}
    assert Criterion(2.0, "detection_only", 0.0, terms).weights() == {"loss_cap": 0.0, "loss_act": 2.0, "loss_box": 2.0}
    nan = torch.tensor(float("nan"))   # a task turned off stays out of the sum, even when NaN
    out = Criterion(2.0, "detection_only", 0.0, terms)({"loss_cap": nan, "loss_act": torch.tensor(1.0),
                                                        "loss_box": torch.tensor(0.5)})
    assert float(out["loss"]) == 3.0
    with pytest.raises(ValueError, match=re.escape("joint | caption_only | detection_only, got 'independent'")):
        Criterion(2.0, "independent")


def test_parameter_counts_follow_the_axes():
    base = tiny_model().parameter_counts()
    more_p = tiny_model(spatial={"num_p_adapters": 4}).parameter_counts()
    no_p = tiny_model(spatial={"num_p_adapters": 0}).parameter_counts()
    assert more_p["p_adapters"]["total"] == 2 * base["p_adapters"]["total"]
    assert "p_adapters" not in no_p and more_p["all"]["trainable"] > base["all"]["trainable"]
    ungated = tiny_model(spatial={"alpha_gate": False}).parameter_counts()
    assert ungated["p_adapters"]["total"] == base["p_adapters"]["total"] - 2          # one alpha per adapter
    lora = tiny_model(llm={"training": "lora"}).parameter_counts()
    assert lora["lora"]["total"] == lora["lora"]["trainable"] > 0
    assert lora["all"]["total"] - base["all"]["total"] == lora["lora"]["total"]         # LoRA adds only LoRA
    assert lora["all"]["trainable"] - base["all"]["trainable"] == lora["lora"]["total"]
    for part in base:
        if part != "all":
            assert lora[part] == base[part], part
    no_st = tiny_model(vision={"st_adapter": False}).parameter_counts()
    assert "st_adapters" not in no_st
    no_sps = tiny_model(spatial={"enabled": False}).parameter_counts()
    assert "hrs_encoder" not in no_sps and "p_adapters" not in no_sps
    one_scale = tiny_model(spatial={"num_scales": 1}).parameter_counts()
    assert one_scale["hrs_encoder"]["total"] < base["hrs_encoder"]["total"]
    qformer = tiny_model(projection={"type": "qformer"}).parameter_counts()
    assert qformer["projection"]["total"] > base["projection"]["total"]
    llm_text = tiny_model(detector={"type": "llm_numeric"}).parameter_counts()
    assert "detector" not in llm_text
    vocab = tiny_model(detector={"type": "llm_vocab"}).parameter_counts()
    assert vocab["added_tokens"]["trainable"] == vocab["added_tokens"]["total"] > base["added_tokens"]["total"]


def test_optimizer_two_learning_rates():
    model = tiny_model(optim={"lr_mllm": 1e-4, "lr_spatial": 4e-4, "max_steps": 100, "warmup_steps": 10})
    cfg = model.configure_optimizers()
    opt, sched = cfg["optimizer"], cfg["lr_scheduler"]["scheduler"]
    lrs = {g["name"]: g["lr"] for g in opt.param_groups}
    assert lrs["mllm"] == pytest.approx(1e-5) and lrs["spatial"] == pytest.approx(4e-5)   # warmup 1/10
    for _ in range(10):
        opt.step()
        sched.step()
    lrs = {g["name"]: g["lr"] for g in opt.param_groups}
    assert lrs["mllm"] == pytest.approx(1e-4) and lrs["spatial"] == pytest.approx(4e-4)
    names = {g["name"] for g in opt.param_groups}
    assert {"mllm", "spatial", "mllm_no_decay", "spatial_no_decay"} == names


@pytest.mark.parametrize("overrides", [
    {"projection": {"type": "qformer", "instruction_aware": True, "config": {
        "hidden_size": 16, "num_hidden_layers": 1, "num_attention_heads": 2, "intermediate_size": 32,
        "use_qformer_text_input": True}}, "spatial": {"enabled": False}, "vision": {"st_adapter": False}},
    {"spatial": {"encoder": "none"}},
    {"detector": {"token": "prompt_end", "box_loss": "weighted"}},
    {"detector": {"token": "answer_mean", "reference": True}, "loss": {"giou_weight": 1.0}},
])
def test_variants_train_and_generate(overrides):
    model = tiny_model(optim={"max_steps": 10}, **overrides)
    batch = tiny_batch(model, num_hr=2)
    opt, losses = _step(model, batch)
    assert torch.isfinite(losses["loss"])
    model.eval()
    preds = model.generate(batch)
    assert [p["id"] for p in preds] == batch["id"]
    for p in preds:
        assert len(p["boxes"]) == 4 and isinstance(p["caption"], str)
    assert preds[0]["boxes"] != preds[1]["boxes"]  # each clip its own box (generate clamps them to [0, 1])


def test_answer_mean_query_is_the_same_in_training_and_after_generation():
    """detector.token: answer_mean -- H is the mean over the answer's tokens, read the same way from the
    teacher-forced pass and from the pass after generation (here: 'generating' the reference answer)."""
    from hilmd.model.hilmd import _masked_mean

    model = tiny_model(detector={"token": "answer_mean"}).eval()
    full = tiny_batch(model)
    batch = {k: (v[:1] if hasattr(v, "shape") else v[:1]) for k, v in full.items()}
    with torch.no_grad():
        z_v, _ = model.encode_visual(batch)
        ids, labels = batch["input_ids"], batch["labels"]
        keep = batch["attention_mask"][0].bool()
        ids, labels = ids[:, keep], labels[:, keep]
        hidden = model.llm(model.embed_with_visual(ids, z_v), torch.ones_like(ids)).hidden_states[-1]
        h_train = _masked_mean(hidden, labels != -100)
        gkeep = batch["gen_attention_mask"][0].bool()
        prompt = batch["gen_input_ids"][:, gkeep]
        answer = ids[labels != -100][None]
        assert torch.equal(torch.cat([prompt, answer], 1), ids)       # prompt + answer = the training input
        emb = model.embed_with_visual(prompt, z_v)
        h_gen = model._hidden_after_generation(emb, torch.ones_like(prompt), answer, [answer.shape[1]])
    assert torch.allclose(h_train, h_gen, atol=1e-5)
    assert not torch.allclose(h_train, hidden[:, -1], atol=1e-3)       # and it is not the eos state
