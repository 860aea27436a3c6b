# Not a table of the paper (issue 25): no paper prints these rows, so the table has no paper column
# (`paper_column: false`). The question it answers: does HiLM-D's spatial perception stream still
# help a base that already sees 1000² natively, and at what cost against that base's own
# high-resolution path? Rows: LLaVA-1.5 (336², last frame), + ST-Adapters (5 frames), + SPS (1000²
# HR frame); Qwen2.5-VL at 448², at 448² + SPS, at its native 1000² (its own high-resolution path).
table: modern-bases
caption: "HiLM-D's spatial perception stream on LLaVA-1.5 and Qwen2.5-VL, each loaded as shipped (not in the paper)."
paper_column: false
columns:
  - {key: resolution, header: Resolution (paper scale), ours: null}
  - {key: bleu4, header: B4, decimals: 1}
  - {key: cider, header: C, decimals: 1}
  - {key: miou, header: mIoU, decimals: 1}
  - {key: iou_s, header: IoU_S, decimals: 1}
  - {key: iou_m, header: IoU_M, decimals: 1}
  - {key: iou_l, header: IoU_L, decimals: 1}
  - {key: avg, header: AVG, decimals: 1}
rows:
  - label: LLaVA-1.5
    group: LLaVA-1.5
    cell: {config: sweeps/rows/modern-bases/llava15.yaml}
    paper: {resolution: "336 x 336"}
  - label: LLaVA-1.5 + ST
    group: LLaVA-1.5
    cell: {config: sweeps/rows/modern-bases/llava15-st.yaml}
    paper: {resolution: "5 x 336 x 336"}
  - label: LLaVA-1.5 + SPS
    group: LLaVA-1.5
    cell: {config: sweeps/rows/modern-bases/llava15-sps.yaml}
    paper: {resolution: "336 x 336 + 1000 x 1000"}
  - label: Qwen2.5-VL 448
    group: Qwen2.5-VL
    run: false   # until the Qwen kinds register (h-qwen): cell: {config: sweeps/rows/modern-bases/qwen2_5_vl-448.yaml}
    paper: {resolution: "448 x 448"}
  - label: Qwen2.5-VL 448 + SPS
    group: Qwen2.5-VL
    run: false   # until the Qwen kinds register (h-qwen): cell: {config: sweeps/rows/modern-bases/qwen2_5_vl-448-sps.yaml}
    paper: {resolution: "448 x 448 + 1000 x 1000"}
  - label: Qwen2.5-VL native
    group: Qwen2.5-VL
    run: false   # until the Qwen kinds register (h-qwen): cell: {config: sweeps/rows/modern-bases/qwen2_5_vl-native.yaml}
    paper: {resolution: "1000 x 1000 (1008)"}
scale_values:
  # Smoke: random releases built from config dicts (no hub), at the smoke scale's sizes; tiny: the
  # stage-0 LLaVA (artifacts/tiny-v3/llava15: stage 0's CLIP tower, Llama and aligned map, saved in
  # LLaVA's Hugging Face format) and a random tiny Qwen2.5-VL.
  smoke:
    model.init_args.llm.pretrained: {"${HILMD_LLAVA15_PATH}": null, "${HILMD_QWEN2_5_VL_PATH}": null}
    model.init_args.llm.config:
      '{"model_type": "llava", "vision_feature_layer": -2, "vision_feature_select_strategy": "default"}': &smoke_llava
        text_config: {hidden_size: 32, intermediate_size: 64, num_hidden_layers: 2, num_attention_heads: 2,
                      num_key_value_heads: 2, max_position_embeddings: 256}
        vision_config: {hidden_size: 32, intermediate_size: 64, num_hidden_layers: 4, num_attention_heads: 2,
                        image_size: 32, patch_size: 8}
      '{"model_type": "qwen2_5_vl"}': &tiny_qwen
        vision_config: {depth: 4, hidden_size: 32, intermediate_size: 64, num_heads: 2, out_hidden_size: 32,
                        patch_size: 14, spatial_merge_size: 2, temporal_patch_size: 2, window_size: 56,
                        fullatt_block_indexes: [1, 3], tokens_per_second: 2}
        text_config: {hidden_size: 32, intermediate_size: 64, num_hidden_layers: 2, num_attention_heads: 2,
                      num_key_value_heads: 1, max_position_embeddings: 4096,
                      rope_scaling: {type: mrope, mrope_section: [2, 3, 3]}}
    data.init_args.video_size: {336: 32, 448: 56, 1000: 112}
  tiny:
    model.init_args.llm.pretrained: {"${HILMD_LLAVA15_PATH}": artifacts/tiny-v3/llava15, "${HILMD_QWEN2_5_VL_PATH}": null}
    model.init_args.llm.config:
      '{"model_type": "qwen2_5_vl"}': *tiny_qwen
    data.init_args.video_size: {336: 64, 448: 112, 1000: 224}
notes:
  - "Not in the paper: no paper column. The question: does the spatial perception stream still help a base that already sees 1000² natively, and at what cost against that base's own high-resolution path? The cost side: `python -m hilmd.profile --bases` (docs/paper_scale.md)."
  - "Every row: the query-aware detector (on I with the stream, on Z_v without), LoRA on the LLM (q_proj, v_proj), the tower frozen, the base's own projector trained, the base's own chat template; H at the token that template ends the answer with."
  - "LLaVA-1.5 + SPS adds the stream to the last-frame row (as 'Ours w/o ST' adds it to MiniGPT-4); + ST reads all 5 frames (5 x 576 visual tokens at 336²)."
  - "Tiny scale: LLaVA-1.5 is stage 0's CLIP tower (64², read at its block -2 without CLS, pooled to 16 tokens a frame), Llama and aligned linear map in LLaVA's format; its 2-layer projector computes that linear map exactly at the start (hilmd.artifacts.llava_projector). Qwen2.5-VL has no stage-0 substitute: random weights at smoke and tiny."
