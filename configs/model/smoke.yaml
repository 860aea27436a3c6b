# Tiny random sizes that run in seconds on CPU (compose last). No files are read: random weights,
# the built-in tokenizer. The data's video_size must equal vision.config.image_size (32) and its
# num_frames vision.num_frames (5).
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
