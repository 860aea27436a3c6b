# A non-LLM caption decoder trained from scratch (transformer, as ADAPT's), reading the same visual
# tokens. Paper scale: 12 layers, 768 wide, 12 heads, MLP 3072 (85M parameters in its blocks, 49M
# in its 32k-token embedding and output head): the size of ADAPT's caption transformer (BERT-base:
# 12 x 768, 85M in the blocks, 110M with its 30.5k-word embeddings), with Vicuna-7B's tokenizer so
# that it writes the captions in the same tokens as the LLM rows. Nothing pretrained: the inherited
# llm.pretrained is cleared (HiLMD refuses a text_decoder with weights). Smoke / tiny: the paper
# file's scale_values give it the scale's LLM shape and tokenizer.
model.init_args.llm.kind: text_decoder
model.init_args.llm.pretrained: null
model.init_args.llm.tokenizer: ${HILMD_LLM_PATH}
model.init_args.llm.config: {model_type: llama, hidden_size: 768, intermediate_size: 3072, num_hidden_layers: 12,
                             num_attention_heads: 12, num_key_value_heads: 12, max_position_embeddings: 1024}
