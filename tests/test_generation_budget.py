"""generation.max_new_tokens: null gives each row the caption's budget plus its box sentence's."""

from __future__ import annotations

import importlib
import json
from pathlib import Path

import pytest

from hilmd.model.detector import DETECTORS
from tests.model_helpers import BOXES, CAPTIONS, tiny_model

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.parametrize("det", DETECTORS.names())
def test_null_budget_is_caption_plus_the_box_sentence(det):
    m = tiny_model(detector={"type": det}, generation={"max_new_tokens": None, "max_caption_tokens": 40})
    tp = m.text_processor
    with_box = tp.encode(CAPTIONS[0], BOXES[0])
    without = tp.encode(CAPTIONS[0], None)
    box_len = len(with_box.input_ids) - len(without.input_ids)
    assert tp.box_tokens() == box_len
    assert (box_len > 0) == (DETECTORS.get(det).box_text is not None)
    assert m.settings["generation"].max_new_tokens == 40 + box_len


def test_an_explicit_budget_is_kept():
    assert tiny_model(generation={"max_new_tokens": 9}).settings["generation"].max_new_tokens == 9


def test_answer_lengths_benchmark_measures_each_form(tmp_path, capsys):
    mod = importlib.import_module("diagnostics.answer_lengths")
    ann = {"annotations": [{"id": i, "image_id": f"x{i}", "caption": c, "boxes": b}
                           for i, (c, b) in enumerate(zip(CAPTIONS, BOXES))]}
    (tmp_path / "a.json").write_text(json.dumps(ann))
    mod.main(["--annotations", str(tmp_path / "a.json"), "--json"])
    out = json.loads(capsys.readouterr().out)[str(tmp_path / "a.json")]
    for tok in ("builtin", "digit-split wordpiece"):
        r = out[tok]
        assert r["caption"]["max"] < r["caption + bin tokens"]["max"] < r["caption + numeric box"]["max"]
    # the proxy splits digits: the numeric box sentence holds at least its 4 x 4 digits
    wp = out["digit-split wordpiece"]
    assert wp["caption + numeric box"]["max"] - wp["caption"]["max"] >= 16


def test_resolving_the_budget_never_changes_the_callers_settings():
    from hilmd.model.settings import GenerationSettings

    g = GenerationSettings(max_new_tokens=None, max_caption_tokens=30)
    from hilmd.model import HiLMD
    from tests.model_helpers import tiny_settings

    m = HiLMD(**(tiny_settings(detector={"type": "llm_numeric"}) | {"generation": g}))
    assert g.max_new_tokens is None and m.settings["generation"].max_new_tokens > 30
    assert GenerationSettings().max_new_tokens is None
