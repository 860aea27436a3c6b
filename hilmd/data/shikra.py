"""Shikra's referential-dialogue data (GPT4Gen RD, ``GPT4GEN_RD_BoxCoT_train.jsonl``) as batches.

One JSON object per line (``shared/data/README.md``): ``img_path``, ``boxes`` (pixel
``[xmin, ymin, xmax, ymax]``), ``question`` with phrase markers ``<ph_st>phrase<ph_ed>``,
``question_boxes_seq`` (per marked phrase, a list of indices into ``boxes``), ``answer``,
``cot_with_ans`` (the answer with markers), ``answer_boxes_seq``.

As Shikra does, the image is padded to a white square (centred) before boxes are normalized by the
square's side, and a marked phrase is written as ``phrase[0.120,0.340,0.560,0.780]`` (3 decimals,
``;`` between the boxes of one phrase). The sample:

* ``prompt``: the question with its boxes written in; ``caption``: ``cot_with_ans`` (or ``answer``,
  setting ``answer_field``) with its boxes written in;
* ``box``: the answer's first box (else the question's first); ``has_box`` false when neither has one;
* ``video``: L identical copies of the padded image at ``video_size`` (a still image has no
  motion; the temporal stream sees a static clip), ``hr``: the padded image at ``hr_size`` (448).

Shikra ships no RD test split: with only ``data_file``, its lines are split sequentially by
``split`` (default 0.8 / 0.1 / 0.1); ``val_file`` / ``test_file`` override that.
:func:`write_synthetic_rd` writes a small set in this format for tests.
"""

from __future__ import annotations

import json
import re
import sys
from pathlib import Path

import cv2
import numpy as np
import torch
from torch.utils.data import Dataset

from hilmd.data.datamodule import _ClipDataModule, _expand, bad_sample_flags, file_lock
from hilmd.data.drama import path_inside
from hilmd.data.frames import FrameError, resize, to_tensor
from hilmd.data.rolisp import RolispFormatError, Skipped

PH = re.compile(r"<ph_st>(.*?)<ph_ed>", re.S)
WHITE = (255, 255, 255)


def square_offset(w: int, h: int) -> tuple[int, int]:
    """(dx, dy) of the image inside its padded square (Shikra's expand2square: centred)."""
    return ((h - w) // 2, 0) if h > w else (0, (w - h) // 2)


def pad_to_square(img: np.ndarray, color=WHITE) -> np.ndarray:
    h, w = img.shape[:2]
    s = max(w, h)
    dx, dy = square_offset(w, h)
    out = np.empty((s, s, 3), np.uint8)
    out[:] = color
    out[dy:dy + h, dx:dx + w] = img
    return out


def normalize_box(box, w: int, h: int) -> list[float]:
    """A pixel box of a w×h image -> normalized in the padded square, clipped to [0, 1]."""
    dx, dy = square_offset(w, h)
    s = float(max(w, h))
    x1, y1, x2, y2 = (float(v) for v in box)
    return [min(max(v, 0.0), 1.0) for v in ((x1 + dx) / s, (y1 + dy) / s, (x2 + dx) / s, (y2 + dy) / s)]


def box_text(boxes: list[list[float]]) -> str:
    return "[" + ";".join(",".join(f"{v:.3f}" for v in b) for b in boxes) + "]"


def fill_boxes(text: str, boxes_seq, boxes: list[list[float]], where: str) -> str:
    """``<ph_st>phrase<ph_ed>`` -> ``phrase[x1,y1,x2,y2;...]`` with the phrase's boxes."""
    phrases = PH.findall(text)
    boxes_seq = boxes_seq or []
    if len(phrases) != len(boxes_seq):
        raise RolispFormatError(f"{where}: {len(phrases)} marked phrases but {len(boxes_seq)} box lists")
    it = iter(boxes_seq)

    def sub(m):
        idx = next(it)
        try:
            return m.group(1) + box_text([boxes[i] for i in idx])
        except (IndexError, TypeError) as e:
            raise RolispFormatError(f"{where}: box indices {idx!r} do not index the {len(boxes)} boxes") from e

    return PH.sub(sub, text)


def load_rd(path: Path, image_root: Path, on_bad_sample: str, skipped: Skipped, answer_field: str) -> list[dict]:
    from hilmd.jsonio import read_json_lines

    samples = []
    for n, line in read_json_lines(path, "Shikra-RD file", RolispFormatError):
        k, where = n - 1, f"{path}: line {n}"
        try:
            try:
                r = json.loads(line)
            except json.JSONDecodeError as e:
                raise RolispFormatError(f"{where}: malformed JSON ({e.msg})") from e
            if not isinstance(r, dict):
                raise RolispFormatError(f"{where}: expected a JSON object, got {type(r).__name__}")
            missing = [key for key in ("img_path", "boxes", "question", answer_field) if key not in r]
            if missing:
                raise RolispFormatError(f"{where}: lacks keys {missing}")
            try:
                img = path_inside(image_root, r["img_path"], "img_path")
            except (ValueError, TypeError) as e:
                raise RolispFormatError(f"{where}: {e}") from e
            if not img.is_file():
                raise FrameError(f"{where}: missing image {img}")
            hdr = cv2.imread(str(img))
            if hdr is None:
                raise FrameError(f"{where}: unreadable image {img}")
            h, w = hdr.shape[:2]
            boxes = []
            for b in r["boxes"]:
                if (not isinstance(b, list) or len(b) != 4
                        or not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in b)):
                    raise RolispFormatError(f"{where}: box {b!r} is not 4 numbers [x1, y1, x2, y2]")
                if not (b[2] > b[0] and b[3] > b[1]):
                    raise RolispFormatError(f"{where}: box {b} has zero area or is not [x1, y1, x2, y2]")
                boxes.append(normalize_box(b, w, h))
            q = fill_boxes(r["question"], r.get("question_boxes_seq"), boxes, where + " (question)")
            a_seq = r.get("answer_boxes_seq") if answer_field == "cot_with_ans" else None
            ans = fill_boxes(r[answer_field], a_seq, boxes, where + f" ({answer_field})") if a_seq is not None \
                else PH.sub(lambda m: m.group(1), r[answer_field])
            if not ans.strip():
                raise RolispFormatError(f"{where}: empty answer")
            first = [s[0] for s in (r.get("answer_boxes_seq") or []) + (r.get("question_boxes_seq") or []) if s]
            box = boxes[first[0]] if first else None
        except (RolispFormatError, FrameError) as e:
            if on_bad_sample == "error":
                raise
            skipped.add(type(e).__name__, str(e))
            continue
        samples.append({"id": r.get("id", k), "image_id": str(r["img_path"]), "image": img, "caption": ans,
                        "prompt": q, "box": box})
    return samples


class ImageDataset(Dataset):
    def __init__(self, samples, video_size, num_frames, hr_size, on_bad_sample):
        self.samples, self.video_size, self.num_frames = samples, video_size, num_frames
        self.hr_size, self.on_bad_sample = hr_size, on_bad_sample
        self.bad = bad_sample_flags(len(samples))

    def __len__(self):
        return len(self.samples)

    def __getitem__(self, i):
        s = self.samples[i]
        img = cv2.imread(str(s["image"]))
        if img is None:
            err = FrameError(f"unreadable image {s['image']} (sample {s['id']!r})")
            if self.on_bad_sample == "skip":
                import warnings

                if not self.bad[i]:
                    self.bad[i] = 1
                    warnings.warn(f"skipping sample: {err}", stacklevel=1)
                return None
            raise err
        sq = pad_to_square(img)
        v = to_tensor([resize(sq, self.video_size)]).expand(self.num_frames, -1, -1, -1).contiguous()
        box = s["box"]
        return {"video": v, "hr": to_tensor([resize(sq, self.hr_size)]),
                "box": torch.tensor(box if box is not None else [0.0] * 4, dtype=torch.float32),
                "has_box": box is not None, "id": s["id"], "image_id": s["image_id"], "caption": s["caption"],
                "prompt": s["prompt"]}


class ShikraRDDataModule(_ClipDataModule):
    """Shikra-RD (GPT4Gen referential dialogue) as batches of the contract (see module docstring).

    Args: data_file (jsonl), image_root (folder of ``img_path``; default: the jsonl's folder),
    val_file / test_file (optional), split (sequential fractions when only data_file is given),
    answer_field (``cot_with_ans`` | ``answer``), synthetic (``{"samples": N, "seed": S}``: when
    data_file does not exist, a synthetic RD set is written there), and the shared frame / loader
    settings (``hr_size`` defaults to 448 as in Shikra-RD).
    """

    def __init__(self, data_file: str, image_root: str | None = None, val_file: str | None = None,
                 test_file: str | None = None, split: tuple[float, float, float] = (0.8, 0.1, 0.1),
                 answer_field: str = "cot_with_ans", synthetic: dict | None = None, video_size: int = 224,
                 num_frames: int = 5, hr_size: int = 448, batch_size: int = 8, num_workers: int = 0,
                 on_bad_sample: str = "error", limit_train: int | None = None, limit_val: int | None = None,
                 limit_test: int | None = None, seed: int | None = None, shuffle: bool = True, pin_memory: bool = False,
                 eval_batch_size: int | None = None):
        super().__init__(video_size, num_frames, hr_size, "last", 1, batch_size, num_workers, on_bad_sample,
                         limit_train, limit_val, limit_test, None, seed, shuffle, pin_memory,
                         eval_batch_size=eval_batch_size)
        if answer_field not in ("cot_with_ans", "answer"):
            raise ValueError(f"answer_field must be cot_with_ans or answer, got {answer_field!r}")
        if abs(sum(split) - 1.0) > 1e-6:
            raise ValueError(f"split fractions must sum to 1, got {split}")
        self.data_file = _expand(data_file, "data_file")
        self.image_root = _expand(image_root, "image_root") if image_root else self.data_file.parent
        self.files = {"val": _expand(val_file, "val_file") if val_file else None,
                      "test": _expand(test_file, "test_file") if test_file else None}
        self.split, self.answer_field, self.synthetic = tuple(split), answer_field, synthetic

    def prepare_data(self) -> None:
        if self.data_file.is_file():
            return
        if self.synthetic is None:
            raise FileNotFoundError(f"{self.data_file} does not exist (set `synthetic` to write a synthetic RD set)")
        with file_lock(self.data_file.parent / f".{self.data_file.name}.lock"):
            if not self.data_file.is_file():
                write_synthetic_rd(self.data_file, self.image_root, **_int_settings(self.synthetic, ("samples", "seed")))

    def setup(self, stage: str | None = None) -> None:
        if not self.data_file.is_file():
            self.prepare_data()
        super().setup(stage)

    def make_dataset(self, samples):
        return ImageDataset(samples, self.loader.video_size, self.loader.num_frames, self.loader.hr_size,
                            self.on_bad_sample)

    def load_split(self, split: str, skipped: Skipped) -> list[dict]:
        if split != "train" and self.files[split] is not None:
            return load_rd(self.files[split], self.image_root, self.on_bad_sample, skipped, self.answer_field)
        if getattr(self, "_all", None) is None:
            self._all = load_rd(self.data_file, self.image_root, self.on_bad_sample, skipped, self.answer_field)
        if self.files["val"] is not None and self.files["test"] is not None:
            return self._all  # every line of data_file trains
        n = len(self._all)
        a, b = int(self.split[0] * n), int((self.split[0] + self.split[1]) * n)
        return {"train": self._all[:a], "val": self._all[a:b], "test": self._all[b:]}[split]


COLOR_NAMES = {"red": (40, 40, 220), "blue": (200, 80, 30), "green": (50, 170, 50), "yellow": (40, 210, 230)}
SHAPES = ("box", "circle")


def _int_settings(settings: dict, keys: tuple[str, ...], where: str = "data.init_args.synthetic") -> dict:
    """Integer settings, also when the command line gives them as strings; other keys are errors."""
    from hilmd.data.synthetic import setting_value

    unknown = sorted(set(settings) - set(keys))
    if unknown:
        raise ValueError(f"{where}: unknown setting(s) {', '.join(unknown)}; expected {', '.join(keys)}")
    return {k: setting_value(v, int, f"{where}.{k}") for k, v in settings.items()}


def write_synthetic_rd(path: str | Path, image_root: str | Path | None = None, samples: int = 20, seed: int = 0) -> Path:
    """A small RD set in Shikra's format: images of coloured shapes, questions about their relations."""
    path = Path(path)
    root = Path(image_root) if image_root else path.parent
    (root / "images").mkdir(parents=True, exist_ok=True)
    lines = []
    for i in range(samples):
        rng = np.random.default_rng([seed, i])
        w, h = (int(rng.integers(96, 160)), int(rng.integers(64, 96)))
        if rng.random() < 0.5:
            w, h = h, w
        img = np.full((h, w, 3), 200, np.uint8)
        objs = []
        names = list(COLOR_NAMES)
        for k in range(2):
            cname, shape = names[(i + 2 * k) % len(names)], SHAPES[(i + k) % 2]
            bw, bh = int(rng.integers(10, w // 2)), int(rng.integers(10, h // 2))
            x1 = int(rng.integers(0, w - bw)) if k == 0 else int(rng.integers(0, w - bw))
            y1 = int(rng.integers(0, h - bh))
            box = [x1, y1, x1 + bw, y1 + bh]
            if shape == "box":
                cv2.rectangle(img, (box[0], box[1]), (box[2] - 1, box[3] - 1), COLOR_NAMES[cname], -1)
            else:
                cv2.ellipse(img, ((box[0] + box[2]) // 2, (box[1] + box[3]) // 2), (bw // 2, bh // 2), 0, 0, 360,
                            COLOR_NAMES[cname], -1)
            objs.append((f"{cname} {shape}", box))
        rel = f"images/rd_{seed}_{i:05d}.png"
        cv2.imwrite(str(root / rel), img)
        (n0, b0), (n1, b1) = objs
        side = "left of" if (b1[0] + b1[2]) < (b0[0] + b0[2]) else "right of"
        lines.append({
            "id": i, "img_path": rel, "boxes": [b0, b1],
            "question": f"What is to the {side.split()[0]} side of the <ph_st>{n0}<ph_ed>?",
            "question_boxes_seq": [[0]],
            "answer": f"The {n1}.",
            "cot_with_ans": f"The <ph_st>{n1}<ph_ed> is {side} the <ph_st>{n0}<ph_ed>. So the answer is the {n1}.",
            "answer_boxes_seq": [[1], [0]],
        })
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.parent.mkdir(parents=True, exist_ok=True)
    tmp.write_text("".join(json.dumps(x) + "\n" for x in lines))
    tmp.replace(path)
    print(f"[ShikraRDDataModule] wrote {samples} synthetic RD samples to {path}", file=sys.stderr)
    return path
