# Vicuna-7B (the default LLM of configs/hilmd.yaml / the scale overlay).
model.init_args.llm.kind: causal_lm
