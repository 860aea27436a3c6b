# Scale "paper", trajectory QA sweeps: composed after configs/scale/paper.yaml. The data stay those
# of configs/data/trajectory.yaml (nuScenes-derived files: traj_dir / image_root).
model:
  init_args:
    evaluation:
      metrics: [bleu, trajectory]
