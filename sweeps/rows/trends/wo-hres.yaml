# w/o HRES (tab:eachmodule b): the HR frame enters only as linear patch embeddings, no CNN hierarchy.
model.init_args.vision.st_adapter: false
model.init_args.spatial.encoder: none
# spatial.config {}: the patch embeddings' own width (64), not the paper CNN's widths / depths (never read).
model.init_args.spatial.config: {}
