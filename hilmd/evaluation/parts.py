"""The ROLISP caption, part by part: is each of its three sentences right?

A ROLISP answer is three sentences: the risk object and what it does, the ego car's intention and
the suggestion. BLEU and CIDEr score the words; most of them are the same fixed frame in every
caption, so a model that writes one plausible caption for every clip scores well on them (the tiny
scale's stage-0 model, untrained, has B4 50.7). This module asks the question the n-gram metrics
blur: how often is each sentence exactly right, against the accuracy of always writing the test
split's most frequent sentence, and how many of the generated captions are one and the same.

``part_accuracy(predictions, references)`` -> a dict of percentages (see its docstring);
``diagnostics/caption_accuracy.py`` prints it for trained runs, ``python -m hilmd.report`` puts a
table of it under each sweep (``parts_table``).
"""

from __future__ import annotations

import json
import re
from collections import Counter
from collections.abc import Mapping, Sequence
from pathlib import Path

PARTS = ("risk", "intention", "suggestion")
_SENTENCE_END = re.compile(r"(?<=\.)\s+")


def sentences(caption: str) -> list[str]:
    """The caption's sentences, lower-cased and whitespace-normalised (a box sentence appended by a
    numeric-box answer is a fourth sentence and is not scored)."""
    text = " ".join(caption.lower().split())
    return [s for s in _SENTENCE_END.split(text) if s]


def _object(sentence: str) -> str:
    """The risk sentence up to the object's name, e.g. 'there is blue van' of 'there is blue van
    cutting into the ego lane.': the first four words (colour and kind in the ROLISP language)."""
    return " ".join(sentence.split()[:4])


_GETTERS = {"risk": lambda s: s[0], "intention": lambda s: s[1], "suggestion": lambda s: s[2],
            "object": lambda s: _object(s[0]), "all": lambda s: tuple(s[:3])}


def caption_part(caption: str, part: str) -> str | tuple:
    """One scored part of a caption (``risk``, ``intention``, ``suggestion``, ``object`` or ``all``),
    as :func:`part_accuracy` compares it; a missing sentence is ''."""
    if part not in _GETTERS:
        raise ValueError(f"caption part must be one of {', '.join(_GETTERS)}, got {part!r}")
    return _GETTERS[part](sentences(caption) + [""] * 3)


def part_accuracy(predictions: Mapping[str, str], references: Mapping[str, str]) -> dict[str, float]:
    """Exact-match accuracy (%) of each part over the clips of ``references`` (id -> caption).

    Keys: ``risk``, ``intention``, ``suggestion`` (the whole sentence right), ``object`` (the risk
    sentence's first four words: the object's colour and kind), ``all`` (all three sentences),
    each with a ``<key>_prior`` twin (the accuracy of always writing the most frequent reference
    sentence, the floor a model must beat to be reading the clip), ``distinct`` (distinct generated
    captions, a count) and ``mode_share`` (% of the clips that got the most frequent generated
    caption). A clip without a prediction counts as wrong; ``missing`` counts them.
    """
    if not references:
        raise ValueError("part_accuracy: no reference captions")
    refs = {k: sentences(v) + [""] * 3 for k, v in references.items()}
    hyps = {k: sentences(predictions[k]) + [""] * 3 if k in predictions else [""] * 3 for k in references}
    n = len(refs)
    out: dict[str, float] = {}
    for key, get in _GETTERS.items():
        out[key] = 100.0 * sum(get(hyps[k]) == get(refs[k]) for k in refs) / n
        most = Counter(get(r) for r in refs.values()).most_common(1)[0][1]
        out[key + "_prior"] = 100.0 * most / n
    generated = Counter(" ".join(predictions[k].lower().split()) for k in references if k in predictions)
    out["distinct"] = float(len(generated))
    out["mode_share"] = 100.0 * (generated.most_common(1)[0][1] if generated else 0) / n
    out["missing"] = float(sum(k not in predictions for k in references))
    return out


def summarize(rows: Sequence[dict[str, float]]) -> dict[str, tuple[float, float]]:
    """Mean and population standard deviation of each key over runs (e.g. the seeds of a row)."""
    import numpy as np

    return {k: (float(np.mean([r[k] for r in rows])), float(np.std([r[k] for r in rows]))) for k in rows[0]}


COLUMNS = ("object", "risk", "intention", "suggestion")


def sweep_row(run: Path) -> str:
    """A sweep cell's row: its directory name without the seed and key (``ours-w-o-st-seed0-6fd8…``
    -> ``ours-w-o-st``); any other directory name is its own row."""
    return re.sub(r"-seed\d+-[0-9a-f]+$", "", Path(run).name)


def references_of(run: Path) -> Path:
    """The ROLISP test file a CLI run directory was tested on (its ``config.yaml``'s data block; a
    relative path there is relative to the project root, where the CLI runs)."""
    import yaml

    from hilmd.env import project_root

    data = yaml.safe_load((Path(run) / "config.yaml").read_text())["data"]["init_args"]
    root = Path(data["rolisp_dir"]) if data.get("rolisp_dir") else Path(data["drama_root"]) / "rolisp"
    return (root if root.is_absolute() else project_root() / root) / "test.json"


def matched_accuracy(anns: Sequence[dict], preds: Sequence[dict | None]) -> dict[str, float]:
    """``part_accuracy`` of a split as ``compute_metrics`` holds it: annotations normalised by
    ``normalize_annotations`` (the first reference caption counts) and their predictions matched by
    id by ``match_predictions`` (``None``: no prediction)."""
    return part_accuracy({i: p.get("caption", "") for i, p in enumerate(preds) if p is not None},
                         {i: a["captions"][0] for i, a in enumerate(anns)})


def run_accuracy(run: Path, references: Path | None = None) -> dict[str, float]:
    """``part_accuracy`` of one run directory's ``test_predictions.json`` against its test split,
    matched by id as ``compute_metrics`` matches them; a bad file is an error naming it."""
    from .matching import match_predictions, normalize_annotations

    ref_path = Path(references or references_of(run))
    pred_path = Path(run) / "test_predictions.json"
    try:
        anns = normalize_annotations(json.loads(ref_path.read_text()))
    except ValueError as e:
        raise ValueError(f"{ref_path}: {e}") from e
    try:
        preds = match_predictions(anns, json.loads(pred_path.read_text()))
    except ValueError as e:
        raise ValueError(f"{pred_path}: {e}") from e
    return matched_accuracy(anns, preds)


def parts_table(rows: Mapping[str, Sequence[dict[str, float]]]) -> str:
    """Markdown: one line per row label (mean ± std over its runs), under the prior's line."""
    first = next(iter(rows.values()))[0]
    head = "| Row | " + " | ".join(COLUMNS) + " | distinct captions | most frequent caption |"
    lines = [head, "|---" * (len(COLUMNS) + 3) + "|",
             "| *always the most frequent sentence* | "
             + " | ".join(f"{first[c + '_prior']:.1f}" for c in COLUMNS) + " | 1 | 100 % |"]
    for label, runs in rows.items():
        s = summarize(runs)
        lines.append(f"| {label} | " + " | ".join(f"{s[c][0]:.1f} ± {s[c][1]:.1f}" for c in COLUMNS)
                     + f" | {s['distinct'][0]:.0f} | {s['mode_share'][0]:.0f} % |")
    return "\n".join(lines)
