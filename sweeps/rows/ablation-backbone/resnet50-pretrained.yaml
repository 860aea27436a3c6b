# HRES = resnet50, ImageNet pre-trained weights from a local path (paper scale: a local directory in $HILMD_RESNET50_PATH;
# smoke / tiny: the paper file's scale_values, the stage-0 substitute or null).
model.init_args.spatial.encoder: resnet50
model.init_args.spatial.pretrained: ${HILMD_RESNET50_PATH}
# spatial.config: ResNet-50's own depths (the builder's defaults give its widths), not configs/hilmd.yaml's
# widths / depths of the paper's CNN, which a ResNetConfig would half-read (depths [2, 2, 2, 2]).
# Smoke / tiny: the paper file's scale_values.
model.init_args.spatial.config: {depths: [3, 4, 6, 3]}
