# The paper's tab:open-loop, as printed (lower is better).
kind: paper-table
table: tab:open-loop
caption: "Open-loop Planning on Sampled QA pairs from NuScenes. ADE: average displacement error; FDE: final displacement error."
columns:
  - {key: ade, header: ADE, decimals: 2}
  - {key: fde, header: FDE, decimals: 2}
rows:
  - label: MiniGPT-4
    cell: {config: configs/base/minigpt4.yaml, model.init_args.spatial.enabled: false}
    paper: {ade: 2.42, fde: 5.15}
  - label: MiniGPT-4 + Ours
    cell: {config: configs/base/minigpt4.yaml, model.init_args.spatial.enabled: true}
    paper: {ade: 2.18, fde: 4.02}
  - label: Video-LLaMA
    cell: {config: configs/base/video_llama.yaml, model.init_args.spatial.enabled: false}
    paper: {ade: 2.39, fde: 4.81}
  - label: Video-LLaMA + Ours
    cell: {config: configs/base/video_llama.yaml, model.init_args.spatial.enabled: true}
    paper: {ade: 1.98, fde: 3.66}
notes:
  - "The paper builds the task from NuScenes (1,000 train / 200 val videos, 2 input keyframes, 3 future frames, UniAD's processing); here the TrajectoryQA DataModule's data stand in (synthetic at smoke / tiny)."
