# The trainer group on its own: `--trainer configs/trainer/default.yaml` on the command line, or
# `trainer: ../trainer/default.yaml` in a scale overlay (configs/scale/paper.yaml composes ddp.yaml).
# One process (CPU, or one GPU with precision overridden). The paper's global batch of 64 comes
# from gradient accumulation: hilmd.scaleout.GlobalBatch sets accumulate_grad_batches =
# 64 / (data.init_args.batch_size x devices x num_nodes) when fit starts, and refuses a split that
# is not whole. Checkpoints every 500 optimizer steps (mid-epoch) and at the end, for exact resume
# (`fit --ckpt_path <run_dir>/checkpoints/last.ckpt`).
accelerator: auto
devices: 1
num_nodes: 1
precision: 32-true
accumulate_grad_batches: 1          # derived by GlobalBatch; leave at 1
gradient_clip_val: null
callbacks:
  - class_path: hilmd.scaleout.GlobalBatch
    init_args:
      global_batch: 64
  - class_path: lightning.pytorch.callbacks.ModelCheckpoint
    init_args:
      every_n_train_steps: 500
      save_last: true
      save_top_k: -1
      filename: "{epoch}-{step}"
