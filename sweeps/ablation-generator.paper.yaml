# The paper's tab:generator, as printed.
kind: paper-table
table: tab:generator
caption: "Effect of different caption generators. Default: Vicuna-7B."
columns:
  - {key: bleu4, header: B4, decimals: 1}
  - {key: miou, header: mIoU, decimals: 1}
rows:
  - label: OPT-1.3B
    group: LLM
    cell: {config: sweeps/rows/ablation-generator/opt-1.3b.yaml}
    paper: {bleu4: 54.8, miou: 58.3}
  - label: Vicuna-7B
    group: LLM
    cell: {config: sweeps/rows/ablation-generator/vicuna-7b.yaml}
    paper: {bleu4: 56.3, miou: 60.5}
    note: default (grey row)
  - label: ADAPT
    group: Decoder
    cell: {config: sweeps/rows/ablation-generator/text-decoder.yaml}
    paper: {bleu4: 52.6, miou: 54.9}
    note: "our `llm.kind: text_decoder` (transformer decoder from scratch)"
  - label: DRAMA
    group: Decoder
    run: false
    paper: {bleu4: 51.3, miou: 53.8}
    note: "DRAMA's own (LSTM) decoder is not built; the one from-scratch decoder stands in the ADAPT row"
scale_values:
  # OPT: the scale's one tiny LLM (smoke: random from configs/scale/smoke.yaml; tiny: stage 0's).
  # The text decoder: the scale's LLM shape, random, with the scale's tokenizer.
  smoke:
    model.init_args.llm.pretrained: {"${HILMD_OPT_PATH}": null}
    model.init_args.llm.tokenizer: {"${HILMD_OPT_PATH}": null, "${HILMD_LLM_PATH}": null}
    model.init_args.llm.config:
      '{"model_type": "llama", "hidden_size": 768, "intermediate_size": 2048, "num_hidden_layers": 12, "num_attention_heads": 12, "num_key_value_heads": 12, "max_position_embeddings": 1024}':
           {model_type: llama, hidden_size: 32, intermediate_size: 64, num_hidden_layers: 2, num_attention_heads: 2,
            num_key_value_heads: 2, max_position_embeddings: 256}
  tiny:
    model.init_args.llm.pretrained: {"${HILMD_OPT_PATH}": artifacts/tiny-v3/llm}
    model.init_args.llm.tokenizer: {"${HILMD_OPT_PATH}": null, "${HILMD_LLM_PATH}": artifacts/tiny-v3/tokenizer}
    model.init_args.llm.config:
      '{"model_type": "llama", "hidden_size": 768, "intermediate_size": 2048, "num_hidden_layers": 12, "num_attention_heads": 12, "num_key_value_heads": 12, "max_position_embeddings": 1024}':
           {model_type: llama, hidden_size: 256, intermediate_size: 688, num_hidden_layers: 4, num_attention_heads: 4,
            num_key_value_heads: 4, max_position_embeddings: 512}
notes:
  - "The text: Vicuna-7B beats ADAPT / DRAMA by 3.7 / 5.0 B4 and OPT-1.3B by 1.5 B4 / 2.2 mIoU, consistent with the table."
  - "At smoke / tiny scale both LLM rows use the scale's one tiny LLM; only the LLM-vs-decoder contrast is tested there."
