# The video model (tab:sota "Ours"): ST-Adapters on the 5-frame clip, full spatial perception stream.
model.init_args.vision.st_adapter: true
