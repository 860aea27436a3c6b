"""The parts of a one-folder base between its LLM kind's load and the factories that take them."""

from __future__ import annotations

from dataclasses import dataclass, field

from torch import nn

from ..registry import Registry


@dataclass
class Release:
    """The parts of a one-folder base that its LLM kind did not keep, until a part's factory takes them."""

    base: str                         # the base's name ("llava"): the kinds that may take its parts
    source: str                       # the folder, or "random config" (error messages)
    config: object                    # the release's transformers config (LlavaConfig, ...)
    parts: dict[str, nn.Module] = field(default_factory=dict)   # "vision", "projection"

    def take(self, part: str, base: str, setting: str) -> nn.Module:
        """The release's ``part``, once. ``base``: the base the asking kind belongs to."""
        if self.base != base:
            raise ValueError(f"{setting}: {base}'s part needs llm.kind {base} (one release folder), "
                             f"but the LLM comes from {self.base}")
        if part not in self.parts:
            raise RuntimeError(f"{setting}: the {part} of {self.base} ({self.source}) was taken already")
        return self.parts.pop(part)


def require_release(release: Release | None, base: str, setting: str) -> Release:
    if release is None:
        raise ValueError(f"{setting}: {base} takes this part from the release folder that llm.kind {base} "
                         f"reads (llm.pretrained), but llm.kind is not {base}")
    return release


@dataclass(frozen=True)
class BaseSpec:
    """One one-folder base: ``parts``, the settings that pick its parts (``{group: {key: value}}``:
    ``llm.kind``, ``vision.kind``, ``projection.type``, ``prompt.template``; each an entry of its own
    registry that takes its part from the one release); ``smoke``, the settings over those that build
    a random release at the smoke scale's sizes from config dicts (no folder), for the tests that
    build every registered part. A part named in a base's ``parts`` builds only with the others."""

    parts: dict
    smoke: dict = field(default_factory=dict)

    def settings(self) -> dict:
        """``parts`` with ``smoke`` laid over them, group by group."""
        groups = {g: dict(v) for g, v in self.parts.items()}
        for g, v in self.smoke.items():
            groups[g] = {**groups.get(g, {}), **v}
        return groups

    def names(self, group: str, key: str) -> bool:
        return key in self.parts.get(group, {})


BASES: Registry[BaseSpec] = Registry("base", BaseSpec)


def base_part(group: str, key: str, name: str) -> str | None:
    """The base whose parts include ``<group>.<key> = name`` (None: a part that builds alone)."""
    for base, spec in BASES.items():
        if spec.parts.get(group, {}).get(key) == name:
            return base
    return None
