# Shikra*, approximated: an image MLLM (MiniGPT-4-like: no spatial stream, no ST-Adapters) that writes
# the box as numbers in its answer. Shikra's own pre-training on detection data is not reproduced,
# so this row is expected below the paper's 50.3 mIoU.
model.init_args.vision.st_adapter: false
model.init_args.spatial.enabled: false
model.init_args.detector.type: llm_numeric
