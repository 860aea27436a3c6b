# Boxes written as numbers by the LLM (tab:qdh "LLM", Shikra style) instead of the query-aware detector.
model.init_args.vision.st_adapter: false
model.init_args.detector.type: llm_numeric
