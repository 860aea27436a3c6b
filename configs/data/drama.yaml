# Real DRAMA (paper scale): DRAMA_ROOT holds integrated_output_v2.json and combined/.
# The official-format split is built into $DRAMA_ROOT/rolisp on first use, or point rolisp_dir at
# the official files.
data:
  class_path: hilmd.data.DramaRolispDataModule
  init_args:
    drama_root: $DRAMA_ROOT  # expanded by the DataModule
    rolisp_dir: null
    video_size: 224
    num_frames: 5
    hr_size: 1000
    hr_frame: last
    num_hr_frames: 1
    batch_size: 8
    num_workers: 8
    on_bad_sample: error
