# HRES = vit_l, ImageNet pre-trained weights from a local path (paper scale: a local directory in $HILMD_VIT_L_PATH;
# smoke / tiny: the paper file's scale_values, the stage-0 substitute or null).
model.init_args.spatial.encoder: vit_l
model.init_args.spatial.pretrained: ${HILMD_VIT_L_PATH}
