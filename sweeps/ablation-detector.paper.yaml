# The paper's tab:qdh, as printed.
kind: paper-table
table: tab:qdh
caption: "Ablation study of the types of the query-aware detector. LLM: boxes as numbers in natural language (Shikra); DETR: the modified DETR decoder."
columns:
  - {key: bleu4, header: B4, decimals: 1}
  - {key: miou, header: mIoU, decimals: 1}
  - {key: avg, header: AVG, decimals: 1}
rows:
  - label: LLM
    cell: {model.init_args.detector.type: llm_numeric}
    paper: {bleu4: 55.8, miou: 48.9, avg: 52.4}
  - label: DETR
    cell: {model.init_args.detector.type: detr}
    paper: {bleu4: 55.8, miou: 56.3, avg: 56.1}
  - label: Ours
    cell: {model.init_args.detector.type: query_aware}
    paper: {bleu4: 56.3, miou: 60.5, avg: 58.4}
    note: default (grey row)
notes:
  - "The text says 'ours performs better than DETR, e.g. 59.6% vs 56.3%': 59.6 is tab:sota's full model (with ST), the table prints 60.5."
  - "The LLM row (numeric boxes) prints 55.8 / 48.9 here but tab:position's Numerical row, the same setting, prints 56.3 / 50.5."
