# The paper's tab:alpha, as printed.
kind: paper-table
table: tab:alpha
caption: "Ablation study of alpha in Eq. 2. w/ and w/o indicate with and without alpha."
columns:
  - {key: bleu4, header: B4, decimals: 1}
  - {key: miou, header: mIoU, decimals: 1}
  - {key: avg, header: AVG, decimals: 1}
rows:
  - label: w/o
    cell: {model.init_args.spatial.alpha_gate: false}
    paper: {bleu4: 54.7, miou: 56.5, avg: 55.6}
  - label: w/
    cell: {model.init_args.spatial.alpha_gate: true}
    paper: {bleu4: 56.3, miou: 60.5, avg: 58.4}
    note: default (grey row)
notes:
  - "The text: alpha gives +1.6 B4 and +4.0 mIoU, consistent with the table."
