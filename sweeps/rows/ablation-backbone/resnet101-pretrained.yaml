# HRES = resnet101, ImageNet pre-trained weights from a local path (paper scale: a local directory in $HILMD_RESNET101_PATH;
# smoke / tiny: the paper file's scale_values, the stage-0 substitute or null).
model.init_args.spatial.encoder: resnet101
model.init_args.spatial.pretrained: ${HILMD_RESNET101_PATH}
