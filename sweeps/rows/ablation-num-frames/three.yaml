# Three: three frames sampled uniformly from the last third of the clip, features averaged.
data.init_args.hr_frame: last_third
data.init_args.num_hr_frames: 3
