# LLaVA-1.5 (configs/base/llava15.yaml's keys, as row keys so that the paper file's scale_values
# replace the release folder at smoke / tiny): every frame with ST-Adapters (LLaVA has no temporal path), no spatial perception stream.
model.init_args.vision.kind: llava
model.init_args.vision.pretrained: null
model.init_args.vision.st_adapter: true
model.init_args.spatial.enabled: false
model.init_args.projection.type: llava_mlp
model.init_args.projection.pretrained: null
model.init_args.projection.proj_pretrained: null
model.init_args.llm.kind: llava
model.init_args.llm.pretrained: ${HILMD_LLAVA15_PATH}
model.init_args.llm.config: {model_type: llava, vision_feature_layer: -2, vision_feature_select_strategy: default}   # what the folder must be (checked); smoke: the random config
model.init_args.prompt.template: llava15
data.init_args.video_size: 336
