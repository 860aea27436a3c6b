"""Pictures of predictions: the box on the HR frame, the caption word-wrapped on a white band under it.

OpenCV only. Boxes are normalized ``[x1, y1, x2, y2]``; images are BGR ``uint8`` H×W×3 (a gray
H×W image is converted). The prediction is drawn in ``PRED_COLOR`` (red), the reference in
``REF_COLOR`` (green); the band lists "pred: ..." then "ref: ..." in the same colours.
"""

from __future__ import annotations

import json
import random
from collections.abc import Sequence
from pathlib import Path

import cv2
import numpy as np

PRED_COLOR = (0, 0, 255)  # BGR red
REF_COLOR = (0, 160, 0)  # BGR green
TEXT_COLOR = (0, 0, 0)
FONT = cv2.FONT_HERSHEY_SIMPLEX


def _to_bgr(image: np.ndarray) -> np.ndarray:
    img = np.asarray(image)
    if img.dtype != np.uint8:
        if np.issubdtype(img.dtype, np.floating) and img.size and img.max() <= 1.0:
            img = img * 255.0
        img = np.clip(img, 0, 255).astype(np.uint8)
    if img.ndim == 2:
        img = cv2.cvtColor(img, cv2.COLOR_GRAY2BGR)
    if img.ndim != 3 or img.shape[2] != 3:
        raise ValueError(f"image must be H×W×3 BGR (or H×W gray), got shape {img.shape}")
    return np.ascontiguousarray(img.copy())


def box_to_pixels(box, width: int, height: int) -> tuple[int, int, int, int]:
    x1, y1, x2, y2 = (float(v) for v in box)
    px = lambda v, n: int(round(min(max(v, 0.0), 1.0) * (n - 1)))  # noqa: E731
    return px(x1, width), px(y1, height), px(x2, width), px(y2, height)


def wrap_text(text: str, max_width: int, scale: float, thickness: int) -> list[str]:
    """Greedy word wrap so that each line is at most ``max_width`` pixels wide (a single over-long word
    is cut)."""
    lines: list[str] = []
    for para in (text or "").splitlines() or [""]:
        cur = ""
        for word in para.split():
            cand = f"{cur} {word}".strip()
            if cv2.getTextSize(cand, FONT, scale, thickness)[0][0] <= max_width or not cur:
                cur = cand
            else:
                lines.append(cur)
                cur = word
            while cv2.getTextSize(cur, FONT, scale, thickness)[0][0] > max_width and len(cur) > 1:
                cut = len(cur)
                while cut > 1 and cv2.getTextSize(cur[:cut], FONT, scale, thickness)[0][0] > max_width:
                    cut -= 1
                lines.append(cur[:cut])
                cur = cur[cut:]
        lines.append(cur)
    return lines


def draw_prediction(image_bgr: np.ndarray, box_pred, caption_pred: str | None, box_ref=None,
                    caption_ref: str | None = None, thickness: int | None = None) -> np.ndarray:
    """A new image: ``image_bgr`` with the boxes drawn, above a white band holding the caption(s).

    The output has the input's width; its height is the input's plus the band's (which grows with the
    number of wrapped lines). ``box_pred`` / ``box_ref`` may be ``None`` (not drawn)."""
    img = _to_bgr(image_bgr)
    h, w = img.shape[:2]
    t = thickness or max(2, round(min(h, w) / 250))
    for box, color in ((box_ref, REF_COLOR), (box_pred, PRED_COLOR)):  # prediction on top
        if box is not None:
            x1, y1, x2, y2 = box_to_pixels(box, w, h)
            cv2.rectangle(img, (x1, y1), (x2, y2), color, t, lineType=cv2.LINE_8)

    scale = max(0.4, w / 1600)
    ft = max(1, round(scale * 1.5))
    margin = max(6, round(10 * scale))
    line_h = cv2.getTextSize("Ag", FONT, scale, ft)[0][1] + round(12 * scale) + 2
    blocks = []
    if caption_pred is not None:
        blocks.append(("pred: " + caption_pred, PRED_COLOR if caption_ref is not None else TEXT_COLOR))
    if caption_ref is not None:
        blocks.append(("ref: " + caption_ref, REF_COLOR))
    lines = [(ln, c) for text, c in blocks for ln in wrap_text(text, w - 2 * margin, scale, ft)]
    band_h = 2 * margin + line_h * len(lines) if lines else 0
    band = np.full((band_h, w, 3), 255, np.uint8)
    for k, (ln, c) in enumerate(lines):
        y = margin + line_h * (k + 1) - round(6 * scale)
        cv2.putText(band, ln, (margin, y), FONT, scale, c, ft, cv2.LINE_AA)
    return np.concatenate([img, band], axis=0) if band_h else img


def save_prediction_grid(predictions: Sequence[dict], annotations: Sequence[dict], load_image, out_dir,
                         n: int = 16, seed: int = 0, max_width: int = 1000) -> list[Path]:
    """Draw ``n`` randomly sampled predictions (seeded) of a split and write them as PNGs.

    ``load_image(annotation) -> BGR array`` reads the HR frame (the caller knows the data layout).
    Writes ``<out_dir>/<id>.png`` (frames wider than ``max_width`` are downscaled first) and
    ``<out_dir>/index.json`` (id, files, captions, boxes); returns the PNG paths."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    anns = {a["id"]: a for a in (annotations["annotations"] if isinstance(annotations, dict) else annotations)}
    preds = [p for p in predictions if p["id"] in anns]
    sample = random.Random(seed).sample(preds, min(n, len(preds)))
    paths, index = [], []
    for p in sample:
        a = anns[p["id"]]
        img = _to_bgr(load_image(a))
        if img.shape[1] > max_width:
            f = max_width / img.shape[1]
            img = cv2.resize(img, (max_width, max(1, round(img.shape[0] * f))), interpolation=cv2.INTER_AREA)
        ref_cap = a["caption"] if isinstance(a["caption"], str) else a["caption"][0]
        pic = draw_prediction(img, p.get("boxes"), p.get("caption", ""), a.get("boxes"), ref_cap)
        safe = "".join(ch if ch.isalnum() or ch in "-_" else "_" for ch in str(p["id"]))
        path = out_dir / f"{safe}.png"
        if not cv2.imwrite(str(path), pic):
            raise OSError(f"could not write {path}")
        paths.append(path)
        index.append({"id": p["id"], "file": path.name, "caption": p.get("caption"), "boxes": p.get("boxes"),
                      "caption_ref": ref_cap, "boxes_ref": a.get("boxes")})
    (out_dir / "index.json").write_text(json.dumps(index, indent=1))
    return paths
