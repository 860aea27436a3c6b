# The paper's tab:HRES, as printed. Memory and FLOPs are printed once per backbone (multirow) and
# are repeated here on both of its rows. Ours: peak RSS of the cell's process (CPU memory, not the
# paper's GPU memory) beside it; FLOPs come from `python -m hilmd.profile`, not from the sweep.
kind: paper-table
table: tab:HRES
caption: "Ablation study on the choice of the high-resolution spatial encoder. Pre-train: ImageNet weights. FLOPs and memory cost are computed for the whole model."
columns:
  - {key: pretrain, header: Pretrain, ours: null}
  - {key: memory_g, header: Memory (G), ours: _peak_rss_gib, decimals: 1}
  - {key: flops, header: FLOPs, ours: null, decimals: 1}
  - {key: miou, header: mIoU, decimals: 1}
rows:
  - label: ResNet50
    cell: {config: sweeps/rows/ablation-backbone/resnet50-scratch.yaml}
    paper: {pretrain: "no", memory_g: 27.5, flops: 157.5, miou: 54.0}
  - label: ResNet50 pretrained
    cell: {config: sweeps/rows/ablation-backbone/resnet50-pretrained.yaml}
    paper: {pretrain: "yes", memory_g: 27.5, flops: 157.5, miou: 55.1}
  - label: ResNet101
    cell: {config: sweeps/rows/ablation-backbone/resnet101-scratch.yaml}
    paper: {pretrain: "no", memory_g: 27.9, flops: 158.6, miou: 54.5}
  - label: ResNet101 pretrained
    cell: {config: sweeps/rows/ablation-backbone/resnet101-pretrained.yaml}
    paper: {pretrain: "yes", memory_g: 27.9, flops: 158.6, miou: 55.9}
  - label: ViT-B
    cell: {config: sweeps/rows/ablation-backbone/vit-b-scratch.yaml}
    paper: {pretrain: "no", memory_g: 29.6, flops: 161.4, miou: 44.7}
  - label: ViT-B pretrained
    cell: {config: sweeps/rows/ablation-backbone/vit-b-pretrained.yaml}
    paper: {pretrain: "yes", memory_g: 29.6, flops: 161.4, miou: 48.9}
  - label: ViT-L
    cell: {config: sweeps/rows/ablation-backbone/vit-l-scratch.yaml}
    paper: {pretrain: "no", memory_g: 31.2, flops: 173.9, miou: 45.8}
  - label: ViT-L pretrained
    cell: {config: sweeps/rows/ablation-backbone/vit-l-pretrained.yaml}
    paper: {pretrain: "yes", memory_g: 31.2, flops: 173.9, miou: 49.1}
scale_values:
  # Smoke and tiny: each backbone at the shape of tiny's stage-0 substitute (hilmd.artifacts'
  # resnet50 / vit_b recipes), ResNet-101 and ViT-L kept deeper / wider than them in the paper's
  # proportions, so that the four backbones are four models and scratch and pretrained rows the same shape.
  smoke:
    data.init_args.hr_size: {400: 32}
    model.init_args.spatial.config: &tiny_backbones
      '{"depths": [3, 4, 6, 3]}': {embedding_size: 16, hidden_sizes: [32, 64, 128, 256], depths: [3, 4, 6, 3]}
      '{"depths": [3, 4, 23, 3]}': {embedding_size: 16, hidden_sizes: [32, 64, 128, 256], depths: [3, 4, 23, 3]}
      '{"hidden_size": 768, "num_hidden_layers": 12, "num_attention_heads": 12, "intermediate_size": 3072}': {hidden_size: 128, num_hidden_layers: 4, num_attention_heads: 4, intermediate_size: 512, image_size: 64}
      '{"hidden_size": 1024, "num_hidden_layers": 24, "num_attention_heads": 16, "intermediate_size": 4096}': {hidden_size: 160, num_hidden_layers: 8, num_attention_heads: 5, intermediate_size: 640, image_size: 64}
    model.init_args.spatial.pretrained: {"${HILMD_RESNET50_PATH}": null, "${HILMD_RESNET101_PATH}": null, "${HILMD_VIT_B_PATH}": null, "${HILMD_VIT_L_PATH}": null}
  tiny:
    data.init_args.hr_size: {400: 96}
    model.init_args.spatial.pretrained: {"${HILMD_RESNET50_PATH}": artifacts/tiny-v3/resnet50, "${HILMD_RESNET101_PATH}": null, "${HILMD_VIT_B_PATH}": artifacts/tiny-v3/vit_b, "${HILMD_VIT_L_PATH}": null}
    model.init_args.spatial.config: *tiny_backbones
notes:
  - "Pretrain is printed as a cross / check mark; transcribed as no / yes."
  - "The text chooses 'ResNet50 as the backbone for efficiency', while Section 4.1 describes the default HRS encoder as a modified ResNet (7x7 stem, 64-128-256-512); this sweep covers the printed rows only."
  - "Smoke and tiny: every backbone at the shape of stage 0's substitutes (ResNet: widths 32-256, the releases' depths [3, 4, 6, 3] / [3, 4, 23, 3]; ViT-B 4 x 128, ViT-L 8 x 160), so scratch and pretrained rows are the same model and the four backbones keep the paper's order of size."
  - "Tiny scale: stage 0 (hilmd.artifacts, artifacts/tiny-v3) pretrains ResNet-50- and ViT-B-shaped substitutes only, so the ResNet101 / ViT-L pretrained rows run from random init there (= their scratch rows). Smoke: every row is random init."
