# HRES = resnet101, random initialisation.
model.init_args.spatial.encoder: resnet101
# spatial.config null: the release's shape (the builder's defaults), not configs/hilmd.yaml's widths / depths of
# the paper's CNN, which a ResNetConfig would half-read (depths [2, 2, 2, 2]; smoke / tiny: the paper file's scale_values).
model.init_args.spatial.config: null
