# Video-LLaMA-like baseline (Table sota): the video through ST-Adapters, no spatial perception
# stream; the detector attends to Z_v. "+SPS": `--model.init_args.spatial.enabled=true`.
model:
  init_args:
    vision:
      st_adapter: true
    spatial:
      enabled: false
