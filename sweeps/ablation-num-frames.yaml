# tab:combiningframe: one HR frame (the last) or 2 / 3 frames from the last third, averaged after the HR encoder.
name: ablation-num-frames
description: "HiLM-D tab:combiningframe: 1, 2 or 3 HR frames"
method: grid
metric:
  name: test/miou
  goal: maximize
parameters:
  model.init_args.vision.st_adapter:
    value: false
  config:
    values:
      - sweeps/rows/ablation-num-frames/one.yaml
      - sweeps/rows/ablation-num-frames/two.yaml
      - sweeps/rows/ablation-num-frames/three.yaml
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
