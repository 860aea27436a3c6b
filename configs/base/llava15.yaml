# LLaVA-1.5 as the base (sweeps/modern-bases.yaml), loaded as shipped: the llava-1.5-7b-hf folder
# (LlavaForConditionalGeneration: CLIP ViT-L/336 read at its feature layer -2 with CLS dropped, its
# 2-layer GELU multi_modal_projector, Vicuna-1.5-7B) from $HILMD_LLAVA15_PATH with one
# from_pretrained; its own prompt format (prompt.template: llava15) and image tokens (576 per 336²
# frame). The last frame only, no spatial perception stream; "+ST": vision.st_adapter=true (every
# frame, ST-Adapters in the blocks before the feature layer), "+SPS": spatial.enabled=true.
#   python -m hilmd.cli fit --config configs/hilmd.yaml --config configs/data/drama.yaml \
#       --config configs/scale/paper.yaml --config configs/base/llava15.yaml --test_after_fit=true
# Compose after the scale overlay (it names the weights); smoke / tiny: the rows of
# sweeps/modern-bases.yaml (sweeps/rows/modern-bases/), whose scale_values replace the folder.
model:
  init_args:
    vision:
      kind: llava
      pretrained: null          # the tower comes from the release folder (llm.pretrained); vision.config is not read
      st_adapter: false
    spatial:
      enabled: false
    projection:
      type: llava_mlp
      pretrained: null
      proj_pretrained: null
    llm:
      kind: llava
      pretrained: ${HILMD_LLAVA15_PATH}
      config: {model_type: llava, vision_feature_layer: -2, vision_feature_select_strategy: default}   # what the folder must be (checked)
    prompt:
      template: llava15
data:
  init_args:
    video_size: 336             # CLIP ViT-L/336
