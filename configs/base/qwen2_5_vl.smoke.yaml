# configs/base/qwen2_5_vl.yaml at the smoke scale, by hand: compose after it. A RANDOM Qwen2.5-VL built
# offline from config dicts (no hub, no weights): every part of the release (window attention with
# full-attention blocks 1 and 3, the 2x2 merger, temporal patch 2, mRoPE), at the smoke scale's widths;
# the built-in tokenizer with Qwen's chat / vision tokens added. 112² frames: 8 x 8 patches in 2 x 2
# windows, 3 x 16 = 48 visual tokens per clip. (The sweep's rows get the same from the paper file's
# scale_values.)
#   python -m hilmd.cli fit --config configs/hilmd.yaml --config configs/data/drama.yaml \
#       --config configs/scale/smoke.yaml --config configs/base/qwen2_5_vl.yaml \
#       --config configs/base/qwen2_5_vl.smoke.yaml
model:
  init_args:
    vision:
      input_size: 112
    llm:
      pretrained: null
      tokenizer: null
      dtype: null
      config:
        vision_config: {depth: 4, hidden_size: 32, intermediate_size: 64, num_heads: 2, out_hidden_size: 32,
                        patch_size: 14, spatial_merge_size: 2, temporal_patch_size: 2, window_size: 56,
                        fullatt_block_indexes: [1, 3], tokens_per_second: 2}
        text_config: {hidden_size: 32, intermediate_size: 64, num_hidden_layers: 2, num_attention_heads: 2,
                      num_key_value_heads: 1, max_position_embeddings: 4096,
                      rope_scaling: {type: mrope, mrope_section: [2, 3, 3]}}
    spatial:
      num_p_adapters: 2         # the tiny tower's 2 full-attention blocks
data:
  init_args:
    video_size: 112
