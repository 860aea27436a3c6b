# One: the last frame (the default).
data.init_args.hr_frame: last
data.init_args.num_hr_frames: 1
