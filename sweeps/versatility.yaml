# tab:applied: the spatial perception stream (SPS) added to other MLLMs: {BLIP-2, Video-LLaMA} x {without, with SPS}.
# Assumes the baseline configs switch the stream off with model.init_args.spatial.enabled: false alone,
# so that the override true on top gives the baseline plus the full stream's defaults.
name: versatility
description: "HiLM-D tab:applied: BLIP-2 and Video-LLaMA, each without and with the SPS"
method: grid
metric:
  name: test/miou
  goal: maximize
parameters:
  config:
    values:
      - configs/base/blip2.yaml
      - configs/base/video_llama.yaml
  model.init_args.spatial.enabled:
    values: [false, true]
command:
  - ${env}
  - python
  - -m
  - hilmd.cli
  - fit
  - --config
  - configs/hilmd.yaml
  - --config
  - configs/data/drama.yaml

  - --config
  - configs/scale/paper.yaml
  - --test_after_fit=true
  - ${args}
