# Image-only MiniGPT-4-like baseline (Table sota, eachmodule "Baseline"): the last frame only
# (no ST-Adapters), no spatial perception stream, the query-aware detector attends to Z_v.
# Compose after configs/hilmd.yaml. "+SPS": add `--model.init_args.spatial.enabled=true`.
model:
  init_args:
    vision:
      st_adapter: false
    spatial:
      enabled: false
    detector:
      source: auto
