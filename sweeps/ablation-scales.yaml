# tab:multiscale: how many of the HRS encoder's scales {I_1, I_2, I_3} feed the P-Adapters and the detector.
name: ablation-scales
description: "HiLM-D tab:multiscale: 1, 2 or 3 feature scales"
method: grid
metric:
  name: test/miou
  goal: maximize
parameters:
  model.init_args.vision.st_adapter:
    value: false
  model.init_args.spatial.num_scales:
    values: [1, 2, 3]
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
