# HRES = resnet50, random initialisation.
model.init_args.spatial.encoder: resnet50
