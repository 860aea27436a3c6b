# The paper's tab:combiningframe, as printed.
kind: paper-table
table: tab:combiningframe
caption: "Ablation study of the numbers of sampled frames in the spatial perception branch."
columns:
  - {key: bleu4, header: B4, decimals: 1}
  - {key: miou, header: mIoU, decimals: 1}
  - {key: avg, header: AVG, decimals: 1}
rows:
  - label: One
    cell: {config: sweeps/rows/ablation-num-frames/one.yaml}
    paper: {bleu4: 56.3, miou: 60.5, avg: 58.4}
    note: default (grey row)
  - label: Two
    cell: {config: sweeps/rows/ablation-num-frames/two.yaml}
    paper: {bleu4: 56.3, miou: 60.6, avg: 58.5}
  - label: Three
    cell: {config: sweeps/rows/ablation-num-frames/three.yaml}
    paper: {bleu4: 56.1, miou: 60.9, avg: 58.5}
notes:
  - "The caption says 'performs best when selecting the last frame', but Two and Three print a higher mIoU / AVG; the text calls the difference negligible."
  - "The text lists 'four different frame sampling strategies' and then three."
