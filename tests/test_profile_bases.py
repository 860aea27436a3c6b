"""python -m hilmd.profile --bases (hilmd/profiling/bases.py): LLaVA-1.5 at its 7B shapes on meta."""

from __future__ import annotations

import pytest

from hilmd.profiling import bases


@pytest.fixture(scope="module")
def llava_448():
    return bases.point("LLaVA-1.5", False, 448), bases.point("LLaVA-1.5", True, 448)


def test_llava_own_path_reads_the_interpolated_grid_and_sps_reads_336(llava_448):
    own, sps = llava_448
    assert own["visual_tokens"] == (448 // 14) ** 2 and own["video_size"] == 448
    assert sps["visual_tokens"] == (336 // 14) ** 2 and sps["video_size"] == 336 and sps["hr_size"] == 448
    # the 7B release: the LLM reads every visual token; the tower's ~0.3B and Vicuna's ~6.7B are frozen
    assert own["llm_tokens"] > own["visual_tokens"]
    assert own["parts"]["llm"] > 0 and sps["parts"]["hrs_encoder"] > 0 and own["parts"]["hrs_encoder"] == 0


def test_sps_costs_less_than_the_base_s_own_high_resolution_path(llava_448):
    own, sps = llava_448
    assert sps["flops"] < own["flops"] and sps["train_memory_gb"] < own["train_memory_gb"]


def test_a_base_of_another_branch_is_skipped_with_its_error(monkeypatch):
    monkeypatch.setitem(bases.BASES, "Nobody", ("llava15.yaml", "missing.yaml", 336))
    monkeypatch.setattr(bases, "point", lambda base, sps, r: (_ for _ in ()).throw(ValueError("no such kind")))
    rows, skipped = bases.profile([336], bases=("Nobody",))
    assert rows == [] and "no such kind" in skipped["Nobody"]
    assert "Nobody: not profiled" in bases.markdown(rows, skipped)
