# HRES = vit_b, ImageNet pre-trained weights from a local path (paper scale: a local directory in $HILMD_VIT_B_PATH;
# smoke / tiny: the paper file's scale_values, the stage-0 substitute or null).
model.init_args.spatial.encoder: vit_b
model.init_args.spatial.pretrained: ${HILMD_VIT_B_PATH}
# spatial.config: ViT-B's own shape (a ViTConfig never reads configs/hilmd.yaml's widths /
# depths of the paper's CNN); the pretrained rows read their folder's. Smoke / tiny: the paper file's scale_values.
model.init_args.spatial.config: {hidden_size: 768, num_hidden_layers: 12, num_attention_heads: 12, intermediate_size: 3072}
