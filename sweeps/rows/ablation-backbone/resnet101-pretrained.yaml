# HRES = resnet101, ImageNet pre-trained weights from a local path (paper scale: a local directory in $HILMD_RESNET101_PATH;
# smoke / tiny: the paper file's scale_values, the stage-0 substitute or null).
model.init_args.spatial.encoder: resnet101
model.init_args.spatial.pretrained: ${HILMD_RESNET101_PATH}
# spatial.config: ResNet-101's own depths (the builder's defaults give its widths), not configs/hilmd.yaml's
# widths / depths of the paper's CNN, which a ResNetConfig would half-read (depths [2, 2, 2, 2]).
# Smoke / tiny: the paper file's scale_values.
model.init_args.spatial.config: {depths: [3, 4, 23, 3]}
