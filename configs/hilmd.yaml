# HiLM-D, the paper's full model (Section 3, implementation details of Section 4.1).
# MiniGPT-4 backbone: EVA-CLIP ViT-g/14 + its frozen Q-Former + a trainable linear layer, frozen
# Vicuna-7B; ST-Adapters in every ViT block; spatial perception stream with the ResNet-style HRS
# encoder (3 scales) and 3 P-Adapters (alpha, init 0); query-aware detector; L = L_cap + 2 L_det.
# Weights come from local paths in environment variables (nothing is downloaded):
#   HILMD_VISION_PATH   Blip2VisionModel directory (EVA-CLIP ViT-g/14 of BLIP-2 / MiniGPT-4)
#   HILMD_QFORMER_PATH  Blip2QFormerModel directory (MiniGPT-4's Q-Former)
#   HILMD_LLM_PATH      causal LM + tokenizer directory (Vicuna-7B; OPT-1.3B for the small variant)
# Compose a scale overlay last (configs/scale/*.yaml, or configs/model/smoke.yaml) to run elsewhere.
model:
  class_path: hilmd.model.HiLMD
  init_args:
    vision:
      kind: blip2
      pretrained: ${HILMD_VISION_PATH}
      config: null
      num_frames: 5
      st_adapter: true
      st_adapter_blocks: null
      st_adapter_dim: 384
      st_kernel_t: 3
      pool_tokens: null
    spatial:
      enabled: true
      encoder: hrs_resnet
      pretrained: null
      config: {widths: [64, 128, 256, 512], depths: [2, 2, 2, 2]}
      num_scales: 3
      dim: 256
      num_p_adapters: 3
      p_adapter_blocks: null
      alpha_gate: true
      num_heads: 8
    projection:
      type: qformer
      num_query_tokens: 32
      config: null
      pretrained: ${HILMD_QFORMER_PATH}
      frozen: null
      instruction_aware: false
    llm:
      kind: causal_lm
      pretrained: ${HILMD_LLM_PATH}
      config: null
      tokenizer: null
      training: frozen
      lora_r: 16                  # Table training: 8.39M LoRA weights on Vicuna-7B (paper: 8.9M; docs/paper_scale.md)
      lora_alpha: 32
      lora_dropout: 0.05
      lora_target_modules: [q_proj, v_proj]
      dtype: float16
    detector:
      type: query_aware
      source: auto
      token: answer_end
      dim: 256
      num_heads: 8
      box_loss: per_scale
      num_bins: 1000
    loss:
      lambda_det: 2.0
      mode: joint
    optim:
      lr_mllm: 1.0e-4
      lr_spatial: 4.0e-4
      weight_decay: 0.05
      scheduler: cosine
      warmup_steps: 0
      min_lr_ratio: 0.0
    generation:
      max_new_tokens: null      # max_caption_tokens + the box sentence (benchmarks/answer_lengths.py)
      max_caption_tokens: 72    # the longest official ROLISP caption is 56 Llama-like tokens (+25 %)
      num_beams: 1
      do_sample: false
