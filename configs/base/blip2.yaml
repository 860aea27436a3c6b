# BLIP-2-like baseline (Tables sota, applied): image only, Q-Former (trainable) + linear projection,
# no spatial perception stream. "+SPS": `--model.init_args.spatial.enabled=true`.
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
