# The paper's tab:applied, as printed. The "above" rows are the printed differences (green) of the
# row with SPS minus the row without; ours are computed the same way.
kind: paper-table
table: tab:applied
caption: "The versatility of spatial perception stream (SPS): BLIP-2 and Video-LLaMA under consistent settings."
columns:
  - {key: bleu4, header: B4, decimals: 1}
  - {key: miou, header: mIoU, decimals: 1}
  - {key: avg, header: AVG, decimals: 1}
rows:
  - label: BLIP-2
    cell: {config: configs/base/blip2.yaml, model.init_args.spatial.enabled: false}
    paper: {bleu4: 46.1, miou: 46.3, avg: 46.2}
  - label: BLIP-2 + SPS
    cell: {config: configs/base/blip2.yaml, model.init_args.spatial.enabled: true}
    paper: {bleu4: 50.9, miou: 59.8, avg: 55.4}
  - label: BLIP-2 above
    delta: [BLIP-2 + SPS, BLIP-2]
    paper: {bleu4: 4.8, miou: 13.5, avg: 9.2}
  - label: Video-LLaMA
    cell: {config: configs/base/video_llama.yaml, model.init_args.spatial.enabled: false}
    paper: {bleu4: 53.9, miou: 42.8, avg: 48.4}
  - label: Video-LLaMA + SPS
    cell: {config: configs/base/video_llama.yaml, model.init_args.spatial.enabled: true}
    paper: {bleu4: 55.9, miou: 59.3, avg: 57.6}
  - label: Video-LLaMA above
    delta: [Video-LLaMA + SPS, Video-LLaMA]
    paper: {bleu4: 2.0, miou: 16.5, avg: 9.2}
notes:
  - "BLIP-2 and Video-LLaMA repeat their tab:sota numbers."
