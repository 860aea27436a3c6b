# HRES = resnet101, random initialisation.
model.init_args.spatial.encoder: resnet101
