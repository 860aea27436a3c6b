# Qwen2.5-VL-7B-Instruct (configs/base/qwen2_5_vl.yaml's keys, written by the Qwen branch h-qwen, as
# row keys so that the paper file's scale_values replace the release folder): its video input at 448², no spatial perception stream.
model.init_args.vision.kind: qwen2_5_vl
model.init_args.vision.pretrained: null
model.init_args.vision.st_adapter: false
model.init_args.vision.input_size: 448
model.init_args.spatial.enabled: false
model.init_args.spatial.num_p_adapters: 4          # Qwen's 4 full-attention blocks (7, 15, 23, 31 in the 7B), with the stream
model.init_args.projection.type: qwen2_5_vl_merger
model.init_args.projection.pretrained: null
model.init_args.projection.proj_pretrained: null
model.init_args.llm.kind: qwen2_5_vl
model.init_args.llm.pretrained: ${HILMD_QWEN2_5_VL_PATH}
model.init_args.llm.dtype: bfloat16             # the release's own dtype (its config.json torch_dtype)
model.init_args.llm.config: {model_type: qwen2_5_vl}   # what the folder must be (checked); smoke: the random config
model.init_args.prompt.template: qwen2_5_vl
data.init_args.video_size: 448
