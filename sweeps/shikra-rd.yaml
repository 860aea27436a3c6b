# tab:shikrard: the generalized domain: Shikra-RD referential dialogue (Flickr30K Entities), a
# 448^2 HR frame, {MiniGPT-4, InstructBLIP} x {without, with the SPS}.
# Assumes the baselines switch the stream off with model.init_args.spatial.enabled: false alone.
name: shikra-rd
description: "HiLM-D tab:shikrard: MiniGPT-4 and InstructBLIP without / with SPS on Shikra-RD"
method: grid
metric:
  name: test/miou
  goal: maximize
parameters:
  data.init_args.hr_size:
    value: 448
  config:
    values:
      - configs/base/minigpt4.yaml
      - configs/base/instructblip.yaml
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
  - configs/data/shikra_rd.yaml
  - --config
  - configs/scale/paper-shikra.yaml
  - --test_after_fit=true
  - ${args}
