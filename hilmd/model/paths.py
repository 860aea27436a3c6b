"""Local weight paths: ``$VAR`` / ``~`` expanded; nothing is ever fetched from a hub."""

from __future__ import annotations

import os


def local_path(path: str | None) -> str | None:
    """Expand ``$VAR`` / ``~`` in a weights path; paper-scale weights come from the environment."""
    if not path:
        return None
    out = os.path.expanduser(os.path.expandvars(path))
    if "$" in out:
        raise ValueError(f"weights path {path!r}: environment variable not set (got {out!r})")
    return out
