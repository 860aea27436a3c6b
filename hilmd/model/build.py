"""``build_model(settings)``: HiLM-D's parts assembled from the registries (paper Section 3).

Each setting that names a part is looked up in its registry and the part is built from its spec;
nothing here branches on a part's name. The parts are built in one fixed order (the LLM, the ViT,
the HRS backbone and encoder, the P-Adapters, the temporal stream, the projection, the text side,
the detector) -- the order the random initialisations draw from the RNG, so that a run's numbers
are reproducible across versions of this file.
"""

from __future__ import annotations

from dataclasses import dataclass

from torch import nn

from hilmd.text import TextProcessor

from .detector import DETECTORS, DetectorSpec, detector_source
from .hidden import HiddenReader
from .hrs_encoder import HRSEncoder, build_backbone
from .llm import LANGUAGE_MODELS, LanguageModel
from .loss import Criterion, term_weights
from .p_adapter import PAdapter, p_adapter_blocks
from .paths import local_path
from .projection import PROJECTIONS, ProjectionInputs
from .vision import VISION_TOWERS, TemporalStream, build_vit


@dataclass
class Parts:
    """What ``build_model`` assembles (``HiLMD`` holds them)."""

    llm: LanguageModel
    spatial_encoder: HRSEncoder | None
    vision: TemporalStream
    projection: nn.Module
    text_processor: TextProcessor
    detector: nn.Module | None
    detector_source: str | None          # what a feature-attending head attends: "hrs" | "visual_tokens"
    det_spec: DetectorSpec
    criterion: Criterion
    hidden: HiddenReader                 # reads H at ``detector.token``


def build_model(settings: dict) -> Parts:
    """``settings``: the groups of ``HiLMD`` (``vision``, ``spatial``, ..., each its dataclass)."""
    vision, spatial, projection = settings["vision"], settings["spatial"], settings["projection"]
    llm_s, detector, loss, prompt = settings["llm"], settings["detector"], settings["loss"], settings["prompt"]
    det_spec = DETECTORS.get(detector.type)

    # -- LLM and tokenizer (LANGUAGE_MODELS[llm.kind]) ----------------------------------------------
    llm = LANGUAGE_MODELS.get(llm_s.kind).build(llm_s)
    tokenizer, llm_dim = llm.tokenizer, llm.dim

    # -- spatial perception stream: HRS encoder (BACKBONES[spatial.encoder]) + P-Adapters -------------
    spatial_encoder = None
    p_adapters: dict[int, PAdapter] = {}
    # a one-folder base (hilmd.model.bases: LLaVA, Qwen2.5-VL) hands its tower and projector over from
    # the LLM's load
    release, llm.release = llm.release, None
    vit = build_vit(vision.kind, vision.config, local_path(vision.pretrained), release)
    tower = VISION_TOWERS.get(vision.kind)
    if spatial.enabled:
        backbone = build_backbone(spatial.encoder, spatial.config, local_path(spatial.pretrained))
        spatial_encoder = HRSEncoder(backbone, spatial.num_scales, spatial.dim)
        n_blocks = len(tower.blocks(vit))
        # a tower may place num_p_adapters itself (Qwen2.5-VL: among its full-attention blocks)
        place = getattr(vit, "place_p_adapters", None) or (lambda k: p_adapter_blocks(n_blocks, k))
        blocks = (list(spatial.p_adapter_blocks) if spatial.p_adapter_blocks is not None
                  else place(spatial.num_p_adapters))
        p_adapters = {b: PAdapter(tower.hidden_size(vit), spatial.dim, spatial.num_heads, spatial.alpha_gate)
                      for b in blocks}

    # -- temporal reasoning stream: frozen ViT (VISION_TOWERS[vision.kind]) + ST- / P-Adapters --------
    # (a tower may bring its own stream: Qwen2.5-VL's packed, windowed video tower)
    stream = (tower.stream or TemporalStream)(
        vit, vision.kind, vision.num_frames, vision.st_adapter, vision.st_adapter_blocks, vision.st_adapter_dim,
        vision.st_kernel_t, p_adapters, vision.pool_tokens, vision.input_size, vision.gradient_checkpointing,
        vision.video)

    # -- projection (PROJECTIONS[projection.type]) -------------------------------------------------
    p = projection
    p_spec = PROJECTIONS.get(p.type)
    # the paths a type does not read are not resolved (an unset $VAR there is no error)
    path = {k: local_path(getattr(p, k)) if k in p_spec.reads else None
            for k in ("pretrained", "video_pretrained", "proj_pretrained")}
    proj = p_spec.build(ProjectionInputs(
        p, stream.dim, stream.num_frames, stream.tokens_per_frame, llm_dim, **path,
        instruct_pretrained=local_path(p.instruct_pretrained) if p.instruction_aware else None, release=release))

    # -- text side: placeholders, answer mask, boxes as text ---------------------------------------
    box_text = det_spec.box_text(detector) if det_spec.box_text is not None else None
    text_processor = TextProcessor(tokenizer, proj.num_tokens, prompt.text, prompt.template, box_text,
                                   prompt.max_answer_tokens)
    llm.extend_vocab(len(tokenizer))
    if det_spec.trains_added_tokens and box_text is not None and box_text.extra_tokens():
        first_new = tokenizer.convert_tokens_to_ids(box_text.extra_tokens()[0])
        if first_new < llm.base_vocab:
            raise ValueError(f"{detector.type}: the added tokens fall inside the LLM's base embedding matrix "
                             f"(id {first_new} < {llm.base_vocab}); their rows could not train alone")
    llm.apply_training_mode()

    # -- detector (DETECTORS[detector.type]) and the objective -------------------------------------
    head, source = None, None
    weights: dict[str, float] = {}
    if det_spec.build is not None:
        weights = term_weights(det_spec.loss_weights, loss.weights, loss.giou_weight,
                               f"detector.type {detector.type}")
        terms = tuple(k for k, w in weights.items() if w > 0)
        dims = None
        if det_spec.uses_features:
            source = detector_source(detector.source, spatial_encoder is not None)
            dims = [spatial.dim] * spatial.num_scales if source == "hrs" else [llm_dim]
        head = det_spec.build(detector, llm_dim, dims, terms)
        undeclared = [k for k in head.loss_terms if k not in weights]
        if undeclared:
            raise ValueError(f"detector.type {detector.type}: its head returns {undeclared}, which its spec's "
                             f"loss_weights do not declare ({', '.join(weights)})")
        weights = {k: weights[k] for k in head.loss_terms}
    elif loss.weights:
        raise ValueError(f"loss.weights: detector.type {detector.type} writes its boxes as text in the LLM's "
                         "answer (trained by L_cap); it has no loss terms of its own")
    if loss.mode != "joint" and head is None:
        raise ValueError(f"loss.mode {loss.mode}: detector.type {detector.type} writes its boxes as text in the "
                         "LLM's answer, so detection and captioning are one output and cannot be trained as "
                         "separate tasks (use a detector head: "
                         f"{DETECTORS.listing(lambda e: e.build is not None, ', ')})")
    criterion = Criterion(loss.lambda_det, loss.mode, term_weights=weights)
    return Parts(llm, spatial_encoder, stream, proj, text_processor, head, source, det_spec, criterion,
                 HiddenReader(detector.token))
