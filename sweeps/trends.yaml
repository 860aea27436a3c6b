# The paper's five qualitative findings side by side, for the tiny scale's trend check (issue 7):
# each row changes one thing against HiLM-D as the ablations run it (MiniGPT-4 without ST-Adapters).
# Not a table of the paper: each row's paper numbers come from the table that varies that axis
# (trends.paper.yaml says which). `make table-trends SEEDS=5` (docs/results.md).
name: trends
description: "HiLM-D the paper's findings side by side (HRS, detector, HR frame, alpha, video); docs/results.md uses SEEDS=5"
method: grid
metric:
  name: test/miou
  goal: maximize
parameters:
  config:
    values:
      - sweeps/rows/trends/ours.yaml
      - sweeps/rows/trends/video.yaml
      - sweeps/rows/trends/wo-alpha.yaml
      - sweeps/rows/trends/wo-hres.yaml
      - sweeps/rows/trends/first-frame.yaml
      - sweeps/rows/trends/llm-numeric.yaml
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
