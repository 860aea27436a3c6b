"""Hugging Face-native MLLMs as bases: one release folder, loaded as shipped, split into HiLM-D's parts.

A base such as LLaVA-1.5 (``LlavaForConditionalGeneration``) ships its vision tower, its projector
and its LLM in ONE folder, loaded with ``from_pretrained(folder)``. It plugs into HiLM-D as entries
of the parts' registries, one per part, all reading that one load:

* ``llm.kind: <base>`` (``llm.LANGUAGE_MODELS``) reads the folder (``llm.pretrained``), or builds
  the release at random from ``llm.config`` (the release's config as a dict: ``text_config``,
  ``vision_config`` and its top-level keys), keeps the text half as the ``LanguageModel`` and hands
  the rest over as a :class:`Release` (``LanguageModel.release``);
* ``vision.kind: <base>`` (``vision.VISION_TOWERS``, an entry with ``from_release``) takes the
  release's vision tower (``vision.pretrained`` / ``vision.config`` must be null: they would name a
  second tower);
* ``projection.type: <base>_...`` (``projection.PROJECTIONS``) takes the release's projector
  (``ProjectionInputs.release``).

``HiLMD`` builds the LLM first and passes its ``release`` to the vision and projection factories;
each part is taken once (:meth:`Release.take`), so one release never feeds two models. The base's
chat template is a named template of ``hilmd.text.CHAT_TEMPLATES`` (``prompt.template``), which also
names the token that ends the answer (where ``detector.token: answer_end`` reads H).

Bases: ``llava`` (``llava.py``), ``qwen2_5_vl`` (``qwen2_5_vl.py``: its own temporal stream, ``VisionTower.stream``).
"""

from __future__ import annotations

from dataclasses import dataclass, field

from torch import nn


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


from . import llava, qwen2_5_vl  # noqa: E402,F401  (register the bases' parts)
