"""``compute_metrics``: a whole split scored at once, DESIGN §6's keys on the paper's scale; the
metric groups a caller may name; annotations and predictions matched by id."""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence

from .captions import CAPTION_METRICS, CaptionScorer, SpiceConfig, check_spice
from .detection import DEFAULT_SIZE_BINS, box_iou, check_size_bins, detection_metrics, parse_box

__all__ = [
    "compute_metrics", "normalize_annotations", "match_predictions", "CaptionScorer", "SpiceConfig",
    "DEFAULT_SIZE_BINS", "DEFAULT_METRICS", "METRIC_GROUPS", "box_iou", "resolve_metrics",
    "BOX_KEYS", "CAPTION_KEYS", "task_of_key",
]

# Metric groups a caller may name, and the keys each one writes.
METRIC_GROUPS: dict[str, tuple[str, ...]] = {
    "bleu": ("bleu1", "bleu2", "bleu3", "bleu4"),
    "meteor": ("meteor",),
    "rouge_l": ("rouge_l",),
    "cider": ("cider",),
    "spice": ("spice",),
    "iou": ("miou", "iou_s", "iou_m", "iou_l"),
    "llm_judge": ("llm_judge",),
    "semantic_sim": ("semantic_sim",),
    "trajectory": ("ade", "fde"),
    "parts": ("cap_object", "cap_risk", "cap_intention", "cap_suggestion", "cap_distinct"),
}
ALIASES = {
    "bleu4": "bleu", "bleu_4": "bleu", "rouge": "rouge_l", "miou": "iou", "detection": "iou",
    "judge": "llm_judge", "ade": "trajectory", "fde": "trajectory", "semantic": "semantic_sim",
    "caption_parts": "parts",
}
DEFAULT_METRICS = ("bleu", "meteor", "rouge_l", "cider", "iou", "parts")
# Which task a metrics key scores: the boxes (the iou group, the predictions without a box, the size
# bins the IoUs are binned by) or the captions (every other group: they all read the caption). A
# row composed of two separately trained models (Table joint's "independent": a sweep paper file's
# ``compose``) takes each task's keys from the model trained for it (``task_of_key``).
BOX_KEYS: tuple[str, ...] = (*METRIC_GROUPS["iou"], "n_no_box", "size_bins")
CAPTION_KEYS: tuple[str, ...] = tuple(k for g, keys in METRIC_GROUPS.items() if g != "iou" for k in keys)


def task_of_key(key: str) -> str | None:
    """``boxes`` | ``captions`` for a metrics key of one task, None for the others (``n``, ``metrics``...)."""
    return "boxes" if key in BOX_KEYS else "captions" if key in CAPTION_KEYS else None


CAPTIONS = ("bleu", "meteor", "rouge_l", "cider")


def resolve_metrics(metrics: Sequence[str] | str | None) -> list[str]:
    """Metric group names, aliases resolved, order kept; ``captions`` = the four caption metrics."""
    if metrics is None:
        return list(DEFAULT_METRICS)
    if isinstance(metrics, str):
        metrics = [m for m in metrics.replace(",", " ").split() if m]
    out: list[str] = []
    for m in metrics:
        m = m.strip().lower()
        names = CAPTIONS if m == "captions" else ((ALIASES.get(m, m),))
        for n in names:
            if n not in METRIC_GROUPS:
                raise ValueError(f"unknown metric {m!r}; known: {sorted(set(METRIC_GROUPS) | set(ALIASES) | {'captions'})}")
            if n not in out:
                out.append(n)
    if not out:
        raise ValueError("no metrics asked for")
    return out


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


def _json_float(x):
    if x is None:
        return None
    x = float(x)
    return x if math.isfinite(x) else None


def compute_metrics(annotations, predictions, metrics: Sequence[str] | None = None,
                    size_bins: tuple[float, float] = DEFAULT_SIZE_BINS, spice: SpiceConfig | None = None,
                    *, scorer: CaptionScorer | None = None, judge=None, semantic_model: str | None = None,
                    trajectory_steps: int = 6, trajectory_dt: float = 0.5) -> dict:
    """Score a whole split at once. Returns DESIGN §6 keys, ×100 (CIDEr ×100 too, as the paper prints it).

    - ``annotations``: dicts ``{"id", "caption": str | [str], "boxes": [x1,y1,x2,y2]}`` (official ROLISP
      dicts accepted as they are); ``predictions``: ``{"id", "image_id", "caption", "boxes"}``.
    - caption metrics: pycocoevalcap after its PTB tokenizer, each annotation its own key with its own
      reference(s), the whole split in one scorer call. An annotation without a prediction is scored
      with an empty caption (and IoU 0); their number is ``n_missing``.
    - ``iou``: ``miou``, ``iou_s/m/l`` by the ground-truth box's normalized area (``size_bins``); a
      prediction whose ``boxes`` is ``None`` (or missing) has IoU 0 (``n_no_box`` counts them).
    - ``spice`` needs ``spice`` (or the env vars of ``SpiceConfig.from_env``), else it is an error.
    - ``llm_judge`` (0–5, the paper's scale, not ×100): see ``hilmd.evaluation.judge``; ``judge`` is a
      ``JudgeConfig`` (default from the environment).
    - ``semantic_sim``: mean cosine ×100 of sentence embeddings (``hilmd.evaluation.semantic``).
    - ``parts``: exact-match accuracy (%) of the caption's risk sentence, its object (colour and
      kind), intention and suggestion sentences against the first reference, and the number of
      distinct generated captions (``hilmd.evaluation.parts``; a missing prediction is wrong).
    - ``trajectory``: ADE/FDE/L2 (metres) of waypoints parsed from the captions
      (``hilmd.evaluation.trajectory``), ``trajectory_steps`` waypoints every ``trajectory_dt`` s.
    - ``scorer``: a ``CaptionScorer`` to reuse (its METEOR process survives the call); default: one
      made and closed here.
    """
    groups = resolve_metrics(metrics)
    if "spice" in groups:
        spice = check_spice(spice if spice is not None else SpiceConfig.from_env())
    anns = normalize_annotations(annotations)
    preds = match_predictions(anns, predictions)

    hyps: list[str] = []
    boxes: list = []
    n_no_box = 0
    for a, p in zip(anns, preds):
        if p is None:
            hyps.append("")
            boxes.append(None)
            continue
        cap = p.get("caption", "")
        if not isinstance(cap, str):
            raise ValueError(f"prediction id {a['id']!r}: caption must be a string, got {type(cap).__name__}")
        hyps.append(cap)
        b = p.get("boxes", p.get("box"))
        if b is None:
            n_no_box += 1
            boxes.append(None)
        else:
            boxes.append(parse_box(b, a["id"], "predicted box"))
    refs = [a["captions"] for a in anns]

    out: dict = {}
    cap_groups = [g for g in groups if g in CAPTION_METRICS]
    if cap_groups:
        own = scorer is None
        sc = CaptionScorer() if own else scorer
        try:
            raw = sc.score(refs, hyps, cap_groups, spice=spice)
        finally:
            if own:
                sc.close()
        out.update({k: 100.0 * v for k, v in raw.items()})
    if "iou" in groups:
        missing_gt = [a["id"] for a in anns if a["boxes"] is None]
        if missing_gt:
            raise ValueError(f"iou asked for but {len(missing_gt)} annotations have no box (e.g. id {missing_gt[0]!r})")
        out.update(detection_metrics([a["boxes"] for a in anns], boxes, check_size_bins(size_bins)))
    if "llm_judge" in groups:
        from .judge import JudgeConfig, judge_scores

        cfg = judge if judge is not None else JudgeConfig.from_env()
        out.update(judge_scores(hyps, [r[0] for r in refs], cfg, missing=[p is None for p in preds]))
    if "semantic_sim" in groups:
        from .semantic import semantic_similarity

        out["semantic_sim"] = semantic_similarity(hyps, refs, model_dir=semantic_model)
    if "parts" in groups:
        from .parts import matched_accuracy

        acc = matched_accuracy(anns, preds)
        out.update({f"cap_{k}": acc[k] for k in ("object", "risk", "intention", "suggestion", "distinct")})
    if "trajectory" in groups:
        from .trajectory import trajectory_metrics

        out.update(trajectory_metrics(hyps, [r[0] for r in refs], num_steps=trajectory_steps, dt=trajectory_dt))

    out = {k: (_json_float(v) if isinstance(v, float) else v) for k, v in out.items()}
    out["n"] = len(anns)
    out["n_missing"] = sum(p is None for p in preds)
    if "iou" in groups:
        out["n_no_box"] = n_no_box
    out["metrics"] = groups
    return out
