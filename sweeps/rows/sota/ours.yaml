# Ours: HiLM-D with ST-Adapters over the 5-frame video and the 1000^2 HR frame.
model.init_args.vision.st_adapter: true
