# HRES = resnet50, random initialisation.
model.init_args.spatial.encoder: resnet50
# spatial.config: ResNet-50's own depths (the builder's defaults give its widths), not configs/hilmd.yaml's
# widths / depths of the paper's CNN, which a ResNetConfig would half-read (depths [2, 2, 2, 2]).
# Smoke / tiny: the paper file's scale_values.
model.init_args.spatial.config: {depths: [3, 4, 6, 3]}
