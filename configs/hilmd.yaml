# HiLM-D, the paper's full model (Section 3, implementation details of Section 4.1).
# MiniGPT-4 backbone: EVA-CLIP ViT-g/14 + its frozen Q-Former (and query tokens) + a trainable
# linear layer (llama_proj), frozen Vicuna-7B; ST-Adapters in every ViT block; spatial perception
# stream with the ResNet-style HRS encoder (3 scales) and 3 P-Adapters (alpha, init 0); query-aware
# detector; L = L_cap + 2 L_det; AdamW, cosine, lr 1e-4 / 4e-4.
#
# This file holds only what differs from the settings' defaults (hilmd/model/settings.py), which
# are the paper's; `python -m hilmd.cli fit --config configs/hilmd.yaml --print_config` shows every
# key (tests/test_configs.py keeps this file free of repeated defaults).
#
# Weights come from local folders in environment variables (nothing is downloaded), written by
# `python -m hilmd.checkpoints convert --base minigpt4 ...` (docs/checkpoints.md), or composed from
# the hilmd_paths.yaml it writes:
#   HILMD_VISION_PATH   Blip2VisionModel folder (EVA-CLIP ViT-g/14, 39 blocks, ln_vision)
#   HILMD_QFORMER_PATH  Q-Former folder + hilmd_projection.safetensors (query tokens, llama_proj)
#   HILMD_LLM_PATH      causal LM + tokenizer folder (Vicuna-7B; OPT-1.3B for Table generator)
#   HILMD_INSTRUCTBLIP_QFORMER_PATH, HILMD_VIDEO_QFORMER_PATH: the InstructBLIP / Video-LLaMA rows'
#                       Q-Former folders (convert --base instructblip / video_llama)
# Compose a scale overlay last (configs/scale/*.yaml) to run elsewhere.
model:
  class_path: hilmd.model.HiLMD
  init_args:
    vision:
      kind: blip2
      pretrained: ${HILMD_VISION_PATH}
    projection:
      type: qformer
      pretrained: ${HILMD_QFORMER_PATH}
      # the other bases' projection weights (read only by the rows that use them, configs/base/):
      instruct_pretrained: ${HILMD_INSTRUCTBLIP_QFORMER_PATH}   # InstructBLIP's Q-Former
      video_pretrained: ${HILMD_VIDEO_QFORMER_PATH}             # Video-LLaMA's video Q-Former
    llm:
      pretrained: ${HILMD_LLM_PATH}
      dtype: float16
