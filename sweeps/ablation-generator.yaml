# tab:generator: the caption generator: an LLM (OPT-1.3B, Vicuna-7B) or a text decoder trained from
# scratch (as ADAPT's). Rows: sweeps/rows/ablation-generator/*.yaml; numbers: ablation-generator.paper.yaml.
name: ablation-generator
description: "HiLM-D tab:generator: OPT-1.3B, Vicuna-7B (default), ADAPT-style text decoder"
method: grid
metric:
  name: test/bleu4
  goal: maximize
parameters:
  model.init_args.vision.st_adapter:
    value: false
  config:
    values:
      - sweeps/rows/ablation-generator/opt-1.3b.yaml
      - sweeps/rows/ablation-generator/vicuna-7b.yaml
      - sweeps/rows/ablation-generator/text-decoder.yaml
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
