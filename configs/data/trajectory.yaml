# Language trajectory QA (future ego waypoints as text, ADE/FDE). By default from the synthetic
# benchmark's ego trajectories; for nuScenes, set traj_dir / image_root to files in the format of
# hilmd/data/trajectory.py's docstring.
data:
  class_path: hilmd.data.TrajectoryQADataModule
  init_args:
    drama_root: data/synthetic_tiny
    synthetic: {clips: 1000, seed: 0, width: 512, height: 320, frames: 6}
    traj_dir: null
    num_waypoints: 6
    decimals: 2
    video_size: 64
    num_frames: 5
    hr_size: 256
    batch_size: 16
    num_workers: 1
    on_bad_sample: error
