# The paper's tab:frame, as printed.
kind: paper-table
table: tab:frame
caption: "Ablation study of the frame selected from the video. The model performs best when selecting the last frame."
columns:
  - {key: bleu4, header: B4, decimals: 1}
  - {key: miou, header: mIoU, decimals: 1}
  - {key: avg, header: AVG, decimals: 1}
rows:
  - label: first
    cell: {data.init_args.hr_frame: first}
    paper: {bleu4: 52.5, miou: 50.8, avg: 54.0}
    inconsistent: [avg]  # printed 54.0; (52.5 + 50.8) / 2 = 51.65
  - label: middle
    cell: {data.init_args.hr_frame: middle}
    paper: {bleu4: 55.6, miou: 57.1, avg: 56.4}
  - label: last
    cell: {data.init_args.hr_frame: last}
    paper: {bleu4: 56.3, miou: 60.5, avg: 58.4}
    note: default (grey row)
notes:
  - "HR-frame sources: `last` is the keyframe PNG (DRAMA's full-resolution last frame); `first` and `middle` come from movie.gif, the clip at half resolution, upsampled to the HR size (DRAMA ships no other frame at full resolution). The paper does not say where its first / middle frames came from, so part of `last`'s lead may be resolution."
  - "Paper typo: `first` prints AVG 54.0, but (52.5 + 50.8) / 2 = 51.65 (54.0 is tab:numberofim's row 1 AVG). Transcribed as printed."
  - "The text says last beats first / middle by 4.4% and 2.0% (AVG: 58.4 - 54.0 = 4.4, 58.4 - 56.4 = 2.0), i.e. it uses the printed 54.0."
