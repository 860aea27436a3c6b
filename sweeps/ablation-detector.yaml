# tab:qdh: the detector type: boxes as numbers in the LLM's answer (Shikra-like), a DETR-like
# learned-query decoder, or the query-aware detector (Eq. 4-5).
name: ablation-detector
description: "HiLM-D tab:qdh: LLM numeric boxes, DETR-like, query-aware (default)"
method: grid
metric:
  name: test/miou
  goal: maximize
parameters:
  model.init_args.vision.st_adapter:
    value: false
  model.init_args.detector.type:
    values: [llm_numeric, detr, query_aware]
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
