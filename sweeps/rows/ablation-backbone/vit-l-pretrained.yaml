# HRES = vit_l, ImageNet pre-trained weights from a local path (paper scale: a local directory in $HILMD_VIT_L_PATH;
# smoke / tiny: the paper file's scale_values, the stage-0 substitute or null).
model.init_args.spatial.encoder: vit_l
model.init_args.spatial.pretrained: ${HILMD_VIT_L_PATH}
# spatial.config {}: the release's shape (the builder's defaults) at every scale, not configs/hilmd.yaml's
# widths / depths of the paper's CNN (a ViTConfig never reads them).
model.init_args.spatial.config: {}
