# HiLM-D as the paper's ablations run it: MiniGPT-4 without ST-Adapters, full spatial perception stream.
model.init_args.vision.st_adapter: false
