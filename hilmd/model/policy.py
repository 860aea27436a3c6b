"""Which parameters train, in which optimizer group, and which part each belongs to: one table.

``PARTS`` maps a parameter's name (its prefix) to its part (the name ``parameter_counts`` and the
provenance record use), the stream the objective must reach for it to get a gradient, and its
optimizer group (``mllm``: lr_mllm, ``spatial``: lr_spatial, None: frozen). ``ParameterPolicy``
reads that table for a built ``HiLMD``; everything it does not declare trainable is frozen
(``requires_grad=False``, kept in eval mode). A parameter no prefix matches is an error, so a new
module must get a row here.

What ``loss.mode``'s objective reaches (the parts it cannot reach are frozen, so that every
trainable parameter gets a gradient: DDP runs without the unused-parameter search). ``joint``:
everything. ``caption_only`` (L_cap): not the detector (never run in training), not the HRS encoder
without P-Adapters (it feeds only the detector). ``detection_only`` (L_det): the detector; what
produced H (the LLM, Z_v, so the projection, the adapters and, through the P-Adapters, the HRS
encoder) when the head reads H; Z_v's makers when it attends Z_v; the HRS encoder when it attends
I; never the LLM's output head (L_cap's alone: H is read before it).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

from torch import nn


@dataclass(frozen=True)
class PartRule:
    prefix: str
    part: str | Callable[[str], str]          # its name (or a function of the parameter name)
    reach: str                                # "hrs" | "visual" | "detector" | "llm": what must get L's gradient
    group: str | None | Callable[[ParameterPolicy, str], str | None]


def _llm_part(name: str) -> str:
    return "lora" if "lora_" in name else "llm"


def _projection_group(policy: ParameterPolicy, name: str) -> str | None:
    # the projection says what of it trains (MiniGPT-4: not its Q-Former)
    return "mllm" if policy.model.projection.trainable(name[len("projection."):]) else None


def _added_group(policy: ParameterPolicy, name: str) -> str | None:
    llm = policy.model.llm
    return "mllm" if llm.training_mode == "full" or policy.model.det_spec.trains_added_tokens else None


def _llm_group(policy: ParameterPolicy, name: str) -> str | None:
    mode = policy.model.llm.training_mode
    return "mllm" if mode == "full" or (mode == "lora" and "lora_" in name) else None


PARTS: tuple[PartRule, ...] = (   # the first rule whose prefix matches
    PartRule("spatial_encoder.", "hrs_encoder", "hrs", "spatial"),
    PartRule("vision.p_adapters.", "p_adapters", "visual", "spatial"),
    PartRule("vision.st_adapters.", "st_adapters", "visual", "mllm"),
    PartRule("vision.vit.", "vision", "visual", None),
    PartRule("detector.", "detector", "detector", "spatial"),
    PartRule("projection.", "projection", "visual", _projection_group),
    PartRule("llm.added.", "added_tokens", "llm", _added_group),
    PartRule("llm.", _llm_part, "llm", _llm_group),
)


class ParameterPolicy:
    """The table ``PARTS`` applied to a built model (``HiLMD``: its parts, ``criterion``,
    ``det_spec``, ``detector_source``)."""

    def __init__(self, model: nn.Module):
        self.model = model
        self._head_names: set[str] | None = None

    @staticmethod
    def rule(name: str) -> PartRule:
        for r in PARTS:
            if name.startswith(r.prefix):
                return r
        raise KeyError(f"parameter {name!r} is not declared trainable or frozen (hilmd.model.policy.PARTS)")

    def part(self, name: str) -> str:
        r = self.rule(name)
        return r.part(name) if callable(r.part) else r.part

    def group(self, name: str) -> str | None:
        """The optimizer group of a parameter ('mllm' | 'spatial'), or None when it is frozen."""
        r = self.rule(name)
        if not self.reaches(name, r):
            return None
        return r.group(self, name) if callable(r.group) else r.group

    def reaches(self, name: str, rule: PartRule | None = None) -> bool:
        """Whether the gradient of ``loss.mode``'s objective can reach parameter ``name``."""
        m = self.model
        c = m.criterion
        if c.mode == "joint":
            return True
        r = rule or self.rule(name)
        det = m.detector
        det_on = c.trains_detector and det is not None
        feats = m.det_spec.uses_features if det_on else False
        query = det.uses_query if det_on else False
        reaches_zv = c.trains_caption or query or (feats and m.detector_source == "visual_tokens")
        if r.reach == "detector":
            return det_on
        if r.reach == "hrs":
            return (reaches_zv and m.vision.p_adapters is not None) or (feats and m.detector_source == "hrs")
        if r.reach == "visual":
            return reaches_zv
        if name in self.output_head_names():   # llm
            return c.trains_caption
        return c.trains_caption or query

    def output_head_names(self) -> set[str]:
        """The parameters of the LLM's output head (the added tokens' rows included) that the input
        embeddings do not share: the ones only L_cap reaches."""
        if self._head_names is None:
            llm = self.model.llm
            ids = {id(p) for p in llm.model.get_output_embeddings().parameters()}
            if llm.added is not None:
                ids.add(id(llm.added.head))
            ids -= {id(p) for p in llm.model.get_input_embeddings().parameters()}
            self._head_names = {f"llm.{n}" for n, p in llm.named_parameters() if id(p) in ids}
        return self._head_names

    def declare(self) -> None:
        """``requires_grad`` of every parameter of the model from its group."""
        for name, p in self.model.named_parameters():
            p.requires_grad_(self.group(name) is not None)

    def groups(self) -> dict[str, list[tuple[str, nn.Parameter]]]:
        out: dict[str, list[tuple[str, nn.Parameter]]] = {"mllm": [], "spatial": []}
        for name, p in self.model.named_parameters():
            g = self.group(name)
            if g is not None:
                out[g].append((name, p))
        return out

    def frozen_modules(self) -> list[nn.Module]:
        """Modules whose weights never train: kept in eval mode (no dropout, fixed statistics)."""
        m = self.model
        mods: list[nn.Module] = [m.vision.vit, *m.projection.frozen_modules()]
        if m.llm.training_mode != "full":
            mods.append(m.llm.model)
        for part in (m.spatial_encoder, m.detector):   # frozen by loss.mode (reaches)
            if part is not None and not any(p.requires_grad for p in part.parameters()):
                mods.append(part)   # (BatchNorm statistics of a frozen HRS encoder stay its initial ones)
        return mods
