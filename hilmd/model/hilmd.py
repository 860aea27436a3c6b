"""HiLM-D as a LightningModule: the paper's Section 3 assembled from the modules of this package.

Reading order (one training step, ``forward``):

1. HRS encoder (``hrs_encoder.py``): HR frame(s) B x K x 3 x H x W -> scales I_1..I_S, each
   B x N_i x D_s (K frames averaged); I = concat.
2. Temporal stream (``vision.py``): frozen CLIP-ViT over the L frames with ST-Adapters (Eq. 1) and
   P-Adapters (Eq. 2, attending to I) -> V^K, B x N x C.
3. Projection (``projection.py``): Z_v = project(V^K), B x N_v x D_t.
4. LLM (``llm.py``): the prompt holds N_v ``<image>`` placeholders (``hilmd.text``); Z_v is
   scattered into exactly those positions of the input embeddings (count checked), and the LLM
   reads [Z_v, Z_t, answer] with teacher forcing -> L_cap on the answer tokens.
5. Detector (``detector.py``, Eq. 4-5): H = the last-layer hidden state at one token queries I
   (or Z_v without an HRS encoder) -> per-scale boxes and scores -> L_act + L_box.
6. Loss (``loss.py``, Eq. 6): L = L_cap + lambda_det (L_act + L_box).

Which token is "the last token" H (``detector.token``): by default ``answer_end``, the answer's
final token (its eos). In training (teacher forcing) that is the eos of the reference answer; at
inference, after generation, the prompt + generated answer (up to and including its eos, or its
last token when ``max_new_tokens`` cut it) are run through the LLM once more and H is read at the
same place. H thus has read the whole multimodal context *and* the description that names the
risk object, in training and inference alike. ``prompt_end`` takes the last prompt token instead
(it does not depend on the answer, so training and inference see exactly the same H).
``answer_mean`` (not in the paper) averages the last-layer hidden states over the answer's tokens
(eos included): a small LM's state at its eos says little about the words before it, while the
mean keeps the words that name the risk object (kind, colour, place).

Trainable parameters are declared in ONE place, ``_param_group``; everything else is frozen,
gets ``requires_grad=False`` and stays in eval mode (``train``). Checkpoints hold the trainable
parameters (and the buffers of modules that own trainable parameters, e.g. BatchNorm statistics)
only; ``load_state_dict`` is strict on exactly those keys.
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Mapping
from dataclasses import asdict, fields, is_dataclass, replace
from typing import Literal, get_args, get_origin, get_type_hints

import lightning as L
import torch
from torch import nn

from hilmd.text import BoxText, TextProcessor, check_labels

from .detector import DETECTORS, detector_source
from .hrs_encoder import HRSEncoder, build_backbone
from .llm import LANGUAGE_MODELS
from .loss import Criterion
from .p_adapter import PAdapter, p_adapter_blocks
from .paths import local_path
from .projection import PROJECTIONS, ProjectionInputs
from .settings import (
    REGISTRY_FIELDS,
    DetectorSettings,
    EvaluationSettings,
    GenerationSettings,
    LLMSettings,
    LossSettings,
    OptimSettings,
    ProjectionSettings,
    PromptSettings,
    SpatialSettings,
    VisionSettings,
)
from .vision import TemporalStream, build_vit

__all__ = ["HiLMD", "local_path"]


def _as(cls, value):
    if value is None:
        return cls()
    if isinstance(value, cls):
        out = replace(value)          # a copy: HiLMD resolves some fields (max_new_tokens) in place
    elif is_dataclass(value):
        out = cls(**asdict(value))
    elif isinstance(value, Mapping):
        out = cls(**value)
    else:
        raise TypeError(f"expected {cls.__name__} or a dict, got {type(value).__name__}")
    # jsonargparse reads `--model.init_args.<group>.<key>=null` on the command line as the string
    # "None" (seen with 4.54); no setting of ours takes that string as a value, so it means null.
    for f in fields(out):
        if getattr(out, f.name) == "None":
            setattr(out, f.name, None)
    _check_choices(out)
    return out


def _check_choices(settings) -> None:
    """A setting typed ``Literal[...]`` holds one of its values (the CLI checks too; Python callers not)."""
    cls = type(settings).__name__
    group = cls.removesuffix("Settings").lower()
    for name, hint in get_type_hints(type(settings)).items():
        registry = REGISTRY_FIELDS.get((cls, name))
        if registry is not None:
            registry.get(getattr(settings, name))    # raises with the allowed names
        elif get_origin(hint) is Literal:
            value = getattr(settings, name)
            if value not in get_args(hint):
                raise ValueError(f"{group}.{name} must be one of {' | '.join(get_args(hint))}, got {value!r}")


def _masked_mean(x: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """Mean of x (B x T x D) over the positions where mask (B x T) is true."""
    m = mask.to(x.dtype)[..., None]
    return (x * m).sum(dim=1) / m.sum(dim=1).clamp(min=1)


class HiLMD(L.LightningModule):
    def __init__(
        self,
        vision: VisionSettings = VisionSettings(),  # noqa: B008 (dataclass defaults, never mutated)
        spatial: SpatialSettings = SpatialSettings(),  # noqa: B008
        projection: ProjectionSettings = ProjectionSettings(),  # noqa: B008
        llm: LLMSettings = LLMSettings(),  # noqa: B008
        detector: DetectorSettings = DetectorSettings(),  # noqa: B008
        loss: LossSettings = LossSettings(),  # noqa: B008
        optim: OptimSettings = OptimSettings(),  # noqa: B008
        generation: GenerationSettings = GenerationSettings(),  # noqa: B008
        prompt: PromptSettings = PromptSettings(),  # noqa: B008
        evaluation: EvaluationSettings = EvaluationSettings(),  # noqa: B008
    ):
        super().__init__()
        vision, spatial = _as(VisionSettings, vision), _as(SpatialSettings, spatial)
        projection, llm = _as(ProjectionSettings, projection), _as(LLMSettings, llm)
        detector, loss = _as(DetectorSettings, detector), _as(LossSettings, loss)
        optim, generation = _as(OptimSettings, optim), _as(GenerationSettings, generation)
        prompt, evaluation = _as(PromptSettings, prompt), _as(EvaluationSettings, evaluation)
        # The settings as plain dicts, with the class path, so that `hilmd.cli ... --ckpt_path` (which
        # re-parses a checkpoint's hyperparameters as the model's config) rebuilds this very model.
        self.save_hyperparameters({"_class_path": f"{type(self).__module__}.{type(self).__name__}", **{
            k: asdict(v) for k, v in dict(
                vision=vision, spatial=spatial, projection=projection, llm=llm, detector=detector, loss=loss,
                optim=optim, generation=generation, prompt=prompt, evaluation=evaluation).items()}})
        self.settings = dict(vision=vision, spatial=spatial, projection=projection, llm=llm, detector=detector,
                             loss=loss, optim=optim, generation=generation, prompt=prompt, evaluation=evaluation)
        self.detector_type = detector.type
        det_spec = DETECTORS.get(detector.type)

        # -- LLM and tokenizer (LANGUAGE_MODELS[llm.kind]) ------------------------------------------
        self.llm = LANGUAGE_MODELS.get(llm.kind)(llm)
        tokenizer, llm_dim = self.llm.tokenizer, self.llm.dim

        # -- spatial perception stream: HRS encoder (BACKBONES[spatial.encoder]) + P-Adapters ---------
        self.spatial_encoder: HRSEncoder | None = None
        p_adapters: dict[int, PAdapter] = {}
        vit = build_vit(vision.kind, vision.config, local_path(vision.pretrained))
        if spatial.enabled:
            backbone = build_backbone(spatial.encoder, spatial.config, local_path(spatial.pretrained))
            self.spatial_encoder = HRSEncoder(backbone, spatial.num_scales, spatial.dim)
            n_blocks = len(vit.encoder.layers)
            blocks = (list(spatial.p_adapter_blocks) if spatial.p_adapter_blocks is not None
                      else p_adapter_blocks(n_blocks, spatial.num_p_adapters))
            p_adapters = {b: PAdapter(vit.config.hidden_size, spatial.dim, spatial.num_heads, spatial.alpha_gate)
                          for b in blocks}

        # -- temporal reasoning stream: frozen ViT (VISION_TOWERS[vision.kind]) + ST- / P-Adapters ----
        self.vision = TemporalStream(vit, vision.kind, vision.num_frames, vision.st_adapter,
                                     vision.st_adapter_blocks, vision.st_adapter_dim, vision.st_kernel_t,
                                     p_adapters, vision.pool_tokens, vision.input_size,
                                     vision.gradient_checkpointing, vision.video)

        # -- projection (PROJECTIONS[projection.type]) ----------------------------------------------
        p = projection   # the paths a type does not read are not resolved (an unset $VAR there is no error)
        self.projection = PROJECTIONS.get(p.type)(ProjectionInputs(
            p, self.vision.dim, self.vision.num_frames, self.vision.tokens_per_frame, llm_dim,
            pretrained=local_path(p.pretrained),
            video_pretrained=local_path(p.video_pretrained) if p.type == "video_qformer" else None,
            proj_pretrained=local_path(p.proj_pretrained),
            instruct_pretrained=local_path(p.instruct_pretrained) if p.instruction_aware else None))
        self.num_visual_tokens = self.projection.num_tokens

        # -- text side: placeholders, answer mask, boxes as text ----------------------------------
        box_text = det_spec.box_text(detector) if det_spec.box_text is not None else None
        self.text_processor = TextProcessor(tokenizer, self.num_visual_tokens, prompt.text, prompt.template,
                                            box_text, prompt.max_answer_tokens)
        if generation.max_new_tokens is None:     # the caption's budget + the box sentence's, in this tokenizer
            generation.max_new_tokens = generation.max_caption_tokens + self.text_processor.box_tokens()
        self.llm.extend_vocab(len(tokenizer))
        if det_spec.trains_added_tokens and box_text is not None and box_text.extra_tokens():
            first_new = tokenizer.convert_tokens_to_ids(box_text.extra_tokens()[0])
            if first_new < self.llm.base_vocab:
                raise ValueError(f"{detector.type}: the added tokens fall inside the LLM's base embedding matrix "
                                 f"(id {first_new} < {self.llm.base_vocab}); their rows could not train alone")
        self.llm.apply_training_mode()

        # -- detector (DETECTORS[detector.type]) ---------------------------------------------------
        self.detector: nn.Module | None = None
        self.detector_source: str | None = None
        giou = loss.giou_weight > 0
        if det_spec.build is not None:
            dims = None
            if det_spec.uses_features:
                self.detector_source = detector_source(detector.source, self.spatial_encoder is not None)
                dims = [spatial.dim] * spatial.num_scales if self.detector_source == "hrs" else [llm_dim]
            self.detector = det_spec.build(detector, llm_dim, dims, giou)
        terms = self.detector.loss_terms if self.detector is not None else ()
        self.criterion = Criterion(loss.lambda_det, loss.mode, loss.giou_weight, terms)

        self._declare_trainable()
        self._eval_preds: list[dict] = []
        self._eval_anns: list[dict] = []

    # =========================================================================================
    # which parameters train: declared here and nowhere else
    # =========================================================================================
    def _param_group(self, name: str) -> str | None:
        """The optimizer group of a parameter ('mllm' | 'spatial'), or None when it is frozen."""
        if name.startswith("spatial_encoder.") or name.startswith("vision.p_adapters."):
            return "spatial"
        if name.startswith("detector."):
            return "spatial"
        if name.startswith("projection."):   # the projection says what of it trains (MiniGPT-4: not its Q-Former)
            return "mllm" if self.projection.trainable(name[len("projection."):]) else None
        if name.startswith("vision.st_adapters."):
            return "mllm"
        if name.startswith("vision.vit."):
            return None
        if name.startswith("llm."):
            mode = self.llm.training_mode
            if mode == "full":
                return "mllm"
            if name.startswith("llm.added."):
                return "mllm" if DETECTORS.get(self.detector_type).trains_added_tokens else None
            if mode == "lora" and "lora_" in name:
                return "mllm"
            return None
        raise KeyError(f"parameter {name!r} is not declared trainable or frozen")

    def _declare_trainable(self) -> None:
        for name, p in self.named_parameters():
            p.requires_grad_(self._param_group(name) is not None)

    def trainable_parameter_groups(self) -> dict[str, list[tuple[str, nn.Parameter]]]:
        groups: dict[str, list[tuple[str, nn.Parameter]]] = {"mllm": [], "spatial": []}
        for name, p in self.named_parameters():
            g = self._param_group(name)
            if g is not None:
                groups[g].append((name, p))
        return groups

    def _frozen_modules(self) -> list[nn.Module]:
        """Modules whose weights never train: kept in eval mode (no dropout, fixed statistics)."""
        mods: list[nn.Module] = [self.vision.vit, *self.projection.frozen_modules()]
        if self.llm.training_mode != "full":
            mods.append(self.llm.model)
        return mods

    def train(self, mode: bool = True):
        super().train(mode)
        for m in self._frozen_modules():
            m.eval()
        if mode and self.llm.training_mode == "lora":
            for name, m in self.llm.model.named_modules():
                if "lora_dropout" in name:
                    m.train()
        return self

    def _part(self, name: str) -> str:
        if name.startswith("vision.st_adapters."):
            return "st_adapters"
        if name.startswith("vision.p_adapters."):
            return "p_adapters"
        if name.startswith("vision."):
            return "vision"
        if name.startswith("spatial_encoder."):
            return "hrs_encoder"
        if name.startswith("llm.added."):
            return "added_tokens"
        if name.startswith("llm.") and "lora_" in name:
            return "lora"
        return name.split(".", 1)[0]   # llm, projection, detector

    def parameter_counts(self) -> dict[str, dict[str, int]]:
        """Parameters per part ({'total', 'trainable'}), plus 'all'."""
        counts: dict[str, dict[str, int]] = {}
        for name, p in self.named_parameters():
            c = counts.setdefault(self._part(name), {"total": 0, "trainable": 0})
            c["total"] += p.numel()
            c["trainable"] += p.numel() if p.requires_grad else 0
        counts["all"] = {k: sum(c[k] for c in counts.values()) for k in ("total", "trainable")}
        return counts

    # =========================================================================================
    # checkpoints: trainable weights only
    # =========================================================================================
    def _trainable_keys(self) -> set[str]:
        keys = {n for n, p in self.named_parameters() if p.requires_grad}
        for mod_name, mod in self.named_modules():
            if any(p.requires_grad for p in mod.parameters(recurse=False)):
                prefix = f"{mod_name}." if mod_name else ""
                keys.update(prefix + b for b, _ in mod.named_buffers(recurse=False)
                            if b not in mod._non_persistent_buffers_set)
        return keys

    def state_dict(self, *args, destination=None, prefix: str = "", keep_vars: bool = False):
        full = super().state_dict(destination=None, prefix="", keep_vars=keep_vars)
        keys = self._trainable_keys()
        out = destination if destination is not None else type(full)()
        for k, v in full.items():
            if k in keys:
                out[prefix + k] = v
        return out

    def load_state_dict(self, state_dict: Mapping[str, torch.Tensor], strict: bool = True, assign: bool = False):
        expected = {k: v for k, v in super().state_dict().items() if k in self._trainable_keys()}
        missing = sorted(set(expected) - set(state_dict))
        unexpected = sorted(set(state_dict) - set(expected))
        shapes = sorted(f"{k}: checkpoint {tuple(state_dict[k].shape)} vs model {tuple(expected[k].shape)}"
                        for k in set(expected) & set(state_dict) if state_dict[k].shape != expected[k].shape)
        if strict and (missing or unexpected or shapes):
            raise RuntimeError(
                "the checkpoint does not match this model's trainable weights (was it saved from another "
                f"config?)\n  missing keys: {missing}\n  unexpected keys: {unexpected}\n  shape mismatches: {shapes}"
            )
        loadable = {k: v for k, v in state_dict.items() if k in expected and v.shape == expected[k].shape}
        result = super().load_state_dict(loadable, strict=False, assign=assign)
        return type(result)(missing, unexpected)

    # where the frozen weights (left out of checkpoints) came from: hilmd/model/provenance.py
    def frozen_origins(self) -> dict[str, dict]:
        if getattr(self, "_frozen_origins", None) is None:   # frozen: computed once per model
            from .provenance import frozen_origins

            s = self.settings
            paths = {"vision": s["vision"].pretrained, "llm": s["llm"].pretrained,
                     "projection": (s["projection"].instruct_pretrained if s["projection"].instruction_aware
                                   else s["projection"].pretrained), "hrs_encoder": s["spatial"].pretrained}
            self._frozen_origins = frozen_origins(self, {k: local_path(v) for k, v in paths.items()})
        return self._frozen_origins

    def on_save_checkpoint(self, checkpoint: dict) -> None:
        from .provenance import KEY

        checkpoint[KEY] = self.frozen_origins()

    def on_load_checkpoint(self, checkpoint: dict) -> None:
        from .provenance import KEY, check_origins

        if KEY in checkpoint:   # (checkpoints written before it was recorded cannot be checked)
            check_origins(checkpoint[KEY], self.frozen_origins())

    # =========================================================================================
    # the model
    # =========================================================================================
    def encode_visual(self, batch: dict) -> tuple[torch.Tensor, list[torch.Tensor] | None]:
        """-> Z_v (B x N_v x D_t) and the spatial scales I_i (or None without an HRS encoder)."""
        scales = self.spatial_encoder(batch["hr"]) if self.spatial_encoder is not None else None
        spatial = torch.cat(scales, dim=1) if scales is not None else None
        v = self.vision(batch["video"], spatial if self.vision.p_adapters is not None else None)
        z_v = self.projection(v, batch.get("prompt") if self.projection.instruction_aware else None)
        b = batch["video"].shape[0]
        assert z_v.shape == (b, self.num_visual_tokens, self.llm.dim), (z_v.shape, self.num_visual_tokens)
        return z_v, scales

    def embed_with_visual(self, input_ids: torch.Tensor, z_v: torch.Tensor) -> torch.Tensor:
        """Text embeddings with Z_v scattered into the <image> placeholder positions."""
        emb = self.llm.embed(input_ids)
        mask = input_ids == self.text_processor.image_token_id
        per_row = mask.sum(dim=1)
        b, n = z_v.shape[:2]
        if not mask.is_meta and (int(mask.sum()) != b * n or bool((per_row != n).any())):
            raise ValueError(
                f"visual placeholders {per_row.tolist()} per row do not match {n} visual tokens per sample "
                f"(B x N_v = {b} x {n} = {b * n})"
            )
        return emb.masked_scatter(mask[..., None], z_v.to(emb.dtype))

    def _detector_features(self, z_v, scales) -> tuple[list[torch.Tensor] | None, list[torch.Tensor] | None]:
        """-> the detector's keys (I_i, or Z_v) and their token centres (HRS grids only; else None)."""
        if self.detector is None or not self.detector.uses_features:
            return None, None
        if self.detector_source == "hrs":
            return list(scales), self.spatial_encoder.token_positions(scales[0].device)
        return [z_v], None

    def _run_detector(self, h: torch.Tensor | None, feats: list[torch.Tensor] | None,
                      positions: list[torch.Tensor] | None) -> dict:
        if self.criterion.detach_detector_inputs:
            h = h.detach() if h is not None else None
            feats = [f.detach() for f in feats] if feats is not None else None
        if h is None:
            h = torch.zeros(feats[0].shape[0], self.llm.dim, device=feats[0].device)
        feats = [f.float() for f in feats] if feats is not None else None
        return self.detector(h.float(), feats, positions)

    def forward(self, batch: dict) -> tuple[dict[str, torch.Tensor], dict | None]:
        """One teacher-forced pass -> (named losses, detector outputs)."""
        input_ids, labels, attn = batch["input_ids"], batch["labels"], batch["attention_mask"]
        check_labels(labels, input_ids, self.text_processor.image_token_id)
        z_v, scales = self.encode_visual(batch)
        emb = self.embed_with_visual(input_ids, z_v)
        out = self.llm(emb, attn)
        losses = {"loss_cap": Criterion.caption_loss(out.logits, labels)}
        det_out = None
        if self.detector is not None:
            h = None
            if self.detector.uses_query:
                supervised = labels != -100
                idx = torch.arange(labels.shape[1], device=labels.device).expand_as(labels)
                token = self.settings["detector"].token
                if token == "answer_mean":
                    h = _masked_mean(out.hidden_states[-1], supervised)
                else:
                    if token == "answer_end":
                        pos = torch.where(supervised, idx, -1).max(dim=1).values
                    else:
                        pos = torch.where(supervised, idx, labels.shape[1]).min(dim=1).values - 1
                    h = out.hidden_states[-1][torch.arange(len(pos), device=pos.device), pos]
            det_out = self._run_detector(h, *self._detector_features(z_v, scales))
            has_box = batch["has_box"]
            if has_box.is_meta:   # a batch of shapes only (hilmd.meta): every sample has a box
                losses.update(self.detector.loss(det_out, batch["box"].float()))
            elif bool(has_box.any()):
                sel = {k: v[has_box] for k, v in det_out.items()}
                losses.update(self.detector.loss(sel, batch["box"][has_box].float()))
            else:  # keep every detector parameter in the graph (DDP) with a zero loss
                zero = sum(v.sum() for v in det_out.values()) * 0.0
                losses.update({k: zero for k in self.detector.loss(det_out, det_out["boxes"][:, 0].detach())})
        return self.criterion(losses), det_out

    # =========================================================================================
    # generation
    # =========================================================================================
    @torch.no_grad()
    def generate(self, batch: dict) -> list[dict]:
        """Greedy (by default) decoding -> [{"id", "image_id", "caption", "boxes"}], boxes in [0, 1]."""
        g = self.settings["generation"]
        tp = self.text_processor
        z_v, scales = self.encode_visual(batch)
        ids, attn = batch["gen_input_ids"], batch["gen_attention_mask"]
        emb = self.embed_with_visual(ids, z_v)
        gen = self.llm.generate(
            emb, attn, max_new_tokens=g.max_new_tokens, num_beams=g.num_beams, do_sample=g.do_sample,
            repetition_penalty=g.repetition_penalty, eos_token_id=tp.eos_token_id, pad_token_id=tp.pad_token_id,
            suppress_tokens=[tp.image_token_id], use_cache=True,
        )
        b = ids.shape[0]
        lengths = []
        for row in gen.tolist():
            lengths.append(row.index(tp.eos_token_id) + 1 if tp.eos_token_id in row else len(row))
        boxes = [None] * b
        if self.detector is not None:
            h = None
            if self.detector.uses_query:
                h = self._hidden_after_generation(emb, attn, gen, lengths)
            det_out = self._run_detector(h, *self._detector_features(z_v, scales))
            boxes = self.detector.predict(det_out).clamp(0, 1).tolist()
        preds = []
        for i in range(b):
            caption, text_box = tp.decode(gen[i, : lengths[i]])
            if tp.box_text is None:
                # A detector head gives the box; a box sentence the LLM wrote anyway is not caption.
                caption, _ = BoxText().parse(caption)
            box = boxes[i] if self.detector is not None else text_box
            preds.append({"id": batch["id"][i], "image_id": batch["image_id"][i], "caption": caption,
                          "boxes": [float(v) for v in box] if box is not None else None})
        return preds

    def _hidden_after_generation(self, emb, attn, gen, lengths) -> torch.Tensor:
        """H at the detector's token after generation (same place as in training)."""
        tp_len = emb.shape[1]
        if self.settings["detector"].token == "prompt_end" or max(lengths) == 0:
            full, mask = emb, attn
            pos = torch.full((emb.shape[0],), tp_len - 1, device=emb.device)
        else:
            gmax = max(lengths)
            gen_ids = gen[:, :gmax].clone()
            gen_mask = torch.zeros_like(gen_ids, dtype=attn.dtype)
            for i, n in enumerate(lengths):
                gen_mask[i, :n] = 1
            gen_ids[gen_mask == 0] = self.text_processor.pad_token_id
            full = torch.cat([emb, self.llm.embed(gen_ids).to(emb.dtype)], dim=1)
            mask = torch.cat([attn, gen_mask], dim=1)
            pos = torch.tensor([tp_len + n - 1 for n in lengths], device=emb.device)
        hidden = self.llm(full, mask).hidden_states[-1]
        if self.settings["detector"].token == "answer_mean" and full is not emb:
            answer = torch.cat([torch.zeros_like(attn), gen_mask], dim=1).bool()
            return _masked_mean(hidden, answer)
        return hidden[torch.arange(len(pos), device=pos.device), pos]

    # =========================================================================================
    # Lightning hooks
    # =========================================================================================
    def training_step(self, batch, batch_idx):
        losses, _ = self(batch)
        self.log_dict({f"train/{k}": v.detach() for k, v in losses.items() if k != "loss"}, prog_bar=False,
                      batch_size=batch["video"].shape[0])
        self.log("train/loss", losses["loss"].detach(), prog_bar=True, batch_size=batch["video"].shape[0])
        return losses["loss"]

    def _eval_step(self, stage: str, batch) -> None:
        losses, _ = self(batch)
        self.log(f"{stage}/loss", losses["loss"], sync_dist=True, batch_size=batch["video"].shape[0])
        self._eval_preds.extend(self.generate(batch))
        for i in range(batch["video"].shape[0]):
            ann = {"id": batch["id"][i], "image_id": batch["image_id"][i], "caption": batch["caption"][i]}
            if bool(batch["has_box"][i]):
                ann["boxes"] = [float(v) for v in batch["box"][i].tolist()]
            self._eval_anns.append(ann)

    def validation_step(self, batch, batch_idx):
        self._eval_step("val", batch)

    def test_step(self, batch, batch_idx):
        self._eval_step("test", batch)

    def predict_step(self, batch, batch_idx, dataloader_idx=0):
        return self.generate(batch)

    def on_validation_epoch_start(self):
        self._eval_preds, self._eval_anns = [], []

    on_test_epoch_start = on_validation_epoch_start

    def on_validation_epoch_end(self):
        self._finish_eval("val")

    def on_test_epoch_end(self):
        self._finish_eval("test")

    def _finish_eval(self, stage: str) -> None:
        if self.trainer.sanity_checking:
            self._eval_preds, self._eval_anns = [], []
            return
        preds, anns = self._eval_preds, self._eval_anns
        dist = torch.distributed.is_available() and torch.distributed.is_initialized()
        if dist and torch.distributed.get_world_size() > 1:
            gathered: list = [None] * torch.distributed.get_world_size()
            torch.distributed.all_gather_object(gathered, (preds, anns))
            seen, preds, anns = set(), [], []
            for p_list, a_list in gathered:       # DistributedSampler pads with repeats: keep one per id
                for p, a in zip(p_list, a_list):
                    if p["id"] not in seen:
                        seen.add(p["id"])
                        preds.append(p)
                        anns.append(a)
        metrics = [None]
        if self.trainer.is_global_zero:
            metrics[0] = self._compute_and_write(stage, preds, anns)
        if dist and torch.distributed.get_world_size() > 1:
            torch.distributed.broadcast_object_list(metrics, src=0)
        for k, v in (metrics[0] or {}).items():
            if isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(float(v)):
                self.log(f"{stage}/{k}", float(v), sync_dist=False)
        self._eval_preds, self._eval_anns = [], []

    def _compute_and_write(self, stage: str, preds: list[dict], anns: list[dict]) -> dict:
        from hilmd.evaluation import compute_metrics

        ev = self.settings["evaluation"]
        size_bins = tuple(float(v) for v in ev.size_bins)
        n_missing = sum(1 for p, a in zip(preds, anns) if "boxes" in a and p["boxes"] is None)
        scored = [p if p["boxes"] is not None else {**p, "boxes": [0.0, 0.0, 0.0, 0.0]} for p in preds]
        metrics = dict(compute_metrics(anns, scored, metrics=ev.metrics, size_bins=size_bins))
        g = self.settings["generation"]
        metrics.setdefault("n_missing", n_missing)
        metrics["n_no_box"] = n_missing  # predictions without a parsable box, scored as IoU 0
        metrics["size_bins"] = list(size_bins)
        metrics["decoding"] = {"num_beams": g.num_beams, "do_sample": g.do_sample,
                               "max_new_tokens": g.max_new_tokens, "repetition_penalty": g.repetition_penalty}
        root = self.trainer.default_root_dir
        os.makedirs(root, exist_ok=True)
        with open(os.path.join(root, f"{stage}_predictions.json"), "w") as f:
            json.dump(preds, f, indent=1)
        with open(os.path.join(root, f"{stage}_metrics.json"), "w") as f:
            json.dump(metrics, f, indent=1)
        return metrics

    # =========================================================================================
    # optimisation: AdamW, two learning rates, cosine with optional warmup
    # =========================================================================================
    def configure_optimizers(self):
        o = self.settings["optim"]
        lrs = {"mllm": o.lr_mllm, "spatial": o.lr_spatial}
        param_groups = []
        for group, params in self.trainable_parameter_groups().items():
            decay = [p for n, p in params if p.ndim >= 2]
            no_decay = [p for n, p in params if p.ndim < 2]     # biases, norms, alpha, scale embeddings
            for ps, wd, suffix in ((decay, o.weight_decay, ""), (no_decay, 0.0, "_no_decay")):
                if ps:
                    param_groups.append({"params": ps, "lr": lrs[group], "weight_decay": wd, "name": group + suffix})
        if not param_groups:
            raise ValueError("nothing to train: every parameter is frozen")
        optimizer = torch.optim.AdamW(param_groups, betas=tuple(o.betas))
        if o.scheduler == "constant" and o.warmup_steps == 0:
            return optimizer
        if o.scheduler not in ("cosine", "constant"):
            raise ValueError(f"optim.scheduler must be cosine | constant, got {o.scheduler!r}")
        total = o.max_steps or int(self.trainer.estimated_stepping_batches)
        warm, floor, cosine = o.warmup_steps, o.min_lr_ratio, o.scheduler == "cosine"

        def factor(step: int) -> float:
            if warm and step < warm:
                return (step + 1) / warm
            if not cosine:
                return 1.0
            t = min(max(step - warm, 0) / max(total - warm, 1), 1.0)
            return floor + (1 - floor) * 0.5 * (1 + math.cos(math.pi * t))

        scheduler = torch.optim.lr_scheduler.LambdaLR(optimizer, factor)
        return {"optimizer": optimizer, "lr_scheduler": {"scheduler": scheduler, "interval": "step"}}
