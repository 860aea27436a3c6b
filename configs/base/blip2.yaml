# BLIP-2 baseline (Tables sota, applied): image only, BLIP-2's Q-Former (trainable, as in BLIP-2's
# fine-tuning) + its language projection, no spatial perception stream. Weights: the folders of
# `python -m hilmd.checkpoints convert --base blip2`. "+SPS": `--model.init_args.spatial.enabled=true`.
model:
  init_args:
    vision:
      st_adapter: false
    spatial:
      enabled: false
    projection:
      type: qformer
      frozen: false
      instruction_aware: false
      proj_pretrained: null     # its map to the LLM: the converted folder's (or random), never stage 0's
