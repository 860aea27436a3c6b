# The first frame of the clip as the HR frame (tab:frame "first") instead of the last.
model.init_args.vision.st_adapter: false
data.init_args.hr_frame: first
