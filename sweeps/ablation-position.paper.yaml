# The paper's tab:position, as printed.
kind: paper-table
table: tab:position
caption: "Comparing different position representations. Vocab.: extra vocabularies for coordinates (VisionLLM); Numerical: numerals in natural language (Shikra)."
columns:
  - {key: bleu4, header: B4, decimals: 1}
  - {key: miou, header: mIoU, decimals: 1}
  - {key: avg, header: AVG, decimals: 1}
rows:
  - label: Vocab.
    cell: {model.init_args.detector.type: llm_vocab}
    paper: {bleu4: 55.8, miou: 45.6, avg: 50.7}
  - label: Numerical
    cell: {model.init_args.detector.type: llm_numeric}
    paper: {bleu4: 56.3, miou: 50.5, avg: 53.4}
  - label: Ours
    cell: {model.init_args.detector.type: query_aware}
    paper: {bleu4: 56.3, miou: 60.5, avg: 58.4}
    note: default (grey row)
notes:
  - "Numerical is the same setting as tab:qdh's LLM row, which prints 55.8 / 48.9 / 52.4."
  - "The Vocab. setting fine-tunes the LLM's new token embeddings (the text: 'using extra vocabularies requires fine-tuning the LLM')."
