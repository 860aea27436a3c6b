# The paper's tab:sota as printed (bold, grey cells and \rev dropped). Keys: DESIGN §6 metrics JSON;
# llm_judge is on the paper's 0-5 scale. "-" cells are left out.
kind: paper-table
table: tab:sota
caption: "Comparison with the state-of-the-art. AVG is the average value of B4 and mIoU. * pre-trained on large object detection datasets."
columns:
  - {key: resolution, header: Resolution, ours: null}
  - {key: bleu4, header: B4, decimals: 1}
  - {key: meteor, header: M, decimals: 1}
  - {key: cider, header: C, decimals: 1}
  - {key: spice, header: S, decimals: 1}
  - {key: llm_judge, header: LLM, decimals: 2}
  - {key: miou, header: mIoU, decimals: 1}
  - {key: iou_s, header: IoU_S, decimals: 1}
  - {key: iou_m, header: IoU_M, decimals: 1}
  - {key: iou_l, header: IoU_L, decimals: 1}
  - {key: avg, header: AVG, decimals: 1}
rows:
  - label: BLIP-2
    group: Image
    cell: {config: configs/base/blip2.yaml}
    paper: {resolution: "224 x 224", bleu4: 46.1, meteor: 34.3, cider: 194.7, spice: 50.7, llm_judge: 3.02, miou: 46.3, iou_s: 8.1, iou_m: 60.2, iou_l: 73.7, avg: 46.2}
  - label: InstructBLIP
    group: Image
    cell: {config: configs/base/instructblip.yaml}
    paper: {resolution: "224 x 224", bleu4: 49.9, meteor: 37.9, cider: 205.0, spice: 50.9, llm_judge: 3.14, miou: 47.8, iou_s: 9.1, iou_m: 62.2, iou_l: 74.5, avg: 48.9}
  - label: MiniGPT-4
    group: Image
    cell: {config: configs/base/minigpt4.yaml}
    paper: {resolution: "224 x 224", bleu4: 50.5, meteor: 36.1, cider: 208.8, spice: 49.2, llm_judge: 3.27, miou: 46.3, iou_s: 9.0, iou_m: 63.1, iou_l: 72.2, avg: 48.4}
  - label: Shikra*
    group: Image
    cell: {config: sweeps/rows/sota/shikra.yaml}
    paper: {resolution: "224 x 224", bleu4: 49.8, meteor: 37.7, cider: 204.7, spice: 50.7, llm_judge: 3.28, miou: 50.3, iou_s: 10.4, iou_m: 59.5, iou_l: 73.8, avg: 50.1}
    note: "approximation: numeric boxes in the answer, without Shikra's detection pre-training"
  - label: LLaVA-1.5
    group: Image
    run: false
    paper: {resolution: "336 x 336", bleu4: 50.3, meteor: 38.5, cider: 213.6, spice: 52.3, llm_judge: 3.31, miou: 47.2, iou_s: 8.0, iou_m: 62.1, iou_l: 74.2, avg: 48.8}
  - label: Monkey
    group: Image
    run: false
    paper: {resolution: "1344 x 896", bleu4: 53.2, meteor: 37.4, cider: 210.7, spice: 50.5, llm_judge: 3.39, miou: 51.8, iou_s: 15.5, iou_m: 60.5, iou_l: 76.8, avg: 52.5}
  - label: Qwen-VL
    group: Image
    run: false
    paper: {resolution: "448 x 448", bleu4: 54.5, meteor: 38.2, cider: 218.6, spice: 51.3, llm_judge: 3.41, miou: 50.8, iou_s: 12.8, iou_m: 58.7, iou_l: 77.9, avg: 52.7}
  - label: LLaVA-Next
    group: Image
    run: false
    paper: {resolution: "672 x 672", bleu4: 55.2, meteor: 38.5, cider: 220.6, spice: 52.2, llm_judge: 3.38, miou: 49.5, iou_s: 13.8, iou_m: 57.2, iou_l: 74.5, avg: 52.3}
  - label: Ours w/o ST
    group: Image
    cell: {config: sweeps/rows/sota/ours-wo-st.yaml}
    paper: {resolution: "1000 x 1000", bleu4: 56.3, meteor: 40.0, cider: 238.1, spice: 54.5, llm_judge: 3.50, miou: 60.5, iou_s: 33.5, iou_m: 64.1, iou_l: 81.8, avg: 58.4}
  - label: eP-ALM
    group: Video
    run: false
    paper: {resolution: "224 x 224", bleu4: 51.4, meteor: 38.0, cider: 225.1, spice: 52.8, llm_judge: 3.36, miou: 43.2, iou_s: 7.2, iou_m: 56.8, iou_l: 68.8, avg: 47.3}
  - label: Video-LLaMA
    group: Video
    cell: {config: configs/base/video_llama.yaml}
    paper: {resolution: "224 x 224", bleu4: 53.9, meteor: 37.8, cider: 229.5, spice: 52.6, llm_judge: 3.42, miou: 42.8, iou_s: 6.9, iou_m: 55.3, iou_l: 67.9, avg: 48.4}
  - label: Video-LLaMA 2
    group: Video
    run: false
    paper: {resolution: "336 x 336", bleu4: 54.6, meteor: 38.9, cider: 234.8, spice: 53.7, llm_judge: 3.44, miou: 45.2, iou_s: 7.6, iou_m: 57.8, iou_l: 70.3, avg: 49.9}
  - label: Ours
    group: Video
    cell: {config: sweeps/rows/sota/ours.yaml}
    paper: {resolution: "1000 x 1000", bleu4: 58.3, meteor: 41.6, cider: 278.5, spice: 57.5, llm_judge: 3.62, miou: 59.6, iou_s: 32.4, iou_m: 62.8, iou_l: 82.5, avg: 58.9}
  - label: ADAPT
    group: Specialist SOTAs
    run: false
    paper: {resolution: "224 x 224", bleu4: 57.9, meteor: 38.9, cider: 240.6, spice: 53.5, llm_judge: 3.48}
  - label: Grounding-Dino
    group: Specialist SOTAs
    run: false
    paper: {resolution: "1000 x 1000", miou: 58.6, iou_s: 2.6, iou_m: 70.5, iou_l: 93.2}
notes:
  - "The paper's '-' cells (ADAPT's detection and AVG; Grounding-Dino's captioning, LLM and AVG) are left empty."
  - "SPICE needs Java and LLM needs a judge model: where the metrics JSON has no `spice` / `llm_judge`, our cell shows '–'."
  - "All systems in the paper use a 7B LLM and the query-aware detector on Z_v where they cannot detect (all but Shikra and Qwen-VL)."
  - "Ours w/o ST is the ablations' base model: its numbers recur as the default row of every ablation table."
