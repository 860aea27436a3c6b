# A non-LLM caption decoder trained from scratch (transformer, as ADAPT's), reading the same visual
# tokens. Paper scale: 12 layers, 768 wide, 12 heads, a gated MLP of 2048 (3 matrices: as many
# weights as BERT's 3072-wide 2-matrix MLP), i.e. 85M parameters in its blocks and 49M in its
# 32k-token embedding and output head: the size of ADAPT's caption transformer (BERT-base: 12 x 768,
# 85M in the blocks, 110M with its 30.5k-word embeddings), with Vicuna-7B's tokenizer so that it
# writes the captions in the same tokens as the LLM rows. Nothing pretrained: the inherited
# llm.pretrained is cleared (HiLMD refuses a text_decoder with weights), and so is the frozen LLM's
# float16 (its weights train: fp32, under the scale's bf16-mixed precision). Smoke / tiny: the paper
# file's scale_values give it the scale's LLM shape and tokenizer.
model.init_args.llm.kind: text_decoder
model.init_args.llm.pretrained: null
model.init_args.llm.tokenizer: ${HILMD_LLM_PATH}
model.init_args.llm.config: {model_type: llama, hidden_size: 768, intermediate_size: 2048, num_hidden_layers: 12,
                             num_attention_heads: 12, num_key_value_heads: 12, max_position_embeddings: 1024}
model.init_args.llm.dtype: null
