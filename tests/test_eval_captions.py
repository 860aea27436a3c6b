"""Caption metrics equal pycocoevalcap run directly (COCOEvalCap's recipe) on the same input, to 1e-6.

Two fixtures: hand-written ROLISP-style captions committed in tests/fixtures/eval_captions.json
(always runs), and 50 real captions of the official val.json in ../shared (skipped when absent),
with perturbed predictions (words dropped / swapped, intention or suggestion changed, truncated,
empty, missing). Java start-up dominates (METEOR ~9 s on 2 cores), so every comparison shares one
direct METEOR process and one CaptionScorer (module-scoped).
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from conftest import shared_path

from hilmd.evaluation import CaptionScorer, compute_metrics

OFFICIAL_VAL = shared_path("data", "drama-rolisp", "val.json")
FIXTURE = Path(__file__).parent / "fixtures" / "eval_captions.json"
KEYS = ("bleu1", "bleu2", "bleu3", "bleu4", "meteor", "rouge_l", "cider")

INTENTIONS = ("may move straight ahead", "may make a right turn", "may move to the left")
SUGGESTIONS = ("need to halt", "remain cautious of the identified risk object", "track the vehicle in front",
               "with care, navigate around the important object", "kindly give way", "begin to drive", "speed up")


def perturb(caption: str, k: int) -> str | None:
    """A deterministic perturbation of a real caption; ``None`` = no prediction for it."""
    words = caption.split()
    kind = k % 8
    if kind == 0:
        return caption
    if kind == 1:  # every 4th word dropped
        return " ".join(w for j, w in enumerate(words) if j % 4 != 3)
    if kind == 2:  # two words of the risk sentence swapped
        words[2], words[3] = words[3], words[2]
        return " ".join(words)
    if kind == 3:  # intention changed
        for j, it in enumerate(INTENTIONS):
            if it in caption:
                return caption.replace(it, INTENTIONS[(j + 1) % 3])
        return caption
    if kind == 4:  # suggestion changed
        for j, s in enumerate(SUGGESTIONS):
            if "Please " + s in caption:
                return caption.replace("Please " + s, "Please " + SUGGESTIONS[(j + 2) % 7])
        return caption
    if kind == 5:  # only the risk sentence
        return caption.split(". ")[0] + "."
    if kind == 6:
        return "" if k % 16 == 6 else caption.upper().replace(" THE ", " the  ")
    return None if k == 7 else " ".join(reversed(words))


def direct_pycocoevalcap(refs: dict, hyps: dict, meteor) -> dict:
    """COCOEvalCap.evaluate's steps, verbatim in spirit: tokenize gts and res, then each scorer."""
    from pycocoevalcap.bleu.bleu import Bleu
    from pycocoevalcap.cider.cider import Cider
    from pycocoevalcap.rouge.rouge import Rouge
    from pycocoevalcap.tokenizer.ptbtokenizer import PTBTokenizer

    tok = PTBTokenizer()
    gts = tok.tokenize({i: [{"caption": c} for c in rs] for i, rs in refs.items()})
    res = tok.tokenize({i: [{"caption": hyps[i]}] for i in refs})
    bleu, _ = Bleu(4).compute_score(gts, res, verbose=0)
    out = {f"bleu{k + 1}": b for k, b in enumerate(bleu)}
    out["meteor"] = meteor.compute_score(gts, res)[0]
    out["rouge_l"] = Rouge().compute_score(gts, res)[0]
    out["cider"] = Cider().compute_score(gts, res)[0]
    return out, gts, res


@pytest.fixture(scope="module")
def meteor():
    from pycocoevalcap.meteor.meteor import Meteor

    m = Meteor()
    yield m
    m.meteor_p.stdin.close()
    m.meteor_p.kill()
    m.meteor_p.wait()


@pytest.fixture(scope="module")
def scorer():
    with CaptionScorer(start=True) as s:  # both JVMs start now, their start-ups overlap
        yield s


def _refs_hyps(anns, preds):
    by_id = {p["id"]: p["caption"] for p in preds}
    refs = {a["id"]: ([a["caption"]] if isinstance(a["caption"], str) else a["caption"]) for a in anns}
    hyps = {a["id"]: by_id.get(a["id"], "") for a in anns}  # a missing prediction is an empty caption
    return refs, hyps


@pytest.fixture(scope="module")
def own_case(scorer, meteor):
    data = json.loads(FIXTURE.read_text())
    anns, preds = data["annotations"], data["predictions"]
    ours = compute_metrics(anns, preds, metrics=["captions"], scorer=scorer)
    direct, gts, res = direct_pycocoevalcap(*_refs_hyps(anns, preds), meteor)
    return ours, direct, gts, res, anns, preds


@pytest.fixture(scope="module")
def real_case(scorer, meteor):
    if not OFFICIAL_VAL.is_file():
        pytest.skip(f"{OFFICIAL_VAL} is absent (a clone without ../shared)")
    anns = json.loads(OFFICIAL_VAL.read_text())["annotations"][::51][:50]
    assert len(anns) == 50
    preds = [{"id": a["id"], "image_id": a["image_id"], "caption": perturb(a["caption"], k), "boxes": a["boxes"]}
             for k, a in enumerate(anns)]
    preds = [p for p in preds if p["caption"] is not None]
    ours = compute_metrics(anns, preds, metrics=["captions"], scorer=scorer)
    direct, gts, res = direct_pycocoevalcap(*_refs_hyps(anns, preds), meteor)
    return ours, direct, anns, preds


def _assert_equal(ours, direct):
    for k in KEYS:
        assert ours[k] == pytest.approx(100.0 * direct[k], abs=1e-6, rel=0), k
    # the perturbations make the scores non-trivial: a constant or identity bug cannot pass
    for k in KEYS:
        assert 1.0 < ours[k] < (1000.0 if k == "cider" else 100.0), (k, ours[k])


def test_own_fixture_equals_pycocoevalcap(own_case):
    ours, direct, *_ = own_case
    _assert_equal(ours, direct)
    assert ours["n"] == 16 and ours["n_missing"] == 1


@pytest.mark.shared
def test_real_rolisp_captions_equal_pycocoevalcap(real_case):
    ours, direct, anns, preds = real_case
    _assert_equal(ours, direct)
    assert ours["n"] == 50 and ours["n_missing"] == 1


def test_cider_uses_the_whole_split(own_case):
    """CIDEr's document frequencies come from the split: averaging over halves gives another number."""
    from pycocoevalcap.cider.cider import Cider

    ours, direct, gts, res, *_ = own_case
    ids = list(gts)
    halves = [ids[: len(ids) // 2], ids[len(ids) // 2:]]
    per_half = [Cider().compute_score({i: gts[i] for i in h}, {i: res[i] for i in h})[0] for h in halves]
    batch_mean = sum(p * len(h) for p, h in zip(per_half, halves)) / len(ids)
    assert abs(batch_mean - direct["cider"]) > 1e-3
    assert ours["cider"] == pytest.approx(100 * direct["cider"], abs=1e-6)


def test_identical_prediction_scores_full_bleu(scorer):
    anns = [{"id": 1, "caption": "there is red truck slowing down in the ego lane. The ego car may move straight "
                                 "ahead. Please need to halt.", "boxes": [0.1, 0.1, 0.2, 0.2]},
            {"id": 2, "caption": "there is traffic light that is red. The ego car may move straight ahead. "
                                 "Please need to halt.", "boxes": [0.1, 0.1, 0.2, 0.2]}]
    preds = [{"id": a["id"], "caption": a["caption"], "boxes": a["boxes"]} for a in anns]
    m = compute_metrics(anns, preds, metrics=["bleu", "rouge_l"], scorer=scorer)
    assert m["bleu4"] == pytest.approx(100.0, abs=1e-4)
    assert m["rouge_l"] == pytest.approx(100.0, abs=1e-9)


def test_line_breaks_in_a_caption_do_not_shift_later_captions(scorer):
    """pycocoevalcap pairs PTB output lines with inputs by position; a "\\r" would misalign them."""
    anns = [{"id": i, "caption": c, "boxes": [0, 0, 1, 1]}
            for i, c in enumerate(["there is red car ahead.", "there is bus on the left.", "there is cone."])]
    preds = [{"id": 0, "caption": "there is red\rcar ahead."}, {"id": 1, "caption": "there is bus on the left."},
             {"id": 2, "caption": "there is cone."}]
    m = compute_metrics(anns, preds, metrics=["rouge_l"], scorer=scorer)
    assert m["rouge_l"] == pytest.approx(100.0, abs=1e-9)


def test_scorer_close_stops_meteor():
    """close() ends METEOR's process (a stand-in here: the JVM's start-up costs ~9 s) and forgets it."""
    import subprocess
    import sys
    import threading
    from types import SimpleNamespace

    proc = subprocess.Popen([sys.executable, "-c", "import sys; sys.stdin.read()"], stdin=subprocess.PIPE)
    s = CaptionScorer()
    s.close()  # never started: nothing to do
    s._meteor = SimpleNamespace(lock=threading.Lock(), meteor_p=proc)
    assert proc.poll() is None
    s.close()
    assert proc.poll() is not None, "the METEOR process is still running after close()"
    assert proc.stdin.closed
    s.close()  # twice: nothing left to do
