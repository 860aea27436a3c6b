# tab:HRES: the high-resolution spatial encoder's backbone (ResNet50/101, ViT-B/L), random or
# ImageNet-pretrained, all at a 400^2 HR frame ("To save resources, we use the resolution of 400^2").
name: ablation-backbone
description: "HiLM-D tab:HRES: HRES backbone x pre-training, 400^2 HR frame"
method: grid
metric:
  name: test/miou
  goal: maximize
parameters:
  model.init_args.vision.st_adapter:
    value: false
  data.init_args.hr_size:
    value: 400
  config:
    values:
      - sweeps/rows/ablation-backbone/resnet50-scratch.yaml
      - sweeps/rows/ablation-backbone/resnet50-pretrained.yaml
      - sweeps/rows/ablation-backbone/resnet101-scratch.yaml
      - sweeps/rows/ablation-backbone/resnet101-pretrained.yaml
      - sweeps/rows/ablation-backbone/vit-b-scratch.yaml
      - sweeps/rows/ablation-backbone/vit-b-pretrained.yaml
      - sweeps/rows/ablation-backbone/vit-l-scratch.yaml
      - sweeps/rows/ablation-backbone/vit-l-pretrained.yaml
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
