# Scale "smoke", Shikra-RD sweeps: composed after configs/scale/smoke.yaml; a small synthetic RD set.
data:
  class_path: hilmd.data.ShikraRDDataModule
  init_args:
    data_file: data/shikra_smoke/rd.jsonl
    synthetic: {samples: 24, seed: 0}
    video_size: 32
    num_frames: 5
    hr_size: 64
    batch_size: 4
    num_workers: 0
