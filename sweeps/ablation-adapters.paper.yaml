# The paper's tab:numberofim, transcribed as printed (bold dropped). Keys: DESIGN §6 metrics JSON.
kind: paper-table
table: tab:numberofim
caption: "Ablation study of the number of the P-Adapter. The model performs best when the number is set to 3."
columns:
  - {key: bleu4, header: B4, decimals: 1}
  - {key: miou, header: mIoU, decimals: 1}
  - {key: avg, header: AVG, decimals: 1}
rows:
  - label: "1"
    cell: {model.init_args.spatial.num_p_adapters: 1}
    paper: {bleu4: 55.4, miou: 52.6, avg: 54.0}
  - label: "2"
    cell: {model.init_args.spatial.num_p_adapters: 2}
    paper: {bleu4: 55.6, miou: 57.1, avg: 56.4}
  - label: "3"
    cell: {model.init_args.spatial.num_p_adapters: 3}
    paper: {bleu4: 56.3, miou: 60.5, avg: 58.4}
    note: default (grey row)
  - label: "4"
    cell: {model.init_args.spatial.num_p_adapters: 4}
    paper: {bleu4: 56.2, miou: 60.4, avg: 58.3}
notes:
  - "AVG is the mean of B4 and mIoU; ours is computed the same way."
  - "Rows 1 and 2 repeat tab:frame's `first` / `middle` AVG and (row 2) B4/mIoU values exactly (54.0; 55.6 / 57.1 / 56.4) — printed as is."
