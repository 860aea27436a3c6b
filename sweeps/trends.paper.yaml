# Each row's paper numbers, from the table that varies its axis (transcribed as printed).
kind: table   # a table of our own, not one the paper prints: its findings side by side
table: trends
caption: "The paper's findings, one axis per row against HiLM-D w/o ST (the ablations' base)."
columns:
  - {key: bleu4, header: B4, decimals: 1}
  - {key: cider, header: C, decimals: 1}
  - {key: miou, header: mIoU, decimals: 1}
  - {key: iou_s, header: IoU_S, decimals: 1}
rows:
  - label: Ours (w/o ST)
    cell: {config: sweeps/rows/trends/ours.yaml}
    paper: {bleu4: 56.3, cider: 238.1, miou: 60.5, iou_s: 33.5}
  - label: w/o HRES
    cell: {config: sweeps/rows/trends/wo-hres.yaml}
    paper: {bleu4: 55.8, miou: 43.7}
  - label: LLM numeric boxes
    cell: {config: sweeps/rows/trends/llm-numeric.yaml}
    paper: {bleu4: 55.8, miou: 48.9}
  - label: HR frame first
    cell: {config: sweeps/rows/trends/first-frame.yaml}
    paper: {bleu4: 52.5, miou: 50.8}
  - label: w/o alpha
    cell: {config: sweeps/rows/trends/wo-alpha.yaml}
    paper: {bleu4: 54.7, miou: 56.5}
  - label: Ours (video, ST-Adapters)
    cell: {config: sweeps/rows/trends/video.yaml}
    paper: {bleu4: 58.3, cider: 278.5, miou: 59.6, iou_s: 32.4}
# The issue's trend check (issue 7): each claim is "better > worse" on each metric, shown when the
# gap is larger than the spread over seeds. Metrics as the paper reports each finding.
findings:
  - {claim: "HRS encoder on > off", better: "Ours (w/o ST)", worse: "w/o HRES", metrics: [miou, iou_s]}
  - {claim: "query-aware detector > boxes written as numbers", better: "Ours (w/o ST)", worse: "LLM numeric boxes", metrics: [miou]}
  - {claim: "HR frame last > first", better: "Ours (w/o ST)", worse: "HR frame first", metrics: [miou]}
  - {claim: "video with ST-Adapters > image only", better: "Ours (video, ST-Adapters)", worse: "Ours (w/o ST)", metrics: [bleu4, cider]}
  - {claim: "alpha gate on > off", better: "Ours (w/o ST)", worse: "w/o alpha", metrics: [bleu4, miou]}
notes:
  - "Ours (w/o ST): tab:eachmodule (a) / tab:sota 'Ours w/o ST'; IoU_S from tab:multiscale's full row."
  - "w/o HRES: tab:eachmodule (b). LLM numeric: tab:qdh 'LLM'. HR frame first: tab:frame 'first'. w/o alpha: tab:alpha 'w/o'."
  - "Ours (video): tab:sota 'Ours' (with ST-Adapters)."
