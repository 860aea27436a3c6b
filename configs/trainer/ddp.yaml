# The trainer group on its own: `--trainer configs/trainer/ddp.yaml` on the command line, or
# `trainer: ../trainer/ddp.yaml` in a scale overlay (configs/scale/paper.yaml composes ddp.yaml).
# 8 GPUs per node, DDP (the paper: 8 x V100 on one node, global batch 64). Compose after the model and data
# configs: --config configs/hilmd.yaml --config configs/data/drama.yaml --trainer configs/trainer/ddp.yaml
# * bf16-mixed: frozen weights may be loaded in bf16/fp16 (model.init_args.llm.dtype), the
#   trainable ones stay fp32 with fp32 AdamW states. (V100s have no bf16: use 16-mixed there.)
# * frozen modules are outside the gradient sync: HiLMD gives them requires_grad=False, DDP buckets
#   only parameters that require grad, and HiLMDDDPStrategy checks it after wrapping;
#   find_unused_parameters stays false (an ablation that is off builds nothing).
# * accumulation: 64 / (data.init_args.batch_size x 8); batch_size 8 -> 1, 4 -> 2, 2 -> 4.
# * ViT activation checkpointing is a model key: model.init_args.vision.gradient_checkpointing: true
#   (see docs/profile.md: the baseline at >= 448^2 needs it on a 32 GB card).
# The paper gives no training length. 10 epochs = 1,860 optimizer steps at the global batch of 64
# over the 11,872 training clips; the cosine schedule spans them (docs/paper_scale.md says why).
max_epochs: 10
accelerator: gpu
devices: 8                          # per node; under torchrun = --nproc-per-node, under srun = --ntasks-per-node
# num_nodes: not set here -- the CLI takes it from the launcher (srun's SLURM_NNODES, torchrun --nnodes;
# hilmd.scaleout.launcher_num_nodes), 1 without one; GlobalBatch's accumulation counts the nodes
precision: bf16-mixed
accumulate_grad_batches: 1
sync_batchnorm: false               # the HRS encoder's BatchNorm sees the per-GPU batch
use_distributed_sampler: true
strategy:
  class_path: hilmd.scaleout.HiLMDDDPStrategy
  init_args:
    find_unused_parameters: false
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
