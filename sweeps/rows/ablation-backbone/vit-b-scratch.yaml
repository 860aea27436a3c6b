# HRES = vit_b, random initialisation.
model.init_args.spatial.encoder: vit_b
