# (a) Ours: the full spatial perception stream on MiniGPT-4, without ST-Adapters (the ablations' base).
model.init_args.vision.st_adapter: false
model.init_args.spatial.enabled: true
