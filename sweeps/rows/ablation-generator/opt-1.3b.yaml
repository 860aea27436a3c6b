# OPT-1.3B as the frozen LLM. Paper scale: a local OPT-1.3B directory in $HILMD_OPT_PATH (expanded
# like configs/hilmd.yaml's $HILMD_LLM_PATH; never fetched). Smoke / tiny: the paper file's
# scale_values replace it by null (the scale's tiny LLM), so there this row repeats the Vicuna row.
model.init_args.llm.kind: causal_lm
model.init_args.llm.pretrained: ${HILMD_OPT_PATH}
model.init_args.llm.tokenizer: ${HILMD_OPT_PATH}
