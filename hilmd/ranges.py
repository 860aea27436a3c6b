"""Range checks of a setting's value, shared by the settings dataclasses (``hilmd.model.settings``)
and the CLI's check before anything is built (``hilmd.config_check``); it imports neither."""

from __future__ import annotations

import math


class ConfigError(ValueError):
    """A setting the run cannot start with; the message names its key."""


def _number(value) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def check_range(key: str, value, low: float, *, strict: bool = False, optional: bool = False) -> None:
    """``key`` (e.g. ``optim.lr_mllm``) holds a finite number >= low (> low when ``strict``); null too
    when ``optional`` (the string "None", jsonargparse's reading of ``null`` on a command line, as well)."""
    if optional and value in (None, "None"):
        return
    if not _number(value) or not math.isfinite(value) or (value <= low if strict else value < low):
        bound = f"> {low:g}" if strict else f">= {low:g}"
        raise ConfigError(f"{key} must be a finite number {bound}{' or null' if optional else ''}, got {value!r}")
