# The search space of `python -m hilmd.tune` (Optuna): lambda_det of Eq. 6 and the two learning
# rates of Section 4.1 (paper: lambda_det = 2, lr 1e-4 for the MLLM branch, 4e-4 for the spatial
# stream). All three on a log scale; the ranges span about two decades around the paper's values
# and include the tiny scale's learning rates (1e-3, configs/scale/tiny.yaml).
# Keys are LightningCLI keys, passed as --key=value on top of the run's configs.
objective:
  # the paper's AVG column: the mean of validation BLEU-4 and mIoU (both x100). Maximised.
  metrics: [val/bleu4, val/miou]
  direction: maximize
params:
  model.init_args.loss.lambda_det: {low: 0.25, high: 16.0, log: true}
  model.init_args.optim.lr_mllm: {low: 1.0e-5, high: 3.0e-3, log: true}
  model.init_args.optim.lr_spatial: {low: 4.0e-5, high: 4.0e-3, log: true}
pruner:
  # median pruning on the objective reported at each validation, by global step
  n_startup_trials: 3
  n_warmup_steps: 0
