"""Diagnostics and benchmarks that print figures (not tests): ``python -m diagnostics.<name> --help``.

Each takes a trained run apart (caption_accuracy, readout_probe, teacher_forced_boxes), a part of
the model or the data (detector_isolated, scene_identification, stage0_reading, bench_frames,
answer_lengths), or times a real-shape step (paper_step). Run from the repository root.
"""
