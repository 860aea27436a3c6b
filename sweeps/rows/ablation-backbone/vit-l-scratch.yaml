# HRES = vit_l, random initialisation.
model.init_args.spatial.encoder: vit_l
