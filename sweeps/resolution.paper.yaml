# The paper's fig:compare (a figure, not a table). Its B4 and mIoU values (panels c, d) are drawn,
# not printed, so they are not transcribed; the text gives the baseline's FLOPs (x 1e10) at 224^2
# and 1000^2 and says the baseline runs out of memory above 400^2. Ours: the cell's metrics and its
# process's peak RSS and wall time at our scale; FLOPs come from `python -m hilmd.profile`.
kind: paper-figure
table: fig:compare
caption: "Comparison of the baseline and ours across different resolution inputs: (a) FLOPs, (b) memory, (c) B4, (d) mIoU against resolution. OOM: out of memory (V100, batch 1)."
# our compute: `python -m hilmd.profile` at the paper's model sizes (make figure-resolution-cost),
# the series' model at the row's resolution, in the paper's unit: multiply-adds (its "FLOPs x 1e10"
# are multiply-adds, docs/profile.md), shown as G MACs (paper value x 10)
plot: {kind: line, xlabel: "input resolution (side, px)", profile: {Baseline: baseline, Ours: hilmd}}
columns:
  - {key: bleu4, header: B4, decimals: 1}
  - {key: miou, header: mIoU, decimals: 1}
  - {key: flops, header: compute (G MACs), unit: "multiply-adds (G MACs)", ours: profile, paper_scale: 10, decimals: 0, paper_decimals: 1}
  - {key: peak_rss_gib, header: peak RSS GiB (ours), ours: _peak_rss_gib, decimals: 2}
  - {key: wall_time_s, header: wall s (ours), ours: _wall_time_s, decimals: 0}
rows:
  - label: "Baseline 224^2"
    series: Baseline
    x: 224
    cell: {config: sweeps/rows/resolution/baseline-224.yaml}
    paper: {flops: 156.9}
  - label: "Baseline 400^2"
    series: Baseline
    x: 400
    cell: {config: sweeps/rows/resolution/baseline-400.yaml}
    paper: {}
  - label: "Baseline 672^2"
    series: Baseline
    x: 672
    cell: {config: sweeps/rows/resolution/baseline-672.yaml}
    paper: {oom: true}
  - label: "Baseline 1000^2"
    series: Baseline
    x: 1000
    cell: {config: sweeps/rows/resolution/baseline-1000.yaml}
    paper: {flops: 2040.2, oom: true}
  - label: "Ours 224^2"
    series: Ours
    x: 224
    cell: {config: sweeps/rows/resolution/ours-224.yaml}
    paper: {}
  - label: "Ours 400^2"
    series: Ours
    x: 400
    cell: {config: sweeps/rows/resolution/ours-400.yaml}
    paper: {}
  - label: "Ours 672^2"
    series: Ours
    x: 672
    cell: {config: sweeps/rows/resolution/ours-672.yaml}
    paper: {}
  - label: "Ours 1000^2"
    series: Ours
    x: 1000
    cell: {config: sweeps/rows/resolution/ours-1000.yaml}
    paper: {}
scale_values:
  smoke:
    model.init_args.vision.input_size: {224: 32, 400: 32, 672: 64, 1000: 64}
    data.init_args.video_size: {224: 32, 400: 32, 672: 64, 1000: 64}
    data.init_args.hr_size: {224: 32, 400: 32, 672: 64, 1000: 64}
  tiny:
    model.init_args.vision.input_size: {224: 64, 400: 96, 672: 160, 1000: 256}
    data.init_args.video_size: {224: 64, 400: 96, 672: 160, 1000: 256}
    data.init_args.hr_size: {224: 64, 400: 96, 672: 160, 1000: 256}
notes:
  - "Resolutions 224, 400, 672, 1000 are chosen here: the text names 224^2, 400^2 (the baseline's OOM limit) and 1000^2; the figure's other ticks are not in the source."
  - "The text: baseline FLOPs grow from 156.9 to 2040.2 (x 1e10, '13 times') from 224^2 to 1000^2; ours grow 1.05 times; the baseline is OOM above 400^2 (paper: oom true), so its 672^2 and 1000^2 B4 / mIoU do not exist in the paper (the 1000^2 FLOPs are computed, not run)."
  - "The baseline rows feed the whole video at the row's resolution: the vision tower must interpolate its position embeddings for frames other than its image_size (model.init_args.vision.input_size); the Ours rows change only the HR frame."
