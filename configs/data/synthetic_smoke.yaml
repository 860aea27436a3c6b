# A few synthetic clips at tiny sizes: every code path runs in seconds (CI, tests).
data:
  class_path: hilmd.data.DramaRolispDataModule
  init_args:
    drama_root: data/synthetic_smoke
    synthetic: {clips: 24, seed: 0, width: 192, height: 120, frames: 6}
    video_size: 32
    num_frames: 5
    hr_size: 64
    hr_frame: last
    num_hr_frames: 1
    batch_size: 4
    num_workers: 0
    on_bad_sample: error
