# The paper's tab:multiscale, as printed.
kind: paper-table
table: tab:multiscale
caption: "Ablation study of multi-scale features {I_i}, i = 1..3. The model performs best when using all scales."
columns:
  - {key: bleu4, header: B4, decimals: 1}
  - {key: miou, header: mIoU, decimals: 1}
  - {key: iou_s, header: IoU_S, decimals: 1}
  - {key: iou_m, header: IoU_M, decimals: 1}
  - {key: iou_l, header: IoU_L, decimals: 1}
rows:
  - label: "I1"
    cell: {model.init_args.spatial.num_scales: 1}
    paper: {bleu4: 54.3, miou: 56.5, iou_s: 26.7, iou_m: 60.8, iou_l: 81.3}
  - label: "I1, I2"
    cell: {model.init_args.spatial.num_scales: 2}
    paper: {bleu4: 55.7, miou: 58.5, iou_s: 28.4, iou_m: 63.8, iou_l: 81.1}
  - label: "I1, I1, I3"
    cell: {model.init_args.spatial.num_scales: 3}
    paper: {bleu4: 56.3, miou: 60.5, iou_s: 33.5, iou_m: 64.1, iou_l: 81.8}
    note: default (grey row)
    typo: "printed 'I1, I1, I3'; the caption and text mean all three scales I1, I2, I3"
notes:
  - "Paper typo: the last row is printed 'I1, I1, I3' and means I1, I2, I3 (all scales)."
  - "The text: all scales reach 33.5 IoU_S, 6.8 above the single scale (33.5 - 26.7 = 6.8), consistent with the table."
