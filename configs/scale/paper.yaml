# Scale "paper": real DRAMA-ROLISP and real checkpoints from local paths (DESIGN §2), 8 GPUs.
# Weights: HILMD_VISION_PATH, HILMD_QFORMER_PATH, HILMD_LLM_PATH (configs/hilmd.yaml); data:
# DRAMA_ROOT (configs/data/drama.yaml). Global batch 64 = 8 GPUs x 8 per GPU; 5x224² video,
# 1000² HR frame; AdamW, cosine, lr 1e-4 (MLLM branch) / 4e-4 (spatial stream); lambda_det = 2.
data:
  init_args:
    video_size: 224
    num_frames: 5
    hr_size: 1000
    batch_size: 8
    num_workers: 8
# The trainer is configs/trainer/ddp.yaml's (tests/test_configs.py keeps the two equal).
trainer:
  # The paper gives no training length. 10 epochs = 1,860 optimizer steps at the global batch of 64
  # over the 11,872 training clips; the cosine schedule spans them (docs/paper_scale.md says why).
  max_epochs: 10
  accelerator: gpu
  devices: 8
  num_nodes: 1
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
