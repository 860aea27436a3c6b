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

from . import llava, qwen2_5_vl  # noqa: F401  (register the bases' parts)
from .release import BASES, BaseSpec, Release, base_part, require_release

__all__ = ["BASES", "BaseSpec", "Release", "base_part", "require_release"]
