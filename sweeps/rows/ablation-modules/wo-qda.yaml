# (c) w/o QDA: the query-aware detector replaced by a plain MLP head.
model.init_args.vision.st_adapter: false
model.init_args.detector.type: mlp
