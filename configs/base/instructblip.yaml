# InstructBLIP-like baseline (Tables sota, applied, shikrard): image only, instruction-aware Q-Former
# (the prompt joins the queries; needs a Q-Former config/checkpoint with use_qformer_text_input)
# + linear, no spatial perception stream. "+SPS": `--model.init_args.spatial.enabled=true`.
model:
  init_args:
    vision:
      st_adapter: false
    spatial:
      enabled: false
    projection:
      type: qformer
      frozen: false
      instruction_aware: true
