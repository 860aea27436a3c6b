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
6. Loss (``loss.py``, Eq. 6): L = L_cap + lambda_det (L_act + L_box); ``loss.mode`` caption_only /
   detection_only keeps one task (Table joint's "independent" row: two models, one per task).

Which token is "the last token" H (``detector.token``): by default ``answer_end``, the answer's
final token (its eos). In training (teacher forcing) that is the eos of the reference answer; at
inference it is the state of the generated answer's eos (or its last token when ``max_new_tokens``
cut it) over the prompt + generated answer, read from the decoding's own hidden states (one more
one-token step on its KV cache for the answers that end in the last decoded column, whose token
decoding never feeds back; beam search runs prompt + answer through the LLM once more instead).
H thus has read the whole multimodal context *and* the description that names the risk object,
in training and inference alike. ``prompt_end`` takes the last prompt token instead (it does not
depend on the answer, so training and inference see exactly the same H).
``answer_mean`` (not in the paper) averages the last-layer hidden states over the answer's tokens
(eos included): a small LM's state at its eos says little about the words before it, while the
mean keeps the words that name the risk object (kind, colour, place).

Evaluation (``validation_step`` / ``test_step``) encodes each clip once for the teacher-forced
loss and the generation and returns the predictions; ``hilmd.evaluation.callback.EvaluationWriter``
scores them and writes the run directory's files. The optimizer and schedule: ``optim.py``.

Trainable parameters are declared in ONE place, ``_param_group``; everything else is frozen,
gets ``requires_grad=False`` and stays in eval mode (``train``). Checkpoints hold the trainable
parameters (and the buffers of modules that own trainable parameters, e.g. BatchNorm statistics)
only; ``load_state_dict`` is strict on exactly those keys.
"""

from __future__ import annotations

import warnings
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
from .vision import VISION_TOWERS, TemporalStream, build_vit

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
        # a one-folder base (hilmd.model.bases: LLaVA) hands its tower and projector over from the LLM's load
        release, self.llm.release = self.llm.release, None
        vit = build_vit(vision.kind, vision.config, local_path(vision.pretrained), release)
        if spatial.enabled:
            backbone = build_backbone(spatial.encoder, spatial.config, local_path(spatial.pretrained))
            self.spatial_encoder = HRSEncoder(backbone, spatial.num_scales, spatial.dim)
            n_blocks = len(vit.encoder.layers)
            # a tower may place num_p_adapters itself (Qwen2.5-VL: among its full-attention blocks)
            place = getattr(vit, "place_p_adapters", None) or (lambda k: p_adapter_blocks(n_blocks, k))
            blocks = (list(spatial.p_adapter_blocks) if spatial.p_adapter_blocks is not None
                      else place(spatial.num_p_adapters))
            p_adapters = {b: PAdapter(vit.config.hidden_size, spatial.dim, spatial.num_heads, spatial.alpha_gate)
                          for b in blocks}

        # -- temporal reasoning stream: frozen ViT (VISION_TOWERS[vision.kind]) + ST- / P-Adapters ----
        stream = VISION_TOWERS.get(vision.kind).stream or TemporalStream   # Qwen2.5-VL brings its own
        self.vision = stream(vit, vision.kind, vision.num_frames, vision.st_adapter,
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
            instruct_pretrained=local_path(p.instruct_pretrained) if p.instruction_aware else None,
            release=release))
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
        if loss.mode != "joint" and self.detector is None:
            raise ValueError(f"loss.mode {loss.mode}: detector.type {detector.type} writes its boxes as text in the "
                             "LLM's answer, so detection and captioning are one output and cannot be trained as "
                             "separate tasks (use a detector head: query_aware, detr or mlp)")
        terms = self.detector.loss_terms if self.detector is not None else ()
        self.criterion = Criterion(loss.lambda_det, loss.mode, loss.giou_weight, terms)

        self._declare_trainable()

    # =========================================================================================
    # which parameters train: declared here and nowhere else
    # =========================================================================================
    def _param_group(self, name: str) -> str | None:
        """The optimizer group of a parameter ('mllm' | 'spatial'), or None when it is frozen."""
        if not self._objective_reaches(name):
            return None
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

    def _objective_reaches(self, name: str) -> bool:
        """Whether the gradient of ``loss.mode``'s objective can reach parameter ``name`` (the parts
        it cannot reach are frozen, so that every trainable parameter gets a gradient: DDP runs
        without the unused-parameter search). ``joint``: every part this method is asked about.

        ``caption_only`` (L_cap): not the detector (never run in training), not the HRS encoder
        without P-Adapters (it feeds only the detector). ``detection_only`` (L_det): the detector;
        what produced H (the LLM, Z_v, so the projection, the adapters and, through the
        P-Adapters, the HRS encoder) when the head reads H; Z_v's makers when it attends Z_v; the
        HRS encoder when it attends I; never the LLM's output head (L_cap's alone: H is read before it).
        """
        c = self.criterion
        if c.mode == "joint":
            return True
        det = self.detector
        det_on = c.trains_detector and det is not None
        feats = det.uses_features if det_on else False
        query = det.uses_query if det_on else False
        reaches_zv = c.trains_caption or query or (feats and self.detector_source == "visual_tokens")
        if name.startswith("detector."):
            return det_on
        if name.startswith("spatial_encoder."):
            return (reaches_zv and self.vision.p_adapters is not None) or (feats and self.detector_source == "hrs")
        if name.startswith(("vision.", "projection.")):
            return reaches_zv
        if name.startswith("llm."):
            if name in self._output_head_names():
                return c.trains_caption
            return c.trains_caption or query
        return True

    def _output_head_names(self) -> set[str]:
        """The parameters of the LLM's output head (the added tokens' rows included) that the input
        embeddings do not share: the ones only L_cap reaches."""
        if getattr(self, "_head_names", None) is None:
            model = self.llm.model
            ids = {id(p) for p in model.get_output_embeddings().parameters()}
            if self.llm.added is not None:
                ids.add(id(self.llm.added.head))
            ids -= {id(p) for p in model.get_input_embeddings().parameters()}
            self._head_names = {f"llm.{n}" for n, p in self.llm.named_parameters() if id(p) in ids}
        return self._head_names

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
        for m in (self.spatial_encoder, self.detector):   # frozen by loss.mode (_objective_reaches)
            if m is not None and not any(p.requires_grad for p in m.parameters()):
                mods.append(m)   # (BatchNorm statistics of a frozen HRS encoder stay its initial ones)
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
        if h is None:
            h = torch.zeros(feats[0].shape[0], self.llm.dim, device=feats[0].device)
        feats = [f.float() for f in feats] if feats is not None else None
        return self.detector(h.float(), feats, positions)

    def forward(self, batch: dict, visual: tuple | None = None) -> tuple[dict[str, torch.Tensor], dict | None]:
        """One teacher-forced pass -> (named losses, detector outputs). ``visual``: ``encode_visual(batch)``
        when the caller has it already (evaluation encodes each clip once). Under ``loss.mode:
        caption_only`` the detector does not run here (outputs None); ``generate`` still runs it."""
        input_ids, labels, attn = batch["input_ids"], batch["labels"], batch["attention_mask"]
        check_labels(labels, input_ids, self.text_processor.image_token_id)
        z_v, scales = visual if visual is not None else self.encode_visual(batch)
        emb = self.embed_with_visual(input_ids, z_v)
        out = self.llm(emb, attn)
        # detection_only: L_cap is not in the objective, kept (detached) for the log
        logits = out.logits if self.criterion.trains_caption else out.logits.detach()
        losses = {"loss_cap": Criterion.caption_loss(logits, labels)}
        det_out = None
        if self.detector is not None and self.criterion.trains_detector:   # caption_only: never run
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
            if has_box.is_meta:   # a batch of shapes only (hilmd.profiling.meta): every sample has a box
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
    def generate(self, batch: dict, visual: tuple | None = None) -> list[dict]:
        """Greedy (by default) decoding -> [{"id", "image_id", "caption", "boxes"}], boxes in [0, 1].

        ``visual``: ``encode_visual(batch)`` when the caller has it already. H (the detector's query)
        is read from the decoding itself (see ``_hidden_from_decoding``); beam search reruns the
        prompt and the chosen answer once more instead (``_hidden_after_generation``)."""
        g = self.settings["generation"]
        tp = self.text_processor
        z_v, scales = visual if visual is not None else self.encode_visual(batch)
        ids, attn = batch["gen_input_ids"], batch["gen_attention_mask"]
        emb = self.embed_with_visual(ids, z_v)
        wants_h = self.detector is not None and self.detector.uses_query
        from_decoding = wants_h and g.num_beams == 1
        states: list[torch.Tensor] = []
        if from_decoding:
            # the last-layer state of every token decoding feeds the LLM is the input of its output
            # head (the prompt's last one at the first step); generate(output_hidden_states=True)
            # would keep every layer's and doubled the decoding time here (tiny scale, CPU)
            head = self.llm.model.get_output_embeddings()
            hook = head.register_forward_pre_hook(lambda _mod, args: states.append(args[0][:, -1]))
        try:
            out = self.llm.generate(
                emb, attn, max_new_tokens=g.max_new_tokens, num_beams=g.num_beams, do_sample=g.do_sample,
                repetition_penalty=g.repetition_penalty, eos_token_id=tp.eos_token_id,
                pad_token_id=tp.pad_token_id, suppress_tokens=[tp.image_token_id], use_cache=True,
                return_dict_in_generate=from_decoding,
            )
        finally:
            if from_decoding:
                hook.remove()
        gen = out.sequences if from_decoding else out
        b = ids.shape[0]
        lengths = []
        for row in gen.tolist():
            lengths.append(row.index(tp.eos_token_id) + 1 if tp.eos_token_id in row else len(row))
        boxes = [None] * b
        if self.detector is not None:
            h = None
            if from_decoding:
                h = self._hidden_from_decoding(out, states, attn, lengths)
            elif wants_h:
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

    def _hidden_from_decoding(self, out, states: list[torch.Tensor], attn: torch.Tensor,
                              lengths: list[int]) -> torch.Tensor:
        """H at the detector's token, from the last-layer states greedy / sampled decoding computed.

        ``states[0]`` is the prompt's last state (``prompt_end``; the prompt is left-padded),
        ``states[k]`` (k >= 1) the state of generated token k - 1, fed back to produce token k (both
        B x D). The last generated column is never fed back (decoding stops after it), so the rows
        whose answer ends there -- the eos of the longest answer(s), or the last token where
        ``max_new_tokens`` cut -- have no state yet: one more one-token step on the decoding's KV
        cache computes it (instead of a second pass over prompt and answer). Positions follow
        generation's own (the attention mask's cumulative sum), as the teacher-forced pass does, so H
        is the state training reads, up to float round-off.
        """
        token = self.settings["detector"].token
        gen = out.sequences
        b, n_gen = gen.shape
        if len(states) != n_gen:
            raise RuntimeError(f"decoding produced {n_gen} tokens but its output head ran {len(states)} times")
        if token == "prompt_end" or max(lengths) == 0:
            return states[0]
        mask = torch.cat([attn, attn.new_ones(b, n_gen)], dim=1)
        position = mask.long().sum(dim=1, keepdim=True) - 1
        last = self.llm.model(inputs_embeds=self.llm.embed(gen[:, -1:]), attention_mask=mask,
                              position_ids=position, cache=out.cache, use_cache=True,
                              output_hidden_states=True, return_dict=True).hidden_states[-1][:, -1]
        answer_states = torch.stack(states[1:] + [last], dim=1)  # B x n_gen x D
        lengths_t = torch.tensor(lengths, device=answer_states.device)
        if token == "answer_mean":
            answer = torch.arange(n_gen, device=answer_states.device)[None] < lengths_t[:, None]
            return _masked_mean(answer_states, answer)
        return answer_states[torch.arange(b, device=answer_states.device), lengths_t - 1]

    def _hidden_after_generation(self, emb, attn, gen, lengths) -> torch.Tensor:
        """H at the detector's token after generation (same place as in training): prompt and answer
        once more through the LLM (beam search, whose decoding states belong to other beams)."""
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
    # Lightning hooks (evaluation files and metrics: hilmd.evaluation.callback.EvaluationWriter)
    # =========================================================================================
    def setup(self, stage: str) -> None:
        # Frozen parts in eval mode from the start. Lightning (2.6) never calls train() on the module
        # during fit -- it keeps each submodule's mode and restores it after validation -- so a freshly
        # built module would train (and print its summary) with the frozen ViT / LLM in train mode.
        # (Lightning's "modules in eval mode at the start of training" warning is expected here.)
        warnings.filterwarnings("ignore", message=r"Found \d+ module\(s\) in eval mode at the start of training")
        self.train(self.training)

    def training_step(self, batch, batch_idx):
        losses, _ = self(batch)
        self.log_dict({f"train/{k}": v.detach() for k, v in losses.items() if k != "loss"}, prog_bar=False,
                      batch_size=batch["video"].shape[0])
        self.log("train/loss", losses["loss"].detach(), prog_bar=True, batch_size=batch["video"].shape[0])
        return losses["loss"]

    def eval_outputs(self, batch) -> tuple[dict[str, torch.Tensor], list[dict]]:
        """The teacher-forced losses and the generated predictions of one batch, the clip encoded once."""
        visual = self.encode_visual(batch)
        losses, _ = self(batch, visual)
        return losses, self.generate(batch, visual)

    def _eval_step(self, stage: str, batch) -> dict:
        losses, preds = self.eval_outputs(batch)
        self.log(f"{stage}/loss", losses["loss"], sync_dist=True, batch_size=batch["video"].shape[0])
        return {"loss": losses["loss"], "predictions": preds}

    def validation_step(self, batch, batch_idx):
        return self._eval_step("val", batch)

    def test_step(self, batch, batch_idx):
        return self._eval_step("test", batch)

    def predict_step(self, batch, batch_idx, dataloader_idx=0):
        return self.generate(batch)

    def evaluation_record(self) -> dict:
        """What ``EvaluationWriter`` scores with and records beside the metrics."""
        ev, g = self.settings["evaluation"], self.settings["generation"]
        return {"metrics": ev.metrics, "size_bins": tuple(float(v) for v in ev.size_bins),
                "decoding": {"num_beams": g.num_beams, "do_sample": g.do_sample,
                             "max_new_tokens": g.max_new_tokens, "repetition_penalty": g.repetition_penalty}}

    # =========================================================================================
    # optimisation: AdamW, two learning rates, cosine with optional warmup (hilmd.model.optim)
    # =========================================================================================
    def configure_optimizers(self):
        from .optim import configure

        return configure(self.trainable_parameter_groups(), self.settings["optim"],
                         lambda: self.trainer.estimated_stepping_batches)
