# tab:open-loop: language trajectory prediction (future ego waypoints as text; ADE / FDE, lower is
# better), {MiniGPT-4, Video-LLaMA} x {without, with our spatial stream}.
# Assumes the baselines switch the stream off with model.init_args.spatial.enabled: false alone.
name: open-loop
description: "HiLM-D tab:open-loop: trajectory QA, ADE / FDE, baselines without / with Ours"
method: grid
metric:
  name: test/ade
  goal: minimize
parameters:
  config:
    values:
      - configs/base/minigpt4.yaml
      - configs/base/video_llama.yaml
  model.init_args.spatial.enabled:
    values: [false, true]
command:
  - ${env}
  - python
  - -m
  - hilmd.cli
  - fit
  - --config
  - configs/hilmd.yaml
  - --config
  - configs/data/trajectory.yaml
  - --config
  - configs/scale/paper-trajectory.yaml
  - --test_after_fit=true
  - ${args}
