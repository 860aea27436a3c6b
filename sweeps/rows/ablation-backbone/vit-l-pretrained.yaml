# HRES = vit_l, ImageNet pre-trained weights from a local path (paper scale: a local directory in $HILMD_VIT_L_PATH;
# smoke / tiny: the paper file's scale_values, the stage-0 substitute or null).
model.init_args.spatial.encoder: vit_l
model.init_args.spatial.pretrained: ${HILMD_VIT_L_PATH}
# spatial.config: ViT-L's own shape (a ViTConfig never reads configs/hilmd.yaml's widths /
# depths of the paper's CNN); the pretrained rows read their folder's. Smoke / tiny: the paper file's scale_values.
model.init_args.spatial.config: {hidden_size: 1024, num_hidden_layers: 24, num_attention_heads: 16, intermediate_size: 4096}
