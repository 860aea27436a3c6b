# tab:numberofim: the number of P-Adapters (Eq. 2), placed uniformly over the ViT blocks.
# A W&B sweep config (`wandb sweep sweeps/ablation-adapters.yaml`) and the local runner's input
# (`python -m hilmd.sweep run sweeps/ablation-adapters.yaml --scale tiny`). Row labels and the
# paper's numbers: ablation-adapters.paper.yaml. The runner replaces the scale overlay below.
# Ablations use MiniGPT-4 without ST-Adapters ("Unless otherwise specified ... excluding the ST-Adapter").
name: ablation-adapters
description: "HiLM-D tab:numberofim: number of P-Adapters 1-4 (default 3)"
method: grid
metric:
  name: test/miou
  goal: maximize
parameters:
  model.init_args.vision.st_adapter:
    value: false
  model.init_args.spatial.num_p_adapters:
    values: [1, 2, 3, 4]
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
