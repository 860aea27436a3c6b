"""Reading a user's JSON file: every failure names the file (and where in it), never a bare
``UnicodeDecodeError`` / ``JSONDecodeError`` / ``TypeError``."""

from __future__ import annotations

import json
from pathlib import Path


def read_text(path: str | Path, what: str, error: type[Exception] = ValueError) -> str:
    """The file as UTF-8 text; ``error`` naming the file on a read or decoding failure."""
    try:
        data = Path(path).read_bytes()
    except OSError as e:
        raise error(f"{path}: cannot read the {what}: {e.strerror or e}") from None
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as e:
        raise error(f"{path}: not UTF-8 text (byte {e.start}: {e.reason}); the {what} must be UTF-8") from None


def read_json(path: str | Path, what: str, error: type[Exception] = ValueError):
    """The parsed JSON of ``path`` (``what`` names the file's role in messages, e.g. "ROLISP file")."""
    text = read_text(path, what, error)
    try:
        return json.loads(text)
    except json.JSONDecodeError as e:
        raise error(f"{path}: malformed JSON at line {e.lineno} column {e.colno}: {e.msg}") from None


def read_json_lines(path: str | Path, what: str, error: type[Exception] = ValueError) -> list[tuple[int, str]]:
    """(line number, line) of the non-empty lines of a UTF-8 JSON-lines file."""
    return [(k + 1, line) for k, line in enumerate(read_text(path, what, error).splitlines()) if line.strip()]
