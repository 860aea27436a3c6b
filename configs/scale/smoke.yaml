# Scale "smoke": a few synthetic clips, tiny random weights; every code path runs in seconds.
# Composed last (after configs/hilmd.yaml, a base, a data config); the sweep runner puts it there.
# The data's video_size equals vision.config.image_size and its num_frames vision.num_frames.
model:
  init_args:
    vision:
      kind: clip
      pretrained: null
      config: {hidden_size: 32, intermediate_size: 64, num_hidden_layers: 4, num_attention_heads: 2,
               image_size: 32, patch_size: 8}
      st_adapter_dim: 8
      pool_tokens: 4
    spatial:
      pretrained: null
      config: {widths: [8, 16, 32, 64], depths: [1, 1, 1, 1]}
      dim: 16
      num_heads: 2
    projection:
      pretrained: null
      num_query_tokens: 4
      config: {hidden_size: 16, num_hidden_layers: 1, num_attention_heads: 2, intermediate_size: 32}
      video_pretrained: null
      instruct_pretrained: null
      video_config: {num_hidden_layers: 1, num_attention_heads: 2, intermediate_size: 32}
      num_video_query_tokens: 4
    llm:
      pretrained: null
      tokenizer: null
      config: {model_type: llama, hidden_size: 32, intermediate_size: 64, num_hidden_layers: 2,
               num_attention_heads: 2, num_key_value_heads: 2, max_position_embeddings: 256}
      dtype: null
      lora_r: 2
      lora_alpha: 4
    detector:
      dim: 16
      num_heads: 2
      num_bins: 32
    generation:
      max_new_tokens: 8
    evaluation:
      metrics: [bleu, rouge_l, cider, iou]  # METEOR's Java start-up (~9 s) is left to real scales
data:
  class_path: hilmd.data.DramaRolispDataModule
  init_args:
    drama_root: data/synthetic_smoke
    synthetic: {clips: 24, seed: 0, width: 192, height: 120, frames: 6}
    video_size: 32
    num_frames: 5
    hr_size: 64
    batch_size: 4
    num_workers: 0
trainer:
  accelerator: cpu
  devices: 1
  max_steps: 3
  limit_val_batches: 1
  limit_test_batches: 2
  num_sanity_val_steps: 0
  val_check_interval: null
  check_val_every_n_epoch: 1000
  log_every_n_steps: 1
  enable_progress_bar: false
  enable_model_summary: false
