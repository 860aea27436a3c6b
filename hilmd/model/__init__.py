"""HiLM-D's model (paper Section 3): one file per term, assembled by the LightningModule ``HiLMD``."""

from .hilmd import HiLMD
from .settings import (
    DetectorSettings,
    GenerationSettings,
    LLMSettings,
    LossSettings,
    OptimSettings,
    ProjectionSettings,
    PromptSettings,
    SpatialSettings,
    VisionSettings,
)

__all__ = [
    "HiLMD", "VisionSettings", "SpatialSettings", "ProjectionSettings", "LLMSettings", "DetectorSettings",
    "LossSettings", "OptimSettings", "GenerationSettings", "PromptSettings",
]
