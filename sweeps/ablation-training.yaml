# tab:training: the LLM frozen or fine-tuned with LoRA.
name: ablation-training
description: "HiLM-D tab:training: LoRA vs frozen LLM"
method: grid
metric:
  name: test/miou
  goal: maximize
parameters:
  model.init_args.vision.st_adapter:
    value: false
  model.init_args.llm.training:
    values: [lora, frozen]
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
