# The trainer group on its own: `--trainer configs/trainer/fsdp.yaml` on the command line, or
# `trainer: ../trainer/fsdp.yaml` in a scale overlay (configs/scale/paper.yaml composes ddp.yaml).
# 8 GPUs, FSDP: shards the frozen 7B LLM and the ViT block by block, for cards smaller than the
# ~15 GB of bf16 weights + activations that DDP replicates on each GPU.
# * HiLMDFSDPStrategy: use_orig_params=True (FSDP units mix frozen and trainable tensors; only
#   the trainable ones get gradients and optimizer state), one unit per transformer block of the
#   ViT, Q-Former and LLM (hilmd.scaleout.transformer_block_classes).
# * Not exercised in the tests (no GPU here). Caveat: with state_dict_type "full", the checkpoint
#   is gathered through FSDP's own state_dict, not HiLMD.state_dict, so it may hold the frozen
#   weights too; check the first checkpoint's size before a long run.
accelerator: gpu
devices: 8
num_nodes: 1
precision: bf16-mixed
accumulate_grad_batches: 1
strategy:
  class_path: hilmd.scaleout.HiLMDFSDPStrategy
  init_args:
    sharding_strategy: FULL_SHARD
    state_dict_type: full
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
