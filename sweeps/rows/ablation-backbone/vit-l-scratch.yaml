# HRES = vit_l, random initialisation.
model.init_args.spatial.encoder: vit_l
# spatial.config {}: the release's shape (the builder's defaults) at every scale, not configs/hilmd.yaml's
# widths / depths of the paper's CNN (a ViTConfig never reads them).
model.init_args.spatial.config: {}
