# The paper's tab:shikrard, as printed.
kind: paper-table
table: tab:shikrard
caption: "Experiments on the generalized dataset Shikra-RD. HRS indicates the spatial perception stream."
columns:
  - {key: bleu4, header: B4, decimals: 1}
  - {key: miou, header: mIoU, decimals: 1}
  - {key: avg, header: AVG, decimals: 1}
rows:
  - label: MiniGPT-4
    cell: {config: configs/base/minigpt4.yaml, model.init_args.spatial.enabled: false}
    paper: {bleu4: 26.7, miou: 47.5, avg: 37.1}
  - label: MiniGPT-4 + SPS
    cell: {config: configs/base/minigpt4.yaml, model.init_args.spatial.enabled: true}
    paper: {bleu4: 28.1, miou: 53.6, avg: 40.9}
  - label: InstrutBILP
    cell: {config: configs/base/instructblip.yaml, model.init_args.spatial.enabled: false}
    paper: {bleu4: 28.3, miou: 47.8, avg: 38.1}
    typo: "printed 'InstrutBILP': InstructBLIP"
  - label: InstrutBILP + SPS
    cell: {config: configs/base/instructblip.yaml, model.init_args.spatial.enabled: true}
    paper: {bleu4: 29.3, miou: 53.4, avg: 41.4}
    typo: "printed 'InstrutBILP': InstructBLIP"
scale_values:
  smoke: {data.init_args.hr_size: {448: 64}}
  tiny: {data.init_args.hr_size: {448: 128}}
notes:
  - "Paper typo: the row label is printed 'InstrutBILP' (InstructBLIP); kept as printed."
  - "The text: the SPS 'outperform[s] InstructBLIP over 3.8%' matches no printed difference (mIoU +5.6, AVG +3.3, B4 +1.0)."
  - "The caption calls the stream 'HRS'; the rows print '+ SPS'."
