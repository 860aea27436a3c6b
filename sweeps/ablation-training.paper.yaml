# The paper's tab:training, as printed. Ours for Trainable Param: the run's trainable parameter
# count (run_info.json, millions) at our scale.
kind: paper-table
table: tab:training
caption: "Comparing different training types. LoRA: efficient fine-tuning of the LLM; Frozen: the LLM frozen during training."
columns:
  - {key: trainable_m, header: Trainable Param (M), ours: _trainable_m, decimals: 1}
  - {key: bleu4, header: B4, decimals: 1}
  - {key: miou, header: mIoU, decimals: 1}
rows:
  - label: LoRA
    cell: {model.init_args.llm.training: lora}
    paper: {trainable_m: 115.7, bleu4: 56.1, miou: 59.8}
  - label: Frozen
    cell: {model.init_args.llm.training: frozen}
    paper: {trainable_m: 106.8, bleu4: 56.3, miou: 60.5}
    note: default (grey row)
notes:
  - "Trainable Param is printed as 115.7M / 106.8M."
