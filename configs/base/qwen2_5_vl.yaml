# Qwen2.5-VL as the base (sweeps/modern-bases.yaml), loaded as shipped: the Qwen2.5-VL-7B-Instruct folder
# (Qwen2_5_VLForConditionalGeneration: its 32-block vision transformer -- packed tokens, window attention
# with full attention at blocks 7 / 15 / 23 / 31, temporal patch 2 --, its 2x2 patch merger, Qwen2.5-7B with
# mRoPE) from $HILMD_QWEN2_5_VL_PATH with one from_pretrained; its own chat format (prompt.template:
# qwen2_5_vl, the answer closed by <|im_end|>, where H is read).
# The clip goes through Qwen's own video input: 5 frames at 448² -> the last frame repeated to 6 (as
# Qwen's video processor pads an odd count), temporal patches (f0,f1) (f2,f3) (f4,f4), grid 3 x 32 x 32,
# 3 x 256 = 768 visual tokens, 1 s per temporal patch for mRoPE's time axis (a 2 s clip).
# No spatial perception stream and no ST-Adapters (Qwen's own temporal path: the tower never mixes
# temporal patches, the LLM does, with mRoPE time). The table's other Qwen rows:
#   "+SPS": spatial.enabled=true (P-Adapters at the 4 full-attention blocks, num_p_adapters below;
#           the HRS encoder reads the 1000² HR frame of the data, data.hr_size 1000);
#   native: data.video_size=1000, vision.input_size=1008 (smart_resize of 1000: 3 x 1296 visual tokens).
#   python -m hilmd.cli fit --config configs/hilmd.yaml --config configs/data/drama.yaml \
#       --config configs/scale/paper.yaml --config configs/base/qwen2_5_vl.yaml --test_after_fit=true
# Compose after the scale overlay (it names the weights). Smoke / tiny: the rows of
# sweeps/modern-bases.yaml (sweeps/rows/modern-bases/qwen2_5_vl-*.yaml), whose scale_values replace the
# folder by a random release built from config dicts -- RANDOM WEIGHTS at smoke and tiny (a pretrained tiny
# Qwen2.5-VL substitute would cost too much to build in stage 0); configs/base/qwen2_5_vl.smoke.yaml is
# that random release as an overlay for a run by hand.
model:
  init_args:
    vision:
      kind: qwen2_5_vl
      pretrained: null          # the tower comes from the release folder (llm.pretrained); vision.config is not read
      st_adapter: false
      input_size: 448           # the frame side Qwen reads (a multiple of 28)
    spatial:
      enabled: false
      num_p_adapters: 4         # with spatial.enabled: Qwen's full-attention blocks
    projection:
      type: qwen2_5_vl_merger
      pretrained: null
      proj_pretrained: null
    llm:
      kind: qwen2_5_vl
      pretrained: ${HILMD_QWEN2_5_VL_PATH}
      config: {model_type: qwen2_5_vl}   # what the folder must be (checked)
      dtype: bfloat16           # the release's own dtype
    prompt:
      template: qwen2_5_vl
data:
  init_args:
    video_size: 448
