# (d) w/o P: no P-Adapter, so the HR features reach only the detector, not the MLLM.
model.init_args.vision.st_adapter: false
model.init_args.spatial.num_p_adapters: 0
