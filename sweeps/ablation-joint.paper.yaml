# The paper's tab:joint, as printed.
table: tab:joint
caption: "Ablation study of joint training of detection and caption tasks."
columns:
  - {key: bleu4, header: B4, decimals: 1}
  - {key: miou, header: mIoU, decimals: 1}
  - {key: avg, header: AVG, decimals: 1}
rows:
  - label: independent
    cell: {model.init_args.loss.mode: independent}
    paper: {bleu4: 54.3, miou: 52.5, avg: 53.4}
  - label: joint
    cell: {model.init_args.loss.mode: joint}
    paper: {bleu4: 56.3, miou: 60.5, avg: 58.4}
    note: default (grey row)
