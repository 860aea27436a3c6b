# A table beyond the paper (issue 25): HiLM-D's spatial perception stream on today's MLLMs, each
# loaded as shipped from its release folder. Does the stream still help a base that already sees
# 1000² natively, and at what cost against that base's own high-resolution path? (The cost side:
# `python -m hilmd.profile --bases`, docs/paper_scale.md.) The detector (query-aware, on I with the
# stream, else on Z_v) and the LoRA recipe are the same in every row. No paper prints these rows.
name: modern-bases
description: "HiLM-D's SPS on LLaVA-1.5 and Qwen2.5-VL (not in the paper): base, +ST, +SPS, native resolution"
method: grid
metric:
  name: test/miou
  goal: maximize
parameters:
  model.init_args.llm.training:
    value: lora
  config:
    values:
      - sweeps/rows/modern-bases/llava15.yaml
      - sweeps/rows/modern-bases/llava15-st.yaml
      - sweeps/rows/modern-bases/llava15-sps.yaml
      # the Qwen2.5-VL rows (the paper file's, row files ready) join the grid with their kinds
      # (branch h-qwen): sweeps/rows/modern-bases/qwen2_5_vl-448.yaml, qwen2_5_vl-448-sps.yaml,
      # qwen2_5_vl-native.yaml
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
