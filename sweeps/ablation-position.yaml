# tab:position: how the LLM writes a box when it produces it itself: extra <bin_k> vocabulary
# (VisionLLM) or numbers (Shikra), against the query-aware detector.
name: ablation-position
description: "HiLM-D tab:position: Vocab., Numerical, Ours"
method: grid
metric:
  name: test/miou
  goal: maximize
parameters:
  model.init_args.vision.st_adapter:
    value: false
  model.init_args.detector.type:
    values: [llm_vocab, llm_numeric, query_aware]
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
