# Scale "smoke", trajectory QA sweeps: composed after configs/scale/smoke.yaml.
model:
  init_args:
    evaluation:
      metrics: [bleu, trajectory]
data:
  class_path: hilmd.data.TrajectoryQADataModule
  init_args:
    drama_root: data/synthetic_smoke
    synthetic: {clips: 24, seed: 0, width: 192, height: 120, frames: 6}
    video_size: 32
    num_frames: 5
    hr_size: 64
    batch_size: 4
    num_workers: 0
