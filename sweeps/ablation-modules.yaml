# tab:eachmodule: each module of the spatial perception stream removed in turn.
# Rows differ in different keys, so the one grid parameter `config` names a file per row: a row
# file (sweeps/rows/ablation-modules/*.yaml, flat dotted overrides of configs/hilmd.yaml) or a
# baseline (configs/base/minigpt4.yaml). Labels and the paper's numbers: ablation-modules.paper.yaml.
name: ablation-modules
description: "HiLM-D tab:eachmodule: w/o HRES, w/o QDA, w/o P, MiniGPT-4 baseline"
method: grid
metric:
  name: test/miou
  goal: maximize
parameters:
  config:
    values:
      - sweeps/rows/ablation-modules/ours.yaml
      - sweeps/rows/ablation-modules/wo-hres.yaml
      - sweeps/rows/ablation-modules/wo-qda.yaml
      - sweeps/rows/ablation-modules/wo-p.yaml
      - configs/base/minigpt4.yaml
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
