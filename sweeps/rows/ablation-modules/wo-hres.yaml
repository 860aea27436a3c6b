# (b) w/o HRES: no high-resolution spatial encoder (the detector falls back to the visual tokens Z_v).
model.init_args.vision.st_adapter: false
model.init_args.spatial.encoder: none
# spatial.config {}: the patch embeddings' own width (64), not the paper CNN's widths / depths (never read).
model.init_args.spatial.config: {}
