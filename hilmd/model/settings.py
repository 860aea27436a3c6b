"""Typed settings groups of ``HiLMD`` (one dataclass per group; every ablation axis is one field).

From YAML through LightningCLI: ``model.init_args.spatial.num_p_adapters: 3`` and so on; the key
table is in docs/architecture.md ("Configuration keys"). Fields beyond that table are refinements
with paper defaults.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

from hilmd.ranges import check_range
from hilmd.text import DEFAULT_PROMPT, DEFAULT_TEMPLATE

from . import bases  # noqa: F401  (the one-folder bases register their parts with the registries)
from .detector import DETECTORS
from .hidden import TOKENS
from .hrs_encoder import BACKBONES
from .llm import LANGUAGE_MODELS
from .projection import PROJECTIONS
from .registry import name_type
from .vision import VISION_TOWERS

# The settings that pick a part hold a name of its registry, checked against the live registry when
# a value is parsed (CLI) or a model is built (Python): one source, and a wrong value is refused with
# the allowed list, a part registered after import (a plug-in, a test) included.
VisionKind = name_type(VISION_TOWERS, "VisionKind", __name__)
SpatialEncoder = name_type(BACKBONES, "SpatialEncoder", __name__)
ProjectionType = name_type(PROJECTIONS, "ProjectionType", __name__)
LLMKind = name_type(LANGUAGE_MODELS, "LLMKind", __name__)
DetectorType = name_type(DETECTORS, "DetectorType", __name__)
DetectorToken = name_type(TOKENS, "DetectorToken", __name__)
# (settings class, field) -> the registry that holds its values
REGISTRY_FIELDS = {("VisionSettings", "kind"): VISION_TOWERS, ("SpatialSettings", "encoder"): BACKBONES,
                   ("ProjectionSettings", "type"): PROJECTIONS, ("LLMSettings", "kind"): LANGUAGE_MODELS,
                   ("DetectorSettings", "type"): DETECTORS, ("DetectorSettings", "token"): TOKENS}


@dataclass
class VisionSettings:
    kind: VisionKind = "clip"                   # a VISION_TOWERS name (vision.py)
    pretrained: str | None = None               # local directory for from_pretrained
    config: dict | None = None                  # kwargs of a random CLIPVisionConfig / Blip2VisionConfig
    num_frames: int = 5                         # L frames per clip (must match the data's num_frames)
    st_adapter: bool = True                     # false: image only, the last frame ("w/o ST")
    st_adapter_blocks: list[int] | None = None  # null: every block
    st_adapter_dim: int = 384                   # bottleneck width r (official ST-Adapter: 384)
    st_kernel_t: int = 3                        # temporal kernel of the depth-wise Conv3d
    pool_tokens: int | None = None              # visual tokens per frame to the LLM (square; null = all)
    input_size: int | None = None               # frame size the ViT runs at (null: its own; else interpolated)
    gradient_checkpointing: bool = False        # recompute the frozen ViT blocks in backward (memory for time)
    video: bool | None = None                   # every frame through the ViT; null: iff st_adapter (true alone: Video-LLaMA)

    def __post_init__(self):
        check_range("vision.num_frames", self.num_frames, 1)
        check_range("vision.input_size", self.input_size, 1, optional=True)
        check_range("vision.pool_tokens", self.pool_tokens, 1, optional=True)


@dataclass
class SpatialSettings:
    enabled: bool = True                        # the spatial perception stream ("+SPS"); off builds nothing
    encoder: SpatialEncoder = "hrs_resnet"      # a BACKBONES name (hrs_encoder.py)
    pretrained: str | None = None
    config: dict | None = None                  # kwargs of the backbone's random config (its spec's `config`)
    num_scales: int = 3                         # 1 | 2 | 3 (the finest first: I_1, I_1+I_2, all)
    dim: int = 256                              # width of the spatial tokens I
    num_p_adapters: int = 3                     # 0..4 (0 = "w/o P"), placed uniformly over the ViT blocks
    p_adapter_blocks: list[int] | None = None   # explicit block indices (overrides num_p_adapters)
    alpha_gate: bool = True                     # false: "w/o alpha", ungated add
    num_heads: int = 8

    def __post_init__(self):
        check_range("spatial.num_p_adapters", self.num_p_adapters, 0)
        check_range("spatial.dim", self.dim, 1)


@dataclass
class ProjectionSettings:
    type: ProjectionType = "linear"             # a PROJECTIONS name (projection.py)
    num_query_tokens: int = 32
    config: dict | None = None                  # kwargs of a random Blip2QFormerConfig (InstructBlipQFormerConfig)
    pretrained: str | None = None               # the Q-Former types: a converted Q-Former folder
    frozen: bool | None = None                  # Q-Former + query tokens frozen; null: iff pretrained (MiniGPT-4)
    instruction_aware: bool = False             # InstructBLIP: the Q-Former reads the prompt (its own tokenizer)
    load_proj: bool = True                      # qformer: start the linear map from the folder's (llama_proj)
    proj_pretrained: str | None = None          # an aligned linear map to the LLM given apart (linear: stage 0's)
    instruct_pretrained: str | None = None      # instruction_aware: InstructBLIP's converted Q-Former folder
    video_pretrained: str | None = None         # video_qformer: converted video Q-Former dir (Video-LLaMA)
    video_config: dict | None = None            # video_qformer: kwargs of its random Blip2QFormerConfig
    num_video_query_tokens: int = 32


@dataclass
class LLMSettings:
    kind: LLMKind = "causal_lm"                 # a LANGUAGE_MODELS name (llm.py)
    pretrained: str | None = None
    config: dict | None = None                  # kwargs of a random AutoConfig (model_type, sizes)
    tokenizer: str | None = None                # local path; null: pretrained's, else the built-in one
    training: Literal["frozen", "lora"] = "frozen"  # text_decoder always trains fully
    lora_r: int = 16                            # Table training: 8.39M on Vicuna-7B (docs/paper_scale.md)
    lora_alpha: int = 32
    lora_dropout: float = 0.05
    lora_target_modules: list[str] = field(default_factory=lambda: ["q_proj", "v_proj"])
    dtype: str | None = None                    # e.g. bfloat16 for a 7B LLM on GPU


@dataclass
class DetectorSettings:
    type: DetectorType = "query_aware"          # a DETECTORS name (detector.py)
    source: Literal["auto", "hrs", "visual_tokens"] = "auto"
    token: DetectorToken = "answer_end"         # where H is read: a TOKENS name (hidden.py; answer_end: the answer's eos)
    dim: int = 256
    num_heads: int = 8
    box_loss: Literal["per_scale", "weighted"] = "per_scale"
    num_bins: int = 1000                        # llm_vocab: <bin_0> ... <bin_{K-1}>
    reference: bool = False                     # box centre relative to the attention's reference point (not in the paper)


@dataclass
class LossSettings:
    lambda_det: float = 2.0
    # joint (Eq. 6) | one task of Table joint's "independent" row: L_cap alone | lambda_det * L_det alone
    mode: Literal["joint", "caption_only", "detection_only"] = "joint"
    # {term: w_k} over the detector head's defaults (its spec's loss_weights): L = L_cap + lambda_det sum_k w_k L_k
    weights: dict[str, float] | None = None
    giou_weight: float = 0.0                    # = weights.loss_giou (kept for the configs that set it; 0: the paper)

    def __post_init__(self):   # a negative weight trains the detector backwards (gradient ascent)
        check_range("loss.lambda_det", self.lambda_det, 0)
        check_range("loss.giou_weight", self.giou_weight, 0)


@dataclass
class OptimSettings:
    lr_mllm: float = 1e-4                       # ST-Adapters, projection, LoRA / new tokens / decoder
    lr_spatial: float = 4e-4                    # HRS encoder, P-Adapters, detector head
    weight_decay: float = 0.05
    betas: tuple[float, float] = (0.9, 0.999)
    scheduler: Literal["cosine", "constant"] = "cosine"
    warmup_steps: int = 0
    min_lr_ratio: float = 0.0
    max_steps: int | None = None                # null: trainer.estimated_stepping_batches

    def __post_init__(self):   # a learning rate <= 0 trains backwards or not at all (AdamW checks only its default)
        check_range("optim.lr_mllm", self.lr_mllm, 0, strict=True)
        check_range("optim.lr_spatial", self.lr_spatial, 0, strict=True)
        check_range("optim.weight_decay", self.weight_decay, 0)
        check_range("optim.warmup_steps", self.warmup_steps, 0)
        check_range("optim.min_lr_ratio", self.min_lr_ratio, 0)
        check_range("optim.max_steps", self.max_steps, 1, optional=True)
        for i, b in enumerate(self.betas):
            check_range(f"optim.betas[{i}]", b, 0)
            if b >= 1:
                raise ValueError(f"optim.betas[{i}] must be < 1, got {b!r}")


@dataclass
class GenerationSettings:
    # null: max_caption_tokens + the box sentence's length under the model's tokenizer (llm_numeric,
    # llm_vocab), so that no row's answer is cut (diagnostics/answer_lengths.py has the measurements)
    max_new_tokens: int | None = None
    max_caption_tokens: int = 72                # the longest DRAMA-ROLISP caption: 56 (+25 %), Llama-like tokens
    num_beams: int = 1                          # greedy by default
    do_sample: bool = False
    repetition_penalty: float = 1.0


@dataclass
class PromptSettings:
    text: str = DEFAULT_PROMPT
    template: str = DEFAULT_TEMPLATE              # a chat template's name (hilmd.text.CHAT_TEMPLATES: minigpt4, llava15) or a format string
    max_answer_tokens: int | None = None


@dataclass
class EvaluationSettings:
    metrics: list[str] | None = None            # null: bleu, meteor, rouge_l, cider, iou, parts (hilmd.evaluation)
    size_bins: tuple[float, float] = (0.001024, 0.009216)  # normalized-area thresholds small | medium | large
