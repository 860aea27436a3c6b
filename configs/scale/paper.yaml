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
# The trainer: configs/trainer/ddp.yaml, composed (the path is relative to this file).
trainer: ../trainer/ddp.yaml
