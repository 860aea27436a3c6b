# tab:frame: which frame of the clip is the high-resolution frame fed to the spatial stream.
name: ablation-frame
description: "HiLM-D tab:frame: HR frame first / middle / last (default last)"
method: grid
metric:
  name: test/miou
  goal: maximize
parameters:
  model.init_args.vision.st_adapter:
    value: false
  data.init_args.hr_frame:
    values: [first, middle, last]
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
