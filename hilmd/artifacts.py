"""Stage 0: the tiny pretrained substitutes of the tiny scale, made offline and deterministically.

The paper keeps a pre-aligned CLIP-ViT and a pre-trained LLM frozen and trains small adapters. A
random frozen ViT and a random frozen LLM would make that setting meaningless, so the tiny scale
starts, like the real pipeline, from pretrained parts -- which this module trains on the synthetic
driving world (never on the benchmark's own clips: stage 0 renders its own, from another seed):

* ``tokenizer/`` -- a byte-level BPE (the tokenizers library) saved as a ``PreTrainedTokenizerFast``;
* ``clip/`` (and its vision tower alone, ``clip_vision/``) -- a tiny CLIP (transformers ``CLIPModel``) trained contrastively on synthetic frames
  against descriptions of their objects (kind, colour, where, how near): the stand-in for CLIP's
  image-text pre-alignment;
* ``llm/`` -- a tiny Llama (transformers ``LlamaForCausalLM``) trained as a language model on the
  ROLISP caption language in the MiniGPT-4 conversation template (the stand-in for Vicuna knowing
  English), with the numeric-box and trajectory answer forms;
* ``projection/`` -- the linear layer from the frozen CLIP tower's pooled tokens into the LLM's
  input space, trained together with the LLM (the stand-in for MiniGPT-4's aligned projection, which
  the paper starts from): every other LM step puts the projected visual tokens of the clip's
  keyframe, instead of the scene's text, in the image slot. Without it the fine-tuning has to learn
  the visual grounding from nothing within its few hundred steps, and does not (tiny-v2: the
  captions named the risk object right for 12 % of the test clips, barely above the priors);
* ``llava15/`` -- the three above assembled into LLaVA-1.5's own Hugging Face format
  (``LlavaForConditionalGeneration``, tokenizer with ``<image>``, ``LlavaProcessor``), its 2-layer
  projector set to compute the aligned linear map exactly (``llava_projector``); derived, not trained;
* ``resnet50/``, ``vit_b/`` -- tiny ResNet-50-shaped and ViT-B-shaped backbones pretrained to
  classify object crops (the stand-in for ImageNet pretraining in Table HRES's "Pretrain" rows).

Everything is saved with ``save_pretrained`` and loaded by the model with ``from_pretrained`` --
the same code path as real checkpoints. The folder name carries the recipe version
(``artifacts/tiny-v3``); a ``stage0.json`` in it records the recipe, seeds, times and losses, and a
finished folder is reused (cached) unless ``--force``.

``python -m hilmd.artifacts [--out artifacts] [--force] [--set KEY=VALUE ...]`` (``make artifacts``;
``--set`` builds a variant of the recipe into its own folder).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import shutil
import sys
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from hilmd.env import project_root, setup_environment

RECIPE_VERSION = "tiny-v3"


ANSWER_FORMS = ("caption", "caption + box", "trajectory")   # the order of each clip's conversations in ``corpus``
LLM_LOSSES = ("all", "answer")   # which tokens of a text conversation the stage-0 LM is trained on


@dataclass
class Stage0Recipe:
    version: str = RECIPE_VERSION
    seed: int = 7770  # stage 0's own synthetic world (the benchmark uses other seeds)
    clips: int = 1200
    width: int = 256  # render size (the tiny video is the half-resolution clip resized to 64^2)
    height: int = 160
    frames: int = 6
    image_size: int = 64  # CLIP input (tiny video_size)
    crop_size: int = 64  # HRS backbone pretraining crops
    vocab_size: int = 1200
    llm: dict = field(default_factory=lambda: dict(
        hidden_size=256, intermediate_size=688, num_hidden_layers=4, num_attention_heads=4,
        num_key_value_heads=4, max_position_embeddings=512, rms_norm_eps=1e-5, tie_word_embeddings=True))
    llm_steps: int = 500             # every other step reads the projected visual tokens (``projection/``)
    # Which tokens the LM's loss covers on its text steps (``all``: every token, as tiny-v3 trains;
    # ``answer``: the answer and its eos only, as MiniGPT-4's instruction tuning), and how often
    # each answer form is drawn (weights of caption, caption + box, trajectory; equal weights draw
    # uniformly, as tiny-v3 does). ``diagnostics/stage0_reading.py`` measures what they change:
    # with ``answer``, (4, 4, 1) and 600 steps the LM names the risk right from the scene's text
    # description for 65 % of held-out clips instead of 18 % (prior 16 %), from the visual tokens
    # 13 % instead of 11 %, and the fine-tuned captions do not change (docs/log.md).
    # ``python -m hilmd.artifacts --set llm_loss=answer --set 'llm_mix=[4,4,1]' --set llm_steps=600``.
    llm_loss: str = "all"            # all | answer
    llm_mix: tuple = (1, 1, 1)
    llm_batch: int = 16
    visual_tokens: int = 16          # pooled CLIP tokens per frame (the tiny scale's vision.pool_tokens)
    llm_lr: float = 2e-3
    clip_vision: dict = field(default_factory=lambda: dict(
        hidden_size=128, intermediate_size=512, num_hidden_layers=4, num_attention_heads=4,
        image_size=64, patch_size=8))
    clip_text: dict = field(default_factory=lambda: dict(
        hidden_size=128, intermediate_size=512, num_hidden_layers=2, num_attention_heads=4,
        max_position_embeddings=32))
    clip_steps: int = 300
    clip_batch: int = 64
    clip_lr: float = 1e-3
    backbone_steps: int = 150
    backbone_batch: int = 64
    backbone_lr: float = 2e-3
    resnet50: dict = field(default_factory=lambda: dict(
        embedding_size=16, hidden_sizes=[32, 64, 128, 256], depths=[3, 4, 6, 3], layer_type="bottleneck"))
    vit_b: dict = field(default_factory=lambda: dict(
        hidden_size=128, num_hidden_layers=4, num_attention_heads=4, intermediate_size=512,
        image_size=64, patch_size=16))

    def __post_init__(self):
        """A bad setting fails when the recipe is made, before any rendering or training."""
        if self.llm_loss not in LLM_LOSSES:
            raise ValueError(f"llm_loss must be one of {LLM_LOSSES}, got {self.llm_loss!r}")
        self.llm_mix = tuple(self.llm_mix)
        if len(self.llm_mix) != len(ANSWER_FORMS) or min(self.llm_mix) < 0 or not sum(self.llm_mix):
            raise ValueError(f"llm_mix needs {len(ANSWER_FORMS)} non-negative weights, not all 0 "
                             f"({', '.join(ANSWER_FORMS)}), got {self.llm_mix!r}")


def artifacts_dir(root: str | os.PathLike | None = None) -> Path:
    base = Path(root) if root else project_root() / "artifacts"
    return base / RECIPE_VERSION


# ------------------------------------------------------------------------------------------
# the stage-0 world: captions, object descriptions, frames and crops from the generator
# ------------------------------------------------------------------------------------------
def _where(box, width: int, height: int) -> str:
    cx = 0.5 * (box[0] + box[2]) / width
    h = (box[3] - box[1]) / height
    side = "on the left" if cx < 0.38 else "on the right" if cx > 0.62 else "in the middle"
    dist = "near" if h > 0.3 else "far away" if h < 0.08 else "ahead"
    return f"{side} {dist}"


def _describe(agent: dict, box, width: int, height: int) -> str:
    kind = agent["subtype"] if agent["kind"] == "car" else agent["kind"]
    colour = "" if agent["kind"] in ("cone", "traffic light") else agent["color"] + " "
    return f"{colour}{kind} {_where(box, width, height)}".lower()


def render_world(recipe: Stage0Recipe, progress: bool = True):
    """Frames (64², RGB uint8), per-frame object descriptions, object crops + classes, texts."""
    import cv2
    from tqdm import tqdm

    from hilmd.data.drama import DEFAULT_INTENTIONS, DEFAULT_SUGGESTIONS, clean_risk_sentence
    from hilmd.data.synthetic import GenConfig, make_clip

    cfg = GenConfig(clips=recipe.clips, seed=recipe.seed, width=recipe.width, height=recipe.height,
                    frames=recipe.frames, invalid_fraction=0.0)
    images, descriptions, crops, crop_labels, answers, trajectories, scenes = [], [], [], [], [], [], []
    kinds = ["car", "van", "truck", "bus", "pedestrian", "cyclist", "cone", "traffic light"]
    s = recipe.image_size
    for i in tqdm(range(recipe.clips), desc="stage 0: rendering", disable=not progress, mininterval=2):
        frames, rec, line, _ = make_clip(cfg, i)
        intention = DEFAULT_INTENTIONS[" ".join(rec["Intention of Ego-vehicle"].lower().split())]
        suggestion = DEFAULT_SUGGESTIONS[" ".join(rec["Suggestions (to the ego car)"].lower().split())]
        answers.append(f"{clean_risk_sentence(rec['Caption'])}. The ego car {intention}. Please {suggestion}.")
        box = line["risk_box"]
        answers[-1] = (answers[-1], [box[0] / cfg.width, box[1] / cfg.height, box[2] / cfg.width,
                                     box[3] / cfg.height])
        trajectories.append(line["ego"]["future"])
        scene = []
        for a in line["agents"]:
            b = a["boxes"][-1]
            if b is not None and (b[2] - b[0]) * (b[3] - b[1]) >= 4.0:
                scene.append(f"{_describe(a, b, cfg.width, cfg.height)} {a['motion'].replace('_', ' ')}")
        rng_desc = np.random.default_rng([recipe.seed, i, 1])
        scenes.append("; ".join(scene[j] for j in rng_desc.permutation(len(scene))) if scene else "empty road")
        for k in (0, len(frames) // 2, len(frames) - 1):
            rgb = cv2.cvtColor(frames[k], cv2.COLOR_BGR2RGB)
            images.append(cv2.resize(rgb, (s, s), interpolation=cv2.INTER_AREA))
            descs = []
            for a in line["agents"]:
                b = a["boxes"][k]
                if b is None or (b[2] - b[0]) * (b[3] - b[1]) < 4.0:
                    continue
                descs.append(_describe(a, b, cfg.width, cfg.height))
                if k == len(frames) - 1 and a["kind"] in kinds:
                    x1, y1 = max(int(b[0]), 0), max(int(b[1]), 0)
                    x2, y2 = min(int(math.ceil(b[2])), cfg.width), min(int(math.ceil(b[3])), cfg.height)
                    if x2 - x1 >= 3 and y2 - y1 >= 3:
                        crop = rgb[y1:y2, x1:x2]
                        crops.append(cv2.resize(crop, (recipe.crop_size, recipe.crop_size),
                                                interpolation=cv2.INTER_LINEAR))
                        crop_labels.append(kinds.index(a["kind"]))
            descriptions.append(descs or ["an empty road"])
    return {
        "images": np.stack(images), "descriptions": descriptions, "crops": np.stack(crops),
        "crop_labels": np.array(crop_labels), "answers": answers, "trajectories": trajectories, "scenes": scenes,
        "num_classes": len(kinds),
    }


def corpus(world: dict) -> list[tuple[str, str, str]]:
    """The LM's training conversations: (image-slot text, prompt, answer).

    The image slot -- where the model later puts its visual tokens -- holds a text description of
    the scene's objects and how they move, so the LM learns to read the slot to answer (the
    stand-in for a pre-aligned MLLM that grounds its answers in what it is shown). Conversations
    are tokenized exactly as :class:`hilmd.text.TextProcessor` tokenizes them (see ``encode``).
    """
    from hilmd.text import DEFAULT_PROMPT, BoxText

    box_text = BoxText()
    traj_q = "What are the future trajectories of the ego-car?"
    out = []
    for (answer, box), traj, scene in zip(world["answers"], world["trajectories"], world["scenes"], strict=True):
        out.append((scene, DEFAULT_PROMPT, answer))
        out.append((scene, DEFAULT_PROMPT, box_text.append(answer, box)))
        out.append((scene, traj_q, ", ".join(f"({x:.2f}, {y:.2f})" for x, y in traj)))
    return out


def encode(tokenizer, slot: str, prompt: str, answer: str, with_start: bool = False):
    """Token ids of one conversation, split where the TextProcessor splits it: the template's text
    before the visual placeholders, the slot, the text after them, then the answer and eos --
    so that the frozen LM later sees the token boundaries it was trained on. ``with_start``: also
    the index of the answer's first token."""
    from hilmd.text import DEFAULT_TEMPLATE

    before, after = DEFAULT_TEMPLATE.split("{image}")
    ids = list(tokenizer(before)["input_ids"])
    ids += tokenizer(" " + slot + " ", add_special_tokens=False)["input_ids"]
    ids += tokenizer(after.format(prompt=prompt), add_special_tokens=False)["input_ids"]
    start = len(ids)
    ids += tokenizer(answer, add_special_tokens=False)["input_ids"] + [tokenizer.eos_token_id]
    return (ids, start) if with_start else ids


# ------------------------------------------------------------------------------------------
# (a) tokenizer, (b) LLM, (c) CLIP, (d) backbones
# ------------------------------------------------------------------------------------------
def text_labels(ids: list[int], answer_start: int, loss: str = "answer") -> list[int]:
    """The LM's targets of one text conversation: every token (``all``), or the answer's tokens and
    its eos only (``answer``; the template, the slot and the prompt are IGNORE_INDEX)."""
    from hilmd.text import IGNORE_INDEX

    if loss not in LLM_LOSSES:
        raise ValueError(f"llm_loss must be one of {LLM_LOSSES}, got {loss!r}")
    if loss == "all":
        return list(ids)
    return [IGNORE_INDEX] * answer_start + list(ids[answer_start:])


def train_tokenizer(texts: list[str], extra_texts: list[str], vocab_size: int, out: Path):
    from tokenizers import Tokenizer, decoders, models, pre_tokenizers, processors, trainers
    from transformers import PreTrainedTokenizerFast

    specials = ["<unk>", "<pad>", "<s>", "</s>"]
    tok = Tokenizer(models.BPE(unk_token="<unk>"))
    tok.pre_tokenizer = pre_tokenizers.ByteLevel(add_prefix_space=False)
    tok.decoder = decoders.ByteLevel()
    trainer = trainers.BpeTrainer(vocab_size=vocab_size, special_tokens=specials, show_progress=False,
                                  initial_alphabet=pre_tokenizers.ByteLevel.alphabet())
    tok.train_from_iterator(texts + extra_texts, trainer)
    bos = tok.token_to_id("<s>")
    tok.post_processor = processors.TemplateProcessing(single="<s> $A", pair="<s> $A <s> $B",
                                                       special_tokens=[("<s>", bos)])
    fast = PreTrainedTokenizerFast(tokenizer_object=tok, unk_token="<unk>", pad_token="<pad>",
                                   bos_token="<s>", eos_token="</s>")
    fast.save_pretrained(out)
    return fast


def _seed(seed: int):
    import torch

    torch.manual_seed(seed)
    return torch.Generator().manual_seed(seed)


def _cosine(step: int, total: int, warmup: int = 20) -> float:
    if step < warmup:
        return (step + 1) / warmup
    return 0.5 * (1 + math.cos(math.pi * (step - warmup) / max(1, total - warmup)))


def keyframe_features(world: dict, clip_vision: Path, recipe: Stage0Recipe):
    """The frozen CLIP tower's pooled tokens of each clip's keyframe, exactly as the model computes
    them (``TemporalStream`` without adapters): N_clips x visual_tokens x C."""
    import torch

    from hilmd.model.vision import TemporalStream, build_vit

    stream = TemporalStream(build_vit("clip", pretrained=str(clip_vision)), "clip", num_frames=1, st_adapter=False,
                            pool_tokens=recipe.visual_tokens).eval()
    keyframes = torch.from_numpy(world["images"][2::3]).permute(0, 3, 1, 2).contiguous()   # the last of 3 per clip
    feats = []
    with torch.no_grad():
        for i in range(0, len(keyframes), 128):
            feats.append(stream(keyframes[i:i + 128, None].float() / 255.0))
    return torch.cat(feats)


def train_llm(conversations: list[tuple[str, str, str]], tokenizer, recipe: Stage0Recipe, out: Path, log,
              visual=None, projection_out: Path | None = None) -> dict:
    """The LM on the conversations; with ``visual`` (N_clips x T x C keyframe tokens, conversation j
    belongs to clip j // 3) every odd step instead puts the projected visual tokens in the image
    slot, as the fine-tuned model will (TextProcessor placeholders), and trains the projection too."""
    import copy

    import torch
    from transformers import LlamaConfig, LlamaForCausalLM

    from hilmd.text import IGNORE_INDEX, TextProcessor

    g = _seed(recipe.seed + 1)
    cfg = LlamaConfig(vocab_size=len(tokenizer), bos_token_id=tokenizer.bos_token_id,
                      eos_token_id=tokenizer.eos_token_id, pad_token_id=tokenizer.pad_token_id, **recipe.llm)
    model = LlamaForCausalLM(cfg)
    enc, starts = zip(*(encode(tokenizer, *c, with_start=True) for c in conversations), strict=True)
    forms = len(ANSWER_FORMS)        # conversation j has answer form j % forms (see ``corpus``)
    weights = None if len(set(recipe.llm_mix)) == 1 else torch.tensor(
        [float(recipe.llm_mix[j % forms]) for j in range(len(conversations))])
    params = list(model.parameters())
    proj = tp = None
    if visual is not None:
        per_clip = len(conversations) // len(visual)
        assert per_clip * len(visual) == len(conversations), (len(conversations), len(visual))
        proj = torch.nn.Linear(visual.shape[-1], cfg.hidden_size)
        params += list(proj.parameters())
        tp = TextProcessor(copy.deepcopy(tokenizer), num_visual_tokens=visual.shape[1])   # adds <image> to the copy
        vis_enc = [tp.encode(answer, None, prompt) for _, prompt, answer in conversations]
    opt = torch.optim.AdamW(params, lr=recipe.llm_lr, weight_decay=0.01, betas=(0.9, 0.98))
    sched = torch.optim.lr_scheduler.LambdaLR(opt, lambda s: _cosine(s, recipe.llm_steps))
    model.train()
    losses = {"text": [], "visual": []}
    for step in range(recipe.llm_steps):
        idx = (torch.randint(len(enc), (recipe.llm_batch,), generator=g) if weights is None else
               torch.multinomial(weights, recipe.llm_batch, replacement=True, generator=g)).tolist()
        kind = "visual" if proj is not None and step % 2 == 1 else "text"
        rows = [enc[i] for i in idx] if kind == "text" else [vis_enc[i].input_ids for i in idx]
        t = max(len(r) for r in rows)
        ids = torch.full((len(idx), t), tokenizer.pad_token_id)
        labels = torch.full((len(idx), t), IGNORE_INDEX)
        mask = torch.zeros_like(ids)
        for r, (i, row) in enumerate(zip(idx, rows)):
            ids[r, : len(row)] = torch.tensor(row)
            lab = vis_enc[i].labels if kind == "visual" else text_labels(row, starts[i], recipe.llm_loss)
            labels[r, : len(row)] = torch.tensor(lab)
            mask[r, : len(row)] = 1
        if kind == "text":
            loss = model(input_ids=ids, attention_mask=mask, labels=labels).loss
        else:
            slots = ids == tp.image_token_id
            emb = model.get_input_embeddings()(ids.masked_fill(slots, tokenizer.pad_token_id))
            z = proj(visual[torch.tensor(idx) // per_clip])                      # B x T x D
            emb = emb.masked_scatter(slots[..., None], z.to(emb.dtype))
            loss = model(inputs_embeds=emb, attention_mask=mask, labels=labels).loss
        opt.zero_grad(set_to_none=True)
        loss.backward()
        torch.nn.utils.clip_grad_norm_(params, 1.0)
        opt.step()
        sched.step()
        losses[kind].append(float(loss.detach()))
        if step % 100 == 0 or step == recipe.llm_steps - 1:
            vis = f"  visual-slot loss {np.mean(losses['visual'][-20:]):.3f}" if losses["visual"] else ""
            log(f"  llm step {step:4d}  loss {np.mean(losses['text'][-20:]):.3f}{vis}")
    model.eval()
    model.save_pretrained(out)
    tokenizer.save_pretrained(out)
    result = {"final_loss": float(np.mean(losses["text"][-50:])), "params": sum(p.numel() for p in model.parameters())}
    if proj is not None:
        save_linear_projection(proj, projection_out or out.with_name("projection"))
        result["final_visual_loss"] = float(np.mean(losses["visual"][-50:]))
    return result


def save_linear_projection(proj, out: Path) -> None:
    """A linear projection as ``model.safetensors`` (keys ``weight``, ``bias``) + ``config.json``."""
    from safetensors.torch import save_file

    out.mkdir(parents=True, exist_ok=True)
    save_file({"weight": proj.weight.detach().contiguous(), "bias": proj.bias.detach().contiguous()},
              str(out / "model.safetensors"))
    (out / "config.json").write_text(json.dumps(
        {"type": "linear", "in_features": proj.in_features, "out_features": proj.out_features}, indent=2) + "\n")


def llava_projector(weight, bias, projector) -> None:
    """Set LLaVA's ``multi_modal_projector`` (Linear C -> D, GELU, Linear D -> D) to compute the aligned
    linear map ``y = W x + b`` (``weight`` D x C) exactly, up to float round-off: GELU(z) - GELU(-z) = z,
    so linear_1 = [I; -I; 0] (zero bias) and linear_2 = [W, -W, 0] with bias b. Needs 2 C <= D."""
    import torch

    d, c = weight.shape
    l1, l2 = projector.linear_1, projector.linear_2
    if (l1.in_features, l1.out_features, l2.out_features) != (c, d, d) or 2 * c > d:
        raise ValueError(f"llava_projector: a {c} -> {d} map needs a {c} -> {d} -> {d} projector with 2 x {c} <= {d}, "
                         f"got {l1.in_features} -> {l1.out_features} -> {l2.out_features}")
    eye = torch.eye(c)
    with torch.no_grad():
        l1.weight.zero_()
        l1.weight[:c] = eye
        l1.weight[c:2 * c] = -eye
        l1.bias.zero_()
        l2.weight.zero_()
        l2.weight[:, :c] = weight
        l2.weight[:, c:2 * c] = -weight
        l2.bias.copy_(bias)


def build_llava15(root: Path) -> Path:
    """``<root>/llava15``: stage 0's CLIP tower, Llama (+ tokenizer) and aligned linear map assembled into
    a LLaVA-1.5-shaped release in its own Hugging Face format (``LlavaForConditionalGeneration``,
    ``save_pretrained``; the model loads it with ``from_pretrained`` as at the paper scale). No training:
    a derived part, built from the others (deterministic). The release's recipe: the tower read at
    block -2 without CLS (stage 0 aligned its map on the last block's normalised, pooled tokens, so the
    map is a head start, not an alignment of these features); ``<image>`` added as the last row of
    the Llama's vocabulary (mean-initialised, never read: visual tokens replace it)."""
    import torch
    from safetensors.torch import load_file
    from transformers import (
        AutoTokenizer,
        CLIPImageProcessor,
        CLIPVisionModel,
        LlamaForCausalLM,
        LlavaConfig,
        LlavaForConditionalGeneration,
        LlavaProcessor,
    )

    from hilmd.model.vision import CLIP_MEAN, CLIP_STD

    out = root / "llava15"
    # one seed before anything draws (the <image> row that resize_token_embeddings adds, LLaVA's init):
    # the release is the same bytes whatever stage 0 trained before it in this process
    torch.manual_seed(0)
    tower = CLIPVisionModel.from_pretrained(root / "clip_vision")
    llama = LlamaForCausalLM.from_pretrained(root / "llm")
    tokenizer = AutoTokenizer.from_pretrained(root / "llm")
    if "<image>" not in tokenizer.get_vocab():
        tokenizer.add_special_tokens({"additional_special_tokens": ["<image>"]}, replace_extra_special_tokens=False)
    image_id = tokenizer.convert_tokens_to_ids("<image>")
    if llama.get_input_embeddings().num_embeddings <= image_id:
        llama.resize_token_embeddings(image_id + 1)
    proj = load_file(str(root / "projection" / "model.safetensors"))
    # the parts' configs without where they were read from (a folder's path is no part of the release)
    vcfg = {k: v for k, v in tower.config.to_dict().items() if k != "_name_or_path"}
    tcfg = {k: v for k, v in llama.config.to_dict().items() if k != "_name_or_path"}
    cfg = LlavaConfig(text_config=tcfg, vision_config=vcfg, image_token_index=image_id,
                      vision_feature_layer=-2, vision_feature_select_strategy="default", projector_hidden_act="gelu",
                      tie_word_embeddings=bool(llama.config.tie_word_embeddings))
    model = LlavaForConditionalGeneration(cfg)
    model.model.vision_tower.load_state_dict(tower.state_dict())
    model.model.language_model.load_state_dict(llama.model.state_dict())
    model.lm_head.load_state_dict(llama.lm_head.state_dict())
    d, c = proj["weight"].shape
    if 2 * c <= d:
        llava_projector(proj["weight"], proj["bias"], model.model.multi_modal_projector)
        init = "the aligned linear map, exactly (llava_projector)"
    else:   # too narrow an LLM for the exact form (a test recipe): LLaVA's own random init, stated
        init = f"random (LLaVA's init): 2 x {c} > {d}, no exact form of the {c} -> {d} map"
    tmp = out.with_name(out.name + ".partial")
    shutil.rmtree(tmp, ignore_errors=True)
    model.save_pretrained(tmp)
    size = int(vcfg["image_size"])
    images = CLIPImageProcessor(size={"shortest_edge": size}, crop_size={"height": size, "width": size},
                                image_mean=list(CLIP_MEAN), image_std=list(CLIP_STD))
    LlavaProcessor(image_processor=images, tokenizer=tokenizer, patch_size=int(vcfg["patch_size"]),
                   vision_feature_select_strategy="default", num_additional_image_tokens=1).save_pretrained(tmp)
    (tmp / "hilmd_stage0.json").write_text(json.dumps(
        {"from": ["clip_vision", "llm", "projection"], "multi_modal_projector": init,
         "image_token_index": image_id, "vision_feature_layer": -2}, indent=2) + "\n")
    shutil.rmtree(out, ignore_errors=True)
    tmp.rename(out)
    return out


def train_clip(world: dict, tokenizer, recipe: Stage0Recipe, out: Path, log) -> dict:
    import torch
    import torch.nn.functional as F
    from transformers import CLIPConfig, CLIPModel

    g = _seed(recipe.seed + 2)
    text_cfg = dict(recipe.clip_text, vocab_size=len(tokenizer), eos_token_id=tokenizer.eos_token_id,
                    bos_token_id=tokenizer.bos_token_id, pad_token_id=tokenizer.pad_token_id)
    cfg = CLIPConfig(text_config=text_cfg, vision_config=dict(recipe.clip_vision), projection_dim=128)
    model = CLIPModel(cfg)
    images = torch.from_numpy(world["images"]).permute(0, 3, 1, 2).contiguous()  # N×3×64×64 uint8
    mean = torch.tensor([0.48145466, 0.4578275, 0.40821073]).view(1, 3, 1, 1)
    std = torch.tensor([0.26862954, 0.26130258, 0.27577711]).view(1, 3, 1, 1)
    descs = world["descriptions"]
    maxlen = recipe.clip_text["max_position_embeddings"]
    opt = torch.optim.AdamW(model.parameters(), lr=recipe.clip_lr, weight_decay=0.1, betas=(0.9, 0.98))
    sched = torch.optim.lr_scheduler.LambdaLR(opt, lambda s: _cosine(s, recipe.clip_steps))
    rng = np.random.default_rng(recipe.seed + 2)
    model.train()
    losses, accs = [], []
    for step in range(recipe.clip_steps):
        idx = torch.randint(len(images), (recipe.clip_batch,), generator=g)
        x = (images[idx].float() / 255.0 - mean) / std
        texts = []
        for i in idx.tolist():
            d = descs[i]
            pick = rng.choice(len(d), size=min(len(d), 2), replace=False)
            texts.append(" and ".join(d[j] for j in sorted(pick)))
        enc = [tokenizer(t)["input_ids"][: maxlen - 1] + [tokenizer.eos_token_id] for t in texts]
        t = max(len(e) for e in enc)
        ids = torch.full((len(enc), t), tokenizer.pad_token_id)
        mask = torch.zeros((len(enc), t), dtype=torch.long)
        for r, e in enumerate(enc):
            ids[r, : len(e)] = torch.tensor(e)
            mask[r, : len(e)] = 1
        outputs = model(input_ids=ids, attention_mask=mask, pixel_values=x)
        logits = outputs.logits_per_image
        # captions that are identical strings are positives of each other, not negatives
        same = torch.tensor([[a == b for b in texts] for a in texts], dtype=torch.float32)
        target = same / same.sum(dim=1, keepdim=True)
        loss = 0.5 * (F.cross_entropy(logits, target) + F.cross_entropy(logits.t(), target.t()))
        opt.zero_grad(set_to_none=True)
        loss.backward()
        torch.nn.utils.clip_grad_norm_(model.parameters(), 1.0)
        opt.step()
        sched.step()
        losses.append(float(loss.detach()))
        accs.append(float((same[torch.arange(len(texts)), logits.argmax(dim=1)] > 0).float().mean()))
        if step % 100 == 0 or step == recipe.clip_steps - 1:
            log(f"  clip step {step:4d}  loss {np.mean(losses[-20:]):.3f}  i->t acc {np.mean(accs[-20:]):.2f}")
    model.eval()
    model.save_pretrained(out)
    tokenizer.save_pretrained(out)
    # The vision tower alone, which the model loads with CLIPVisionModel.from_pretrained.
    model.vision_model.save_pretrained(out.with_name("clip_vision"))  # a CLIPVisionModel
    return {"final_loss": float(np.mean(losses[-50:])), "image_to_text_acc": float(np.mean(accs[-50:])),
            "chance_acc": 1.0 / recipe.clip_batch, "params": sum(p.numel() for p in model.parameters())}


def train_backbone(kind: str, world: dict, recipe: Stage0Recipe, out: Path, log) -> dict:
    """Classification pretraining of a tiny HF backbone on object crops (ImageNet's stand-in)."""
    import torch
    import torch.nn.functional as F
    from transformers import ResNetConfig, ResNetModel, ViTConfig, ViTModel

    g = _seed(recipe.seed + (3 if kind == "resnet50" else 4))
    if kind == "resnet50":
        backbone = ResNetModel(ResNetConfig(**recipe.resnet50))
        width = recipe.resnet50["hidden_sizes"][-1]
    else:
        backbone = ViTModel(ViTConfig(**recipe.vit_b), add_pooling_layer=False)
        width = recipe.vit_b["hidden_size"]
    head = torch.nn.Linear(width, world["num_classes"])
    crops = torch.from_numpy(world["crops"]).permute(0, 3, 1, 2).contiguous()
    labels = torch.from_numpy(world["crop_labels"]).long()
    mean = torch.tensor([0.485, 0.456, 0.406]).view(1, 3, 1, 1)
    std = torch.tensor([0.229, 0.224, 0.225]).view(1, 3, 1, 1)
    params = list(backbone.parameters()) + list(head.parameters())
    opt = torch.optim.AdamW(params, lr=recipe.backbone_lr, weight_decay=0.05)
    sched = torch.optim.lr_scheduler.LambdaLR(opt, lambda s: _cosine(s, recipe.backbone_steps))
    backbone.train()
    losses, accs = [], []
    for step in range(recipe.backbone_steps):
        idx = torch.randint(len(crops), (recipe.backbone_batch,), generator=g)
        x = (crops[idx].float() / 255.0 - mean) / std
        if kind == "resnet50":
            feat = backbone(pixel_values=x).pooler_output.flatten(1)
        else:
            feat = backbone(pixel_values=x).last_hidden_state[:, 0]
        logits = head(feat)
        loss = F.cross_entropy(logits, labels[idx])
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        sched.step()
        losses.append(float(loss.detach()))
        accs.append(float((logits.argmax(1) == labels[idx]).float().mean()))
        if step % 100 == 0 or step == recipe.backbone_steps - 1:
            log(f"  {kind} step {step:4d}  loss {np.mean(losses[-20:]):.3f}  acc {np.mean(accs[-20:]):.2f}")
    backbone.eval()
    backbone.save_pretrained(out)
    counts = np.bincount(world["crop_labels"], minlength=world["num_classes"])
    return {"final_loss": float(np.mean(losses[-50:])), "train_acc": float(np.mean(accs[-50:])),
            "majority_acc": float(counts.max() / counts.sum()),
            "params": sum(p.numel() for p in backbone.parameters())}


# ------------------------------------------------------------------------------------------
BACKBONES = ("resnet50", "vit_b")   # Table HRES's pretrained backbones: built for the sweeps that name them


def backbones_needed(texts) -> tuple[str, ...]:
    """The optional stage-0 parts that ``texts`` (a sweep's command lines and config files) name by
    folder (``tiny-v3/resnet50``, ``tiny-v3/vit_b``); the core (tokenizer, CLIP, LLM + projection)
    is always built."""
    blob = "\n".join(texts)
    return tuple(b for b in BACKBONES if f"{RECIPE_VERSION}/{b}" in blob)


def built_backbones(out: Path) -> tuple[str, ...] | None:
    """The backbones a finished stage-0 folder holds (a record without the list: all), None when the
    folder is not finished."""
    try:
        rec = json.loads((Path(out) / "stage0.json").read_text())
    except (OSError, ValueError):
        return None
    return tuple(rec.get("backbones", BACKBONES))


def build(out: Path, recipe: Stage0Recipe | None = None, progress: bool = True,
          backbones: tuple[str, ...] = BACKBONES) -> dict:
    """Stage 0 into ``out`` (atomically, through ``<out>.partial``): the core and ``backbones``. A
    finished folder of the same recipe is completed instead: only the backbones it lacks are trained
    (each part starts from its own seed, so its files are the same bytes whether it is built with the
    others or later), the parts it has are kept as they are."""
    import torch

    recipe = recipe or Stage0Recipe()
    unknown = sorted(set(backbones) - set(BACKBONES))
    if unknown:
        raise ValueError(f"stage 0: unknown backbone(s) {unknown}; known: {list(BACKBONES)}")
    torch.set_num_threads(max(1, min(4, os.cpu_count() or 1)))
    tmp = out.with_name(out.name + ".partial")
    shutil.rmtree(tmp, ignore_errors=True)
    have = built_backbones(out)
    record: dict = {"recipe": asdict(recipe), "times_s": {}, "results": {}}
    same = json.loads(json.dumps(record["recipe"], default=str))   # as stage0.json holds it (tuples as lists)
    if have is not None and json.loads((out / "stage0.json").read_text())["recipe"] == same:
        shutil.copytree(out, tmp)   # complete the folder: the core and the backbones it has stay
        record = json.loads((tmp / "stage0.json").read_text())
        todo = [b for b in BACKBONES if b in backbones and b not in have]
        if not todo:
            shutil.rmtree(tmp)
            return record
        return _add_backbones(out, tmp, recipe, record, [*have, *todo], todo, progress)
    tmp.mkdir(parents=True)

    def log(msg: str) -> None:
        if progress:
            print(msg, flush=True)

    t0 = time.perf_counter()
    world = render_world(recipe, progress)
    record["times_s"]["render"] = time.perf_counter() - t0
    conversations = corpus(world)
    texts = [" ".join(c) for c in conversations]
    clip_texts = [" and ".join(d) for d in world["descriptions"]]

    t = time.perf_counter()
    tokenizer = train_tokenizer(texts, clip_texts, recipe.vocab_size, tmp / "tokenizer")
    record["times_s"]["tokenizer"] = time.perf_counter() - t
    record["results"]["tokenizer"] = {"vocab_size": len(tokenizer)}
    for name, fn in (("clip", lambda p: train_clip(world, tokenizer, recipe, p, log)),
                     ("llm", lambda p: train_llm(conversations, tokenizer, recipe, p, log,
                                                 keyframe_features(world, tmp / "clip_vision", recipe),
                                                 tmp / "projection")),
                     *((b, lambda p, b=b: train_backbone(b, world, recipe, p, log))
                       for b in BACKBONES if b in backbones)):
        t = time.perf_counter()
        log(f"stage 0: {name}")
        record["results"][name] = fn(tmp / name)
        record["times_s"][name] = time.perf_counter() - t
    build_llava15(tmp)   # derived from the parts above (no training)
    record["times_s"]["total"] = time.perf_counter() - t0
    from hilmd.runinfo import run_info

    record["backbones"] = [b for b in BACKBONES if b in backbones]
    record["run_info"] = run_info()
    return _finish(out, tmp, record, log)


def _finish(out: Path, tmp: Path, record: dict, log) -> dict:
    (tmp / "stage0.json").write_text(json.dumps(record, indent=2, default=str) + "\n")
    shutil.rmtree(out, ignore_errors=True)
    tmp.rename(out)  # atomic: a folder named for the recipe is always complete
    log(f"stage 0 done in {record['times_s']['total']:.0f} s -> {out}")
    return record


def _add_backbones(out: Path, tmp: Path, recipe: Stage0Recipe, record: dict, backbones: list[str],
                   todo: list[str], progress: bool) -> dict:
    """Train the backbones ``todo`` into the copy ``tmp`` of a finished folder and swap it in."""
    from hilmd.runinfo import run_info

    def log(msg: str) -> None:
        if progress:
            print(msg, flush=True)

    t0 = time.perf_counter()
    world = render_world(recipe, progress)
    for name in todo:
        t = time.perf_counter()
        log(f"stage 0: {name} (added to {out.name})")
        record["results"][name] = train_backbone(name, world, recipe, tmp / name, log)
        record["times_s"][name] = time.perf_counter() - t
    record["times_s"]["total"] = record["times_s"].get("total", 0.0) + time.perf_counter() - t0
    record["backbones"] = [b for b in BACKBONES if b in backbones]
    record.setdefault("added", []).append({"backbones": todo, "run_info": run_info()})
    return _finish(out, tmp, record, log)


def ensure_artifacts(scale: str = "tiny", root: str | os.PathLike | None = None, force: bool = False,
                     backbones: tuple[str, ...] = BACKBONES) -> Path | None:
    """Build the stage-0 artifacts when ``scale`` needs them and they are missing (cached): the core
    and ``backbones`` (all by default, ``make artifacts``; the sweep runner asks for those its sweep
    names, ``backbones_needed``); a finished folder lacking one of them is completed (``build``)."""
    if scale != "tiny":
        return None
    out = artifacts_dir(root)
    if force:
        shutil.rmtree(out, ignore_errors=True)
    have = built_backbones(out)
    if have is None or not set(backbones) <= set(have):
        build(out, backbones=backbones)
    elif not (out / "llava15" / "config.json").is_file():   # a folder built before the LLaVA part existed
        build_llava15(out)
    return out


def custom_recipe(settings: list[str]) -> tuple[Stage0Recipe, str]:
    """A recipe with ``KEY=VALUE`` changes (VALUE as JSON; a bare word is a string) and its folder
    name: the version plus a hash of the changes, so that it never shadows the standard recipe."""
    import hashlib

    changes = {}
    for item in settings:
        key, sep, value = item.partition("=")
        if not sep or key not in Stage0Recipe.__dataclass_fields__ or key == "version":
            raise ValueError(f"--set {item!r}: expected KEY=VALUE with KEY a recipe field "
                             f"({', '.join(f for f in Stage0Recipe.__dataclass_fields__ if f != 'version')})")
        try:
            changes[key] = json.loads(value)
        except ValueError:
            changes[key] = value
    digest = hashlib.sha1(json.dumps(changes, sort_keys=True, default=list).encode()).hexdigest()[:8]
    return Stage0Recipe(**changes), f"{RECIPE_VERSION}-{digest}"


def main(argv: list[str] | None = None) -> int:
    setup_environment()
    ap = argparse.ArgumentParser(prog="python -m hilmd.artifacts", description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", default=None, help="artifacts root (default: <project>/artifacts)")
    ap.add_argument("--force", action="store_true", help="rebuild even when cached")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                    help="a variant of the recipe (VALUE as JSON), built into <out>/<version>-<hash>; "
                         "point the tiny scale's llm / projection / vision paths at it to use it")
    args = ap.parse_args(argv)
    if args.set:
        recipe, name = custom_recipe(args.set)
        out = (Path(args.out) if args.out else project_root() / "artifacts") / name
        if args.force or not (out / "stage0.json").is_file():
            build(out, recipe)
        print(f"variant {name}: {out}")
    else:
        out = ensure_artifacts("tiny", args.out, args.force)
    print(json.dumps(json.loads((out / "stage0.json").read_text())["times_s"], indent=2))
    return 0


if __name__ == "__main__":
    from hilmd.machine import reexec_pinned

    reexec_pinned("tiny", "hilmd.artifacts")   # stage 0 belongs to the tiny scale: under its kernel pin
    sys.exit(main())
