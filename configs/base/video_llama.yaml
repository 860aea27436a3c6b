# Video-LLaMA baseline (Tables sota, versatility, open-loop): EVA-CLIP ViT-g on every frame apart
# (no ST-Adapters), BLIP-2's image Q-Former per frame (frozen, with its query tokens), a learned
# frame position embedding, the video Q-Former (2 layers, its own 32 query tokens) and llama_proj,
# all from Video-LLaMA's release (`python -m hilmd.checkpoints convert --base video_llama`; the
# video Q-Former folder in $HILMD_VIDEO_QFORMER_PATH, configs/hilmd.yaml); no spatial perception stream, the detector
# attends to Z_v. "+SPS": `--model.init_args.spatial.enabled=true` (then a different model from
# "Ours", which is MiniGPT-4 + ST-Adapters + SPS).
model:
  init_args:
    vision:
      st_adapter: false
      video: true
    spatial:
      enabled: false
    projection:
      type: video_qformer
      proj_pretrained: null     # its map to the LLM: the converted folder's (or random), never stage 0's
