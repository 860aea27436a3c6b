# Tuning overlay at the smoke scale (`python -m hilmd.tune --scale smoke` composes it after
# configs/scale/smoke.yaml): the scale never validates during fit, so pruning had nothing to go on.
# 12 steps with a validation every 2 global steps: 6 reports a trial, any but the last can prune.
trainer:
  max_steps: 12
  val_check_interval: 2
  check_val_every_n_epoch: null   # val_check_interval counts global steps, across epochs
  limit_val_batches: 1
