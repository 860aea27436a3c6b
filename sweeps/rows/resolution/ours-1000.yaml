# Ours at 1000^2: the video at 224^2 and one 1000^2 HR frame through the spatial stream.
model.init_args.vision.st_adapter: true
model.init_args.spatial.enabled: true
data.init_args.video_size: 224
data.init_args.hr_size: 1000
