# tab:alpha: the P-Adapter's learnable gate alpha (Eq. 2, initialised to 0) or no gate.
name: ablation-alpha
description: "HiLM-D tab:alpha: P-Adapter without / with alpha"
method: grid
metric:
  name: test/miou
  goal: maximize
parameters:
  model.init_args.vision.st_adapter:
    value: false
  model.init_args.spatial.alpha_gate:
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
