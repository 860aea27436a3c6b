# Scale "tiny", trajectory QA sweeps: composed after configs/scale/tiny.yaml (the benchmark's ego paths).
model:
  init_args:
    evaluation:
      metrics: [bleu, trajectory]
data:
  class_path: hilmd.data.TrajectoryQADataModule
  init_args:
    drama_root: data/synthetic_tiny
    synthetic: {clips: 1000, seed: 0, width: 512, height: 320, frames: 6}
    video_size: 64
    num_frames: 5
    hr_size: 256
    batch_size: 16
    num_workers: 1
