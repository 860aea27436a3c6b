# tab:joint: detection and captioning trained jointly (Eq. 6) or independently.
name: ablation-joint
description: "HiLM-D tab:joint: independent vs joint training"
method: grid
metric:
  name: test/miou
  goal: maximize
parameters:
  model.init_args.vision.st_adapter:
    value: false
  model.init_args.loss.mode:
    values: [independent, joint]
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
