# Tuning overlay at the tiny scale (`python -m hilmd.tune --scale tiny` composes it after
# configs/scale/tiny.yaml): a validation every 60 of the 300 global steps (5 reports a trial, the
# first four can prune) on the first 4 validation batches (128 clips, the same ones every time), so
# that a validation costs a fraction of the training between two of them.
trainer:
  val_check_interval: 60
  check_val_every_n_epoch: null   # val_check_interval counts global steps, across epochs
  limit_val_batches: 4
