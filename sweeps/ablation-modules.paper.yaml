# The paper's tab:eachmodule, as printed (bold and the red deltas dropped).
kind: paper-table
table: tab:eachmodule
caption: "Ablation study of modules in the spatial perception stream. HRES and QDA mean the high-resolution spatial encoder and the query-aware detector; P the P-Adapter."
columns:
  - {key: bleu4, header: B4, decimals: 1}
  - {key: miou, header: mIoU, decimals: 1}
  - {key: avg, header: AVG, decimals: 1}
rows:
  - label: (a) Ours
    cell: {config: sweeps/rows/ablation-modules/ours.yaml}
    paper: {bleu4: 56.3, miou: 60.5, avg: 58.4}
  - label: (b) w/o HRES
    cell: {config: sweeps/rows/ablation-modules/wo-hres.yaml}
    paper: {bleu4: 55.8, miou: 43.7, avg: 49.8}
  - label: (c) w/o QDA
    cell: {config: sweeps/rows/ablation-modules/wo-qda.yaml}
    paper: {bleu4: 56.1, miou: 47.5, avg: 51.8}
  - label: (d) w/o P
    cell: {config: sweeps/rows/ablation-modules/wo-p.yaml}
    paper: {bleu4: 53.1, miou: 53.8, avg: 53.5}
  - label: (e) Baseline
    cell: {config: configs/base/minigpt4.yaml}
    paper: {bleu4: 50.5, miou: 46.3, avg: 48.4}
notes:
  - "Printed deltas: (b) mIoU -16.8, (c) mIoU -13.0, (d) B4 -3.2 / mIoU -6.7 (all against (a)); (e) B4 -4.0 / mIoU -19.1 match no difference in the table (against (a): -5.8 / -14.2) — transcribed as printed, not used."
  - "The text compares 'lines a and f'; the table has rows (a)-(e) only (typo for (e))."
  - "(e) Baseline = MiniGPT-4 with the query-aware detector on Z_v, the same numbers as MiniGPT-4 in tab:sota."
