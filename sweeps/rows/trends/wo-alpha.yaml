# P-Adapters without the alpha gate (tab:alpha "w/o"): the cross-attention output is added ungated.
model.init_args.vision.st_adapter: false
model.init_args.spatial.alpha_gate: false
