# tab:sota: comparison with the state of the art on DRAMA-ROLISP.
# The systems this project builds, one baseline config or row file each (grid parameter `config`);
# the others (LLaVA-1.5, Monkey, Qwen-VL, LLaVA-Next, eP-ALM, Video-LLaMA 2, ADAPT, Grounding-DINO)
# keep their paper numbers in sota.paper.yaml, marked not run.
name: sota
description: "HiLM-D tab:sota: BLIP-2, InstructBLIP, MiniGPT-4, Shikra (approx.), Video-LLaMA, Ours w/o ST, Ours"
method: grid
metric:
  name: test/miou
  goal: maximize
parameters:
  config:
    values:
      - configs/base/blip2.yaml
      - configs/base/instructblip.yaml
      - configs/base/minigpt4.yaml
      - sweeps/rows/sota/shikra.yaml
      - sweeps/rows/sota/ours-wo-st.yaml
      - configs/base/video_llama.yaml
      - sweeps/rows/sota/ours.yaml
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
