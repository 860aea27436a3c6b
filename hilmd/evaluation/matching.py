"""Annotations and predictions matched by id: ``normalize_annotations`` reads the ROLISP
annotations (the official file's dicts or the whole file dict), ``match_predictions`` finds each
annotation's prediction. ``compute_metrics`` (``metrics``) and ``part_accuracy`` of a run
(``parts``) read a split through both."""

from __future__ import annotations

from collections.abc import Mapping, Sequence

from .detection import parse_box

__all__ = ["normalize_annotations", "match_predictions"]


def _plain_id(x):
    if hasattr(x, "item") and not isinstance(x, (str, bytes)):
        x = x.item()
    if isinstance(x, float) and x.is_integer():
        x = int(x)
    if not isinstance(x, (int, str)) or isinstance(x, bool):
        raise ValueError(f"ids must be int or str, got {x!r} ({type(x).__name__})")
    return x


def _records(items, what: str, fields: str):
    """(k, record, its id) for each record of the list ``items`` (``what``: "annotation" | "prediction"),
    each an object with an int / str ``id``; anything else is an error naming the record."""
    if not isinstance(items, Sequence) or isinstance(items, (str, bytes)):
        raise ValueError(f"{what}s must be a list of objects, got {type(items).__name__}")
    for k, rec in enumerate(items):
        if not isinstance(rec, Mapping):
            raise ValueError(f"{what} #{k} is not an object {{{fields}}}: {rec!r}"[:200])
        if "id" not in rec:
            raise ValueError(f"{what} #{k} has no 'id': {rec!r}"[:200])
        try:
            yield k, rec, _plain_id(rec["id"])
        except ValueError as e:
            raise ValueError(f"{what} #{k}: {e}") from None


def normalize_annotations(annotations) -> list[dict]:
    """``[{"id", "captions": [str, ...], "boxes": box | None}]`` from annotation dicts (the official
    ROLISP file's dicts, or the whole file dict with an ``annotations`` list)."""
    if isinstance(annotations, Mapping) and "annotations" in annotations:
        annotations = annotations["annotations"]
    out, seen = [], set()
    for _, a, i in _records(annotations, "annotation", "id, caption, boxes"):
        if i in seen:
            raise ValueError(f"duplicate annotation id {i!r}")
        seen.add(i)
        cap = a.get("caption", a.get("captions"))
        caps = [cap] if isinstance(cap, str) else cap
        if not isinstance(caps, (list, tuple)) or not caps or not all(isinstance(c, str) for c in caps):
            raise ValueError(f"annotation id {i!r}: caption must be a string or a non-empty list of strings")
        box = a.get("boxes", a.get("box"))
        out.append({"id": i, "captions": list(caps),
                    "boxes": None if box is None else parse_box(box, i, "annotation box")})
    if not out:
        raise ValueError("no annotations")
    return out


def match_predictions(anns: list[dict], predictions) -> list[dict | None]:
    """The prediction for each annotation (in annotation order), ``None`` where there is none.

    A prediction whose id is unknown, or a second prediction for the same id, is an error."""
    known = {a["id"] for a in anns}
    by_id: dict = {}
    for _, p, i in _records(predictions, "prediction", "id, image_id, caption, boxes"):
        if i not in known:
            raise ValueError(f"prediction for unknown annotation id {i!r}")
        if i in by_id:
            raise ValueError(f"duplicate prediction for annotation id {i!r}")
        by_id[i] = p
    return [by_id.get(a["id"]) for a in anns]
