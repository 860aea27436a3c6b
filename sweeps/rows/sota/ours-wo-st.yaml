# Ours w/o ST: HiLM-D on the last frame only (no ST-Adapters), 1000^2 HR frame.
model.init_args.vision.st_adapter: false
