# The paper's tab:joint, as printed.
kind: paper-table
table: tab:joint
caption: "Ablation study of joint training of detection and caption tasks."
columns:
  - {key: bleu4, header: B4, decimals: 1}
  - {key: miou, header: mIoU, decimals: 1}
  - {key: avg, header: AVG, decimals: 1}
rows:
  - label: caption task
    cell: {model.init_args.loss.mode: caption_only}
    paper: {}
    note: "the independent row's caption model: trained on L_cap alone (its detector never trains; its boxes are not used)"
  - label: detection task
    cell: {model.init_args.loss.mode: detection_only}
    paper: {}
    note: "the independent row's detection model: trained on lambda_det * L_det alone; at test its query H is read from its own generated answer, as in joint (its captions are not used)"
  - label: independent
    compose: {captions: caption task, boxes: detection task}
    paper: {bleu4: 54.3, miou: 52.5, avg: 53.4}
    note: "not run itself: per seed, the caption metrics of the caption task, the box metrics of the detection task"
  - label: joint
    cell: {model.init_args.loss.mode: joint}
    paper: {bleu4: 56.3, miou: 60.5, avg: 58.4}
    note: default (grey row)
notes:
  - "Independent = two separately trained models, one per task, as the paper compares them: the caption task (loss.mode caption_only, L_cap alone) and the detection task (loss.mode detection_only, lambda_det * L_det alone; the LLM still runs teacher-forced to give H and L_det's gradient reaches everything that produced H and I). The independent row is composed per seed: B4 (and every caption metric) from the caption task, mIoU (and every box metric) from the detection task, AVG from the two."
