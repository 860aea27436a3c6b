# fig:compare: B4 and mIoU against the input resolution, for the baseline (the whole video at that
# resolution, ST-Adapters, no spatial stream) and ours (224^2 video, one HR frame at that resolution).
name: resolution
description: "HiLM-D fig:compare: baseline vs ours across input resolutions 224^2-1000^2"
method: grid
metric:
  name: test/miou
  goal: maximize
parameters:
  config:
    values:
      - sweeps/rows/resolution/baseline-224.yaml
      - sweeps/rows/resolution/baseline-400.yaml
      - sweeps/rows/resolution/baseline-672.yaml
      - sweeps/rows/resolution/baseline-1000.yaml
      - sweeps/rows/resolution/ours-224.yaml
      - sweeps/rows/resolution/ours-400.yaml
      - sweeps/rows/resolution/ours-672.yaml
      - sweeps/rows/resolution/ours-1000.yaml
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
