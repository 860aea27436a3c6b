"""DRAMA raw release -> DRAMA-ROLISP (the official split and format).

``python -m hilmd.data.drama build-rolisp --drama-root RAW --out DIR [--intention-map F]
[--suggestion-map F] [--paraphrases F] [--seed S]``

1. reads ``RAW/integrated_output_v2.json`` (a list of records, file order kept);
2. refuses a record without ``Risk`` (or not Yes / No) or whose ``s3_fileUrl`` leaves ``RAW/combined``
   (``..``), naming it; drops, in this order, records with ``Risk == "No"``, ``Caption`` ``"N/A"`` or empty, an empty
   ``geometry``, a missing keyframe ``RAW/combined/<rel>`` (``<rel>`` = what follows ``combined/``
   in ``s3_fileUrl``), and boxes of zero area after clipping; prints how many each filter dropped;
3. splits the rest sequentially: the first ``int(0.70 n)`` train, up to ``int(0.85 n)`` val, the
   rest test (16,960 -> 11,872 / 2,544 / 2,544 as in the official files);
4. writes ``DIR/{train,val,test}.json`` in the official ROLISP format (``hilmd.data.rolisp``) plus
   ``DIR/build_report.json`` (counts, mappings, seed). Per annotation: ``image_id`` = ``/<rel>``,
   ``width``/``height`` of the keyframe PNG, ``boxes`` = min/max over the geometry points (numbers
   or numeric strings, any corner order), clipped to the image, divided by (width, height), rounded
   to 3 decimals; ``caption`` = ``<risk>. The ego car <intention>. Please <suggestion>.`` with the
   risk sentence cleaned as in the official files (:func:`clean_risk_sentence`) and the intention /
   suggestion mapped from the raw answers (:data:`DEFAULT_INTENTIONS`, :data:`DEFAULT_SUGGESTIONS`,
   extended or overridden by ``--intention-map`` / ``--suggestion-map``: JSON ``{raw: phrase}``;
   raw answers are matched case- and whitespace-insensitively). A raw answer outside the mapping
   is an error naming the value and the record.

``--paraphrases F`` (the paper's 20 phrasings per answer): JSON ``{canonical phrase: [phrasing,
...]}``; each sample's intention and suggestion is replaced by one phrasing drawn with
``numpy.random.default_rng(seed)`` in file order. Phrases that the file does not list keep their
canonical text (reported). Without it, the official one-phrase-per-class captions come out.
"""

from __future__ import annotations

import argparse
import json
import os
import struct
import sys
from collections import Counter
from pathlib import Path

import numpy as np

from hilmd.data.rolisp import write_rolisp
from hilmd.jsonio import read_json

INTENTIONS = ("may move straight ahead", "may make a right turn", "may move to the left")
SUGGESTIONS = ("need to halt", "remain cautious of the identified risk object", "track the vehicle in front",
               "with care, navigate around the important object", "kindly give way", "begin to drive", "speed up")

# raw DRAMA answers -> ROLISP phrases (shared/data/README.md; the raw intention strings were not
# seen, so the common spellings are all accepted; (must) Stop -> need to halt is a guess there)
DEFAULT_INTENTIONS = {
    "straight": INTENTIONS[0], "go straight": INTENTIONS[0], "move straight": INTENTIONS[0],
    "turn right": INTENTIONS[1], "right turn": INTENTIONS[1], "right": INTENTIONS[1],
    "turn left": INTENTIONS[2], "left turn": INTENTIONS[2], "left": INTENTIONS[2],
}
DEFAULT_SUGGESTIONS = {
    "(must) stop": SUGGESTIONS[0],
    "slow down": SUGGESTIONS[0],
    "be aware or cautious (of the important object, in case it might effect in future but no direct influence)":
        SUGGESTIONS[1],
    "follow the vehicle ahead": SUGGESTIONS[2],
    "carefully manoeuvre (around the important object)": SUGGESTIONS[3],
    "yield": SUGGESTIONS[4],
    "start moving": SUGGESTIONS[5],
    "accelerate": SUGGESTIONS[6],
}
FILTERS = ("risk_no", "caption_na", "empty_geometry", "missing_keyframe", "zero_area_box")
K_INTENTION, K_SUGGESTION = "Intention of Ego-vehicle", "Suggestions (to the ego car)"


class DramaFormatError(ValueError):
    """A raw DRAMA record cannot be converted; the message names the record."""


def _norm(s: str) -> str:
    return " ".join(str(s).lower().split())


def clean_risk_sentence(text: str) -> str:
    """As the official files: lower-cased, punctuation removed (``orange-and-green`` ->
    ``orangeandgreen``), one-letter words and tokens containing digits dropped."""
    s = "".join(c for c in str(text).lower() if c.isalnum() or c.isspace())
    return " ".join(w for w in s.split() if len(w) > 1 and not any(c.isdigit() for c in w))


def rel_path(url: str) -> str:
    """The path relative to DRAMA's ``combined/`` folder of an s3 URL (or of a relative path)."""
    url = str(url)
    if "combined/" in url:
        return url.split("combined/", 1)[1].lstrip("/")
    return url.lstrip("/")


def path_inside(root: str | Path, rel: str, what: str = "path") -> Path:
    """``root / rel``, normalised; a ValueError when ``rel`` is absolute or its ``..`` leave ``root``.

    Every file named by an annotation or a raw record goes through here: a record must not make a
    loader read (or a builder stat) a file outside the data set's root."""
    rel = str(rel)
    base = os.path.normpath(str(root))
    if os.path.isabs(rel):
        raise ValueError(f"{what} {rel!r} is absolute; it must be relative to {base}")
    out = os.path.normpath(os.path.join(base, rel))
    if out != base and not out.startswith(base.rstrip(os.sep) + os.sep):
        raise ValueError(f"{what} {rel!r} leaves {base}")
    return Path(out)


def image_size(path: str | Path) -> tuple[int, int]:
    """(width, height) of an image; read from the PNG header when it is a PNG (no decoding)."""
    with open(path, "rb") as f:
        head = f.read(24)
    if head[:8] == b"\x89PNG\r\n\x1a\n" and head[12:16] == b"IHDR":
        w, h = struct.unpack(">II", head[16:24])
        return int(w), int(h)
    import cv2

    img = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if img is None:
        raise OSError(f"cannot read image {path}")
    return int(img.shape[1]), int(img.shape[0])


def parse_geometry(geometry, where: str) -> tuple[float, float, float, float]:
    """min/max over the corner points; points are [x, y] of numbers or numeric strings."""
    if any(isinstance(v, bool) for p in geometry if isinstance(p, (list, tuple)) for v in p):
        raise DramaFormatError(f"{where}: geometry {geometry!r} holds booleans, not coordinates")
    try:
        pts = np.array([[float(p[0]), float(p[1])] for p in geometry], dtype=float)
    except (TypeError, ValueError, IndexError, KeyError) as e:
        raise DramaFormatError(f"{where}: geometry {geometry!r} is not a list of [x, y] points ({e})") from e
    if not np.isfinite(pts).all():
        raise DramaFormatError(f"{where}: geometry {geometry!r} has non-finite values")
    return float(pts[:, 0].min()), float(pts[:, 1].min()), float(pts[:, 0].max()), float(pts[:, 1].max())


def normalize_box(box, width: int, height: int) -> list[float]:
    x1, y1, x2, y2 = box
    x1, x2 = (min(max(v, 0.0), width) for v in (x1, x2))
    y1, y2 = (min(max(v, 0.0), height) for v in (y1, y2))
    return [round(x1 / width, 3), round(y1 / height, 3), round(x2 / width, 3), round(y2 / height, 3)]


def load_mapping(defaults: dict, path: str | None, what: str) -> dict:
    m = {_norm(k): v for k, v in defaults.items()}
    if path:
        user = read_json(path, f"{what} mapping", DramaFormatError)
        if not isinstance(user, dict) or not all(isinstance(v, str) for v in user.values()):
            raise DramaFormatError(f"{path}: the {what} mapping must be a JSON object {{raw answer: phrase}}")
        m.update({_norm(k): v for k, v in user.items()})
    return m


def split_counts(n: int) -> tuple[int, int]:
    """End indices of train and val of the sequential 70/15/15 split."""
    return int(0.70 * n), int(0.85 * n)


def build_rolisp(drama_root: str | os.PathLike, out: str | os.PathLike, intention_map: str | None = None,
                 suggestion_map: str | None = None, paraphrases: str | None = None, seed: int = 0,
                 progress: bool = True, log=print) -> dict:
    """Build ``out/{train,val,test}.json``; returns the report (also written as build_report.json)."""
    from tqdm import tqdm

    root = Path(drama_root)
    src = root / "integrated_output_v2.json"
    records = read_json(src, "raw DRAMA annotation file", DramaFormatError)
    if not isinstance(records, list):
        raise DramaFormatError(f"{src}: expected a JSON list of records, got {type(records).__name__}")
    intentions = load_mapping(DEFAULT_INTENTIONS, intention_map, "intention")
    suggestions = load_mapping(DEFAULT_SUGGESTIONS, suggestion_map, "suggestion")
    para = None
    if paraphrases:
        para = read_json(paraphrases, "paraphrase file", DramaFormatError)
        if not isinstance(para, dict) or not all(isinstance(v, list) and v and all(isinstance(s, str) for s in v)
                                                 for v in para.values()):
            raise DramaFormatError(f"{paraphrases}: paraphrases must be a JSON object {{phrase: [phrasing, ...]}}")
    rng = np.random.default_rng(seed)
    dropped = Counter({k: 0 for k in FILTERS})
    kept = []
    for k, r in enumerate(tqdm(records, desc="DRAMA records", disable=not progress, file=sys.stderr)):
        if not isinstance(r, dict):
            raise DramaFormatError(f"{src}: record #{k} is not an object")
        where = f"{src}: record #{k} ({r.get('s3_fileUrl', '?')})"
        if _norm(r.get("Risk", "")) not in ("yes", "no"):
            raise DramaFormatError(f"{where}: 'Risk' must be \"Yes\" or \"No\", got "
                                   f"{r['Risk']!r}" if "Risk" in r else f"{where}: no 'Risk'")
        if _norm(r["Risk"]) == "no":
            dropped["risk_no"] += 1
            continue
        cap = r.get("Caption")
        if cap is None or _norm(cap) in ("n/a", ""):
            dropped["caption_na"] += 1
            continue
        geom = r.get("geometry")
        if not geom:
            dropped["empty_geometry"] += 1
            continue
        if "s3_fileUrl" not in r:
            raise DramaFormatError(f"{where}: no s3_fileUrl")
        rel = rel_path(r["s3_fileUrl"])
        try:
            img = path_inside(root / "combined", rel, "s3_fileUrl's keyframe")
        except ValueError as e:
            raise DramaFormatError(f"{where}: {e}") from e
        if not img.is_file():
            dropped["missing_keyframe"] += 1
            continue
        try:
            w, h = image_size(img)
        except OSError as e:
            raise DramaFormatError(f"{where}: unreadable keyframe {img}: {e}") from e
        box = normalize_box(parse_geometry(geom, where), w, h)
        if box[2] <= box[0] or box[3] <= box[1]:
            dropped["zero_area_box"] += 1
            continue
        risk = clean_risk_sentence(cap)
        if not risk:
            raise DramaFormatError(f"{where}: the caption {cap!r} is empty after cleaning")
        ri, rs = r.get(K_INTENTION), r.get(K_SUGGESTION)
        if _norm(ri) not in intentions:
            raise DramaFormatError(f"{where}: {K_INTENTION!r} value {ri!r} is not in the intention mapping "
                                   f"(known: {sorted(intentions)}); map it with --intention-map F")
        if _norm(rs) not in suggestions:
            raise DramaFormatError(f"{where}: {K_SUGGESTION!r} value {rs!r} is not in the suggestion mapping "
                                   f"(known: {sorted(suggestions)}); map it with --suggestion-map F")
        kept.append({"rel": rel, "risk": risk, "intention": intentions[_norm(ri)],
                     "suggestion": suggestions[_norm(rs)], "width": w, "height": h, "boxes": box})
    no_para = Counter()
    anns = []
    for s in kept:
        inten, sugg = s["intention"], s["suggestion"]
        if para is not None:
            for name in ("intention", "suggestion"):
                opts = para.get(s[name])
                if opts is None:
                    no_para[s[name]] += 1
                else:
                    val = opts[int(rng.integers(len(opts)))]
                    inten, sugg = (val, sugg) if name == "intention" else (inten, val)
        anns.append({"image_id": "/" + s["rel"], "caption": f"{s['risk']}. The ego car {inten}. Please {sugg}.",
                     "width": s["width"], "height": s["height"], "boxes": s["boxes"]})
    n = len(anns)
    a, b = split_counts(n)
    splits = {"train": anns[:a], "val": anns[a:b], "test": anns[b:]}
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    for name, part in splits.items():
        rows = [{"image_id": x["image_id"], "caption": x["caption"], "id": i, "width": x["width"],
                 "height": x["height"], "boxes": x["boxes"]} for i, x in enumerate(part)]
        write_rolisp(out / f"{name}.json", rows)
    report = {"records": len(records), "dropped": dict(dropped), "kept": n,
              "splits": {k: len(v) for k, v in splits.items()}, "seed": seed,
              "intention_map": intention_map, "suggestion_map": suggestion_map, "paraphrases": paraphrases,
              "phrases_without_paraphrases": dict(no_para)}
    tmp = out / ".build_report.json.tmp"
    tmp.write_text(json.dumps(report, indent=1))
    tmp.replace(out / "build_report.json")
    if log:
        log(f"{src}: {len(records)} records")
        for k in FILTERS:
            log(f"  dropped {dropped[k]:6d}  {k}")
        log(f"  kept    {n:6d}  -> train {a}, val {b - a}, test {n - b} ({out})")
        if no_para:
            log(f"  phrases without paraphrases (kept canonical): {dict(no_para)}")
    return report


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m hilmd.data.drama")
    sub = p.add_subparsers(dest="cmd", required=True)
    b = sub.add_parser("build-rolisp", help="raw DRAMA -> train/val/test.json in the official ROLISP format")
    b.add_argument("--drama-root", required=True)
    b.add_argument("--out", required=True)
    b.add_argument("--intention-map", help="JSON {raw intention: ROLISP phrase}, over the defaults")
    b.add_argument("--suggestion-map", help="JSON {raw suggestion: ROLISP phrase}, over the defaults")
    b.add_argument("--paraphrases", help="JSON {phrase: [phrasings]}: one drawn at random per sample")
    b.add_argument("--seed", type=int, default=0)
    b.add_argument("--no-progress", action="store_true")
    a = p.parse_args(argv)
    try:
        build_rolisp(a.drama_root, a.out, a.intention_map, a.suggestion_map, a.paraphrases, a.seed,
                     progress=not a.no_progress)
    except (DramaFormatError, OSError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
