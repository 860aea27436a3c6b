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


def normalize_annotations(annotations) -> list[dict]:
    """``[{"id", "captions": [str, ...], "boxes": box | None}]`` from annotation dicts (the official
    ROLISP file's dicts, or the whole file dict with an ``annotations`` list)."""
    if isinstance(annotations, Mapping) and "annotations" in annotations:
        annotations = annotations["annotations"]
    if not isinstance(annotations, Sequence) or isinstance(annotations, (str, bytes)):
        raise ValueError(f"annotations must be a list of objects, got {type(annotations).__name__}")
    out, seen = [], set()
    for k, a in enumerate(annotations):
        if not isinstance(a, Mapping):
            raise ValueError(f"annotation #{k} is not an object {{id, caption, boxes}}: {a!r}"[:200])
        if "id" not in a:
            raise ValueError(f"annotation #{k} has no 'id': {a!r}"[:200])
        try:
            i = _plain_id(a["id"])
        except ValueError as e:
            raise ValueError(f"annotation #{k}: {e}") from None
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
    if not isinstance(predictions, Sequence) or isinstance(predictions, (str, bytes)):
        raise ValueError(f"predictions must be a list of objects, got {type(predictions).__name__}")
    for k, p in enumerate(predictions):
        if not isinstance(p, Mapping):
            raise ValueError(f"prediction #{k} is not an object {{id, image_id, caption, boxes}}: {p!r}"[:200])
        if "id" not in p:
            raise ValueError(f"prediction #{k} has no 'id': {p!r}"[:200])
        try:
            i = _plain_id(p["id"])
        except ValueError as e:
            raise ValueError(f"prediction #{k}: {e}") from None
        if i not in known:
            raise ValueError(f"prediction for unknown annotation id {i!r}")
        if i in by_id:
            raise ValueError(f"duplicate prediction for annotation id {i!r}")
        by_id[i] = p
    return [by_id.get(a["id"]) for a in anns]
