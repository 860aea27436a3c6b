# InstructBLIP baseline (Tables sota, applied, shikrard): image only, an instruction-aware Q-Former
# (transformers InstructBlipQFormerModel: the prompt, tokenized by the Q-Former's own tokenizer and
# embedded by its own BERT embeddings, joins the query tokens in its self-attention; the converted
# folder of `python -m hilmd.checkpoints convert --base instructblip` holds both) + its language
# projection, no spatial perception stream. The Q-Former trains, as in InstructBLIP's instruction
# tuning. "+SPS": `--model.init_args.spatial.enabled=true`.
model:
  init_args:
    vision:
      st_adapter: false
    spatial:
      enabled: false
    projection:
      type: qformer
      frozen: false
      instruction_aware: true
      proj_pretrained: null     # its map to the LLM: the converted folder's (or random), never stage 0's
