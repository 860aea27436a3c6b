"""diagnostics.teacher_forced_boxes: the detector's boxes with the reference answer forced, per run."""

from __future__ import annotations

import pytest
from run_helpers import benchmark, fit


@pytest.mark.slow
@pytest.mark.parametrize("mode", ["joint", "caption_only"])
def test_teacher_forced_miou_of_a_run_and_none_without_a_trained_head(tmp_path, monkeypatch, mode):
    tf = benchmark("teacher_forced_boxes")
    _, run = fit(tmp_path, monkeypatch, 1, extra=(f"--model.init_args.loss.mode={mode}",))
    miou = tf.teacher_forced_miou(run, "test", batches=1)
    if mode == "caption_only":   # Table joint's caption model: its head never trained, nothing to force
        assert miou is None
    else:
        assert miou is not None and 0.0 <= miou <= 100.0
