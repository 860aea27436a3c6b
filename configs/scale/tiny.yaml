# Scale "tiny" (the default of `make table-*`): the synthetic DRAMA-format benchmark (DESIGN §4)
# and the tiny substitutes pretrained offline by stage 0 (`make artifacts`, artifacts/tiny-v3):
# a tiny CLIP vision tower (4 blocks, 128 wide, 64² frames, 8² patches), a tiny Llama (4 layers,
# 256 wide) with its own BPE tokenizer, tiny ResNet-50 / ViT-B backbones for Table HRES.
# Sized so that one run of the full HiLM-D (fit, then test) takes a few minutes on a 2-core CPU.
# Composed last; the sweep runner puts it there and builds the artifacts first.
model:
  init_args:
    vision:
      kind: clip
      pretrained: artifacts/tiny-v3/clip_vision
      config: null
      st_adapter_dim: 32
      pool_tokens: 16
    spatial:
      config: {widths: [32, 64, 128, 256], depths: [1, 1, 1, 1]}
      dim: 128
      num_heads: 4
    projection:
      type: linear
      pretrained: null                          # no Q-Former at this scale (the Q-Former rows: random, below)
      proj_pretrained: artifacts/tiny-v3/projection  # aligned with the LLM in stage 0 (MiniGPT-4's llama_proj)
      # the Q-Former rows (BLIP-2, InstructBLIP, Video-LLaMA) at this scale: random, tiny-sized
      num_query_tokens: 16
      config: {hidden_size: 128, num_hidden_layers: 2, num_attention_heads: 4, intermediate_size: 256}
      video_pretrained: null
      instruct_pretrained: null
      video_config: {num_hidden_layers: 2, num_attention_heads: 4, intermediate_size: 256}
      num_video_query_tokens: 16
    llm:
      pretrained: artifacts/tiny-v3/llm
      tokenizer: null
      config: null
      dtype: null
      lora_r: 8
      lora_alpha: 16
    detector:
      dim: 128
      num_heads: 4
      num_bins: 100
      # Two choices the paper does not make, so that boxes are learned in a few hundred CPU steps
      # (docs/results.md has the measurements; the paper and the paper scale keep them off):
      reference: true       # box centre relative to the attention's weighted token centre
      token: answer_mean    # H = mean of the answer's hidden states (a 4-layer LM's eos state is weak)
    loss:
      giou_weight: 2.0      # DETR's GIoU term beside the paper's L1
    optim:
      lr_mllm: 1.0e-3
      lr_spatial: 2.0e-3    # measured on the isolated detector: 4e-3 learned worse boxes than 2e-3
      warmup_steps: 20
    generation:
      max_new_tokens: 64    # the longest answer with a numeric box sentence is 62 tokens
data:
  class_path: hilmd.data.DramaRolispDataModule
  init_args:
    drama_root: data/synthetic_tiny
    synthetic: {clips: 1000, seed: 0, width: 512, height: 320, frames: 6}
    video_size: 64
    num_frames: 5
    hr_size: 192
    batch_size: 8         # 300 steps of 8 = 2,400 samples: the video model's run fits in 3 min here
    eval_batch_size: 32   # test generation in fewer calls (same captions and boxes as batch 8)
    num_workers: 1
    cache_frames: true  # decoded frames kept in memory after the first epoch (~120 MB)
trainer:
  accelerator: cpu
  devices: 1
  max_steps: 300
  num_sanity_val_steps: 0
  check_val_every_n_epoch: 1000
  log_every_n_steps: 10
  enable_progress_bar: true
