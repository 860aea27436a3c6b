# Scale "tiny", Shikra-RD sweeps: composed after configs/scale/tiny.yaml; a synthetic RD set.
data:
  class_path: hilmd.data.ShikraRDDataModule
  init_args:
    data_file: data/shikra_tiny/rd.jsonl
    synthetic: {samples: 800, seed: 0}
    video_size: 64
    num_frames: 5
    hr_size: 256
    batch_size: 16
    num_workers: 1
