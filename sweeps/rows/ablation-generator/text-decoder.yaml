# A non-LLM caption decoder trained from scratch (transformer, as ADAPT's).
model.init_args.llm.kind: text_decoder
