# The synthetic DRAMA-format benchmark of the tiny scale (DESIGN §4): ~1,000 clips, generated into
# drama_root on first use (about a minute, ~120 MB), then built into the official ROLISP split.
data:
  class_path: hilmd.data.DramaRolispDataModule
  init_args:
    drama_root: data/synthetic_tiny
    synthetic: {clips: 1000, seed: 0, width: 512, height: 320, frames: 6}
    video_size: 64
    num_frames: 5
    hr_size: 192
    hr_frame: last
    num_hr_frames: 1
    batch_size: 16
    num_workers: 1
    on_bad_sample: error
