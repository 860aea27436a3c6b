# Baseline at 400^2: MiniGPT-4 with ST-Adapters, no spatial stream, the whole video at 400^2.
model.init_args.vision.st_adapter: true
model.init_args.spatial.enabled: false
data.init_args.video_size: 400
model.init_args.vision.input_size: 400  # the ViT runs at 400^2 (interpolated position embeddings)
