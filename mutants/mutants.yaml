# Planted faults for `make mutants` (mutants/run.py). Each: an exact snippet of `file` (it must occur
# exactly once, or the runner reports an ERROR: re-point the mutant), its replacement, and the test
# files that should kill it (run first; with --targeted, the only ones run). Every one must be killed.

- id: video-frames-reversed
  why: the loader returns the clip's frames in reverse time order
  file: hilmd/data/frames.py
  original: "v = to_tensor([resize(cache[i], self.video_size) for i in vi])"
  replacement: "v = to_tensor([resize(cache[i], self.video_size) for i in vi[::-1]])"
  tests: [tests/test_data_frame_order.py]

- id: hr-frame-wrong-index
  why: "hr_frame: last takes the frame before the last"
  file: hilmd/data/frames.py
  original: |-
    if hr_frame == "last":
            return [n - 1]
  replacement: |-
    if hr_frame == "last":
            return [n - 2]
  tests: [tests/test_data_frame_order.py]

- id: caption-loss-unshifted
  why: L_cap compares position t's logits with token t (no shift)
  file: hilmd/model/loss.py
  original: "logits[:, :-1].flatten(0, 1).float(), labels[:, 1:].flatten()"
  replacement: "logits.flatten(0, 1).float(), labels.flatten()"
  tests: [tests/test_model_alignment.py]

- id: caption-loss-shifted-by-two
  why: L_cap compares position t's logits with token t+2
  file: hilmd/model/loss.py
  original: "logits[:, :-1].flatten(0, 1).float(), labels[:, 1:].flatten()"
  replacement: "logits[:, :-2].flatten(0, 1).float(), labels[:, 2:].flatten()"
  tests: [tests/test_model_alignment.py]

- id: label-mask-skips-first-answer-token
  why: the label mask starts one token late (the answer's first token is not supervised)
  file: hilmd/text.py
  original: "labels=[IGNORE_INDEX] * len(p_ids) + a_ids"
  replacement: "labels=[IGNORE_INDEX] * (len(p_ids) + 1) + a_ids[1:]"
  tests: [tests/test_model_alignment.py]

- id: label-mask-takes-last-prompt-token
  why: the label mask starts one token early (the prompt's last token is supervised)
  file: hilmd/text.py
  original: "labels=[IGNORE_INDEX] * len(p_ids) + a_ids"
  replacement: "labels=[IGNORE_INDEX] * (len(p_ids) - 1) + p_ids[-1:] + a_ids"
  tests: [tests/test_model_alignment.py]

- id: alpha-gradient-detached
  why: the P-Adapter's gate alpha gets no gradient
  file: hilmd/model/p_adapter.py
  original: "return v + self.alpha * out"
  replacement: "return v + self.alpha.detach() * out"
  tests: [tests/test_model_training.py, tests/test_golden_curve_adapters.py]

- id: st-adapter-conv-over-space
  why: the ST-Adapter's depth-wise convolution runs over the patch rows instead of time
  file: hilmd/model/st_adapter.py
  original: "kernel_size=(kernel_t, 1, 1), padding=(kernel_t // 2, 0, 0)"
  replacement: "kernel_size=(1, kernel_t, 1), padding=(0, kernel_t // 2, 0)"
  tests: [tests/test_model_units.py, tests/test_golden_curve_adapters.py]

- id: p-adapter-keys-from-v
  why: the P-Adapter's keys are the frame tokens V instead of the HRS tokens I (a shape error at once)
  file: hilmd/model/p_adapter.py
  original: "out, _ = self.attn(q, kv, kv, need_weights=False)"
  replacement: "out, _ = self.attn(q, q, kv, need_weights=False)"
  tests: [tests/test_model_p_adapter.py]

- id: answer-end-h-off-by-one-in-training
  why: "detector.token: answer_end reads H one token before the answer's eos in the teacher-forced pass"
  file: hilmd/model/hilmd.py
  original: "pos = torch.where(supervised, idx, -1).max(dim=1).values"
  replacement: "pos = torch.where(supervised, idx, -1).max(dim=1).values - 1"
  tests: [tests/test_model_alignment.py]

- id: answer-end-h-off-by-one-after-generation
  why: "detector.token: answer_end reads H one token before the generated answer's end"
  file: hilmd/model/hilmd.py
  original: "return answer_states[torch.arange(b, device=answer_states.device), lengths_t - 1]"
  replacement: "return answer_states[torch.arange(b, device=answer_states.device), lengths_t - 2]"
  tests: [tests/test_model_alignment.py]

- id: boxes-cxcywh
  why: the query-aware detector returns (cx, cy, w, h) where (x1, y1, x2, y2) is expected
  file: hilmd/model/detector.py
  original: "boxes = cxcywh_to_xyxy(torch.sigmoid(raw))"
  replacement: "boxes = torch.sigmoid(raw)"
  tests: [tests/test_model_units.py, tests/test_model_detector_options.py]

- id: eval-gather-keeps-duplicates
  why: the evaluation gather keeps DistributedSampler's padded repeats across ranks
  file: hilmd/evaluation/callback.py
  original: "if p[\"id\"] not in seen:"
  replacement: "if True:"
  tests: [tests/test_scaleout_ddp_datamodule.py]

- id: ddp-gradient-summed
  why: the loss is scaled by the world size, so DDP's averaged gradient becomes the ranks' sum
  file: hilmd/model/hilmd.py
  original: "        return losses[\"loss\"]\n"
  replacement: "        return losses[\"loss\"] * self.trainer.world_size\n"
  tests: [tests/test_scaleout_ddp_datamodule.py]

- id: size-bins-swapped
  why: the small / medium area thresholds are read in the wrong order
  file: hilmd/evaluation/detection.py
  original: "small, medium = size_bins\n    return"
  replacement: "medium, small = size_bins\n    return"
  tests: [tests/test_eval_detection.py]

- id: synthetic-box-shifted
  why: the synthetic generator's risk box is 3 px right of the drawn object
  file: hilmd/data/synthetic.py
  original: "return [float(bx[:, 0].min()), float(bx[:, 1].min()), float(bx[:, 2].max()), float(bx[:, 3].max())]"
  replacement: "return [float(bx[:, 0].min()) + 3, float(bx[:, 1].min()), float(bx[:, 2].max()) + 3, float(bx[:, 3].max())]"
  tests: [tests/test_data_synthetic.py]

- id: synthetic-box-from-first-frame
  why: the record's risk box is the first frame's instead of the keyframe's
  file: hilmd/data/synthetic.py
  original: "x1, y1, x2, y2 = (round(v, 2) for v in rb_last)"
  replacement: "x1, y1, x2, y2 = (round(v, 2) for v in (rb_first or rb_last))"
  tests: [tests/test_data_synthetic.py]

- id: num-p-adapters-ignored
  why: the built model has 2 P-Adapters whatever spatial.num_p_adapters says
  file: hilmd/model/hilmd.py
  original: "else p_adapter_blocks(n_blocks, spatial.num_p_adapters))"
  replacement: "else p_adapter_blocks(n_blocks, 2))"
  tests: [tests/test_sweep_cells_built.py]

- id: tune-params-dropped
  why: lightning_trial drops the suggested parameters (every trial trains the config's values)
  file: hilmd/sweeps/tune.py
  original: "args += [f\"--{k}={v:.6e}\" for k, v in params.items()]"
  replacement: "args += []"
  tests: [tests/test_tune_lightning_trial.py]

- id: eval-metrics-drop-last
  why: the run scores its predictions without the last one (metrics.json no longer compute_metrics of predictions.json)
  file: hilmd/evaluation/callback.py
  original: "metrics = dict(compute_metrics(anns, scored, metrics=record.get(\"metrics\"), size_bins=size_bins))"
  replacement: "metrics = dict(compute_metrics(anns[:-1], scored[:-1], metrics=record.get(\"metrics\"), size_bins=size_bins))"
  tests: [tests/test_scaleout_ddp_datamodule.py]

- id: qformer-queries-left-random
  why: a converted Q-Former folder's query tokens are not loaded (the base starts unaligned)
  file: hilmd/model/projection.py
  original: "_copy(self.query_tokens, state[\"query_tokens\"], file, \"query_tokens\")"
  replacement: "None"
  tests: [tests/test_model_bases.py, tests/test_checkpoints_model.py]

- id: frozen-qformer-in-train-mode
  why: the frozen Q-Former is left out of the modules kept in eval mode (dropout on in training)
  file: hilmd/model/hilmd.py
  original: "mods: list[nn.Module] = [self.vision.vit, *self.projection.frozen_modules()]"
  replacement: "mods: list[nn.Module] = [self.vision.vit]"
  tests: [tests/test_model_bases.py]

- id: video-frame-positions-ignored
  why: Video-LLaMA's frame position embedding is not added (the video Q-Former cannot order frames)
  file: hilmd/model/projection.py
  original: "q = q + self.frame_position(torch.arange(t, device=v.device))[None, :, None]"
  replacement: "q = q"
  tests: [tests/test_model_bases.py]

- id: ln-vision-applied-twice
  why: BLIP-2's vision tower gets its final LayerNorm (ln_vision) applied a second time
  file: hilmd/model/vision.py
  original: "VISION_TOWERS.register(\"blip2\", VisionTower(_blip2, final_norm_on_tokens=False))"
  replacement: "VISION_TOWERS.register(\"blip2\", VisionTower(_blip2, final_norm_on_tokens=True))"
  tests: [tests/test_checkpoints_model.py]

- id: detection-only-adds-caption-loss
  why: "loss.mode detection_only still trains on L_cap (the independent row's detection model learns captions too)"
  file: hilmd/model/loss.py
  original: 'return ({"loss_cap"} if not self.trains_caption else set()) | ('
  replacement: 'return set() | ('
  tests: [tests/test_model_training.py]

- id: caption-only-runs-the-detector
  why: "loss.mode caption_only still runs (and trains) the detector in training"
  file: hilmd/model/hilmd.py
  original: "if self.detector is not None and self.criterion.trains_detector:"
  replacement: "if self.detector is not None:"
  tests: [tests/test_model_training.py]

- id: composed-row-boxes-from-the-caption-model
  why: "Table joint's independent row takes its boxes from the caption model (whose head never trained)"
  file: hilmd/sweeps/render.py
  original: "merged.update({k: b[k] for k in BOX_KEYS if k in b})"
  replacement: "merged.update({k: c[k] for k in BOX_KEYS if k in c})"
  tests: [tests/test_sweep_render.py]

- id: torch-threads-set-to-the-same-count
  why: "torch.set_num_threads is called with the count torch already has, which moved the tiny cells' numbers"
  file: hilmd/cli.py
  original: "    if threads != torch.get_num_threads():"
  replacement: "    if True:"
  tests: [tests/test_cli_logging.py]

- id: llava-feature-layer-last
  why: "LLaVA's visual tokens read from the last CLIP block (feature layer -1) instead of the release's vision_feature_layer (-2)"
  file: hilmd/model/bases/llava.py
  original: "h = out.hidden_states[self.feature_layer]"
  replacement: "h = out.hidden_states[-1]"
  tests: [tests/test_base_llava.py]

- id: llava-cls-kept
  why: "LLaVA's tower keeps CLS under vision_feature_select_strategy default: one image token more than the processor writes"
  file: hilmd/model/bases/llava.py
  original: 'self.keeps_cls = select_strategy == "full"'
  replacement: 'self.keeps_cls = select_strategy != "full"'
  tests: [tests/test_base_llava.py]

- id: llava-final-norm-on-tokens
  why: "alpha = 0 is not LLaVA's own forward: CLIP's post_layernorm applied to the selected tokens (LLaVA reads them before it)"
  file: hilmd/model/bases/llava.py
  original: "VisionTower(None, final_norm_on_tokens=False, from_release=_vision_from_release)"
  replacement: "VisionTower(None, final_norm_on_tokens=True, from_release=_vision_from_release)"
  tests: [tests/test_base_llava.py]

- id: chat-template-answer-end-ignored
  why: "the chat template's answer-end token is ignored (the tokenizer's eos closes the answer, and H is read there)"
  file: hilmd/text.py
  original: "            self.eos_token_id = end\n"
  replacement: "            pass\n"
  tests: [tests/test_base_llava.py]

- id: llava15-template-answer-end-wrong
  why: "the llava15 chat template names another token than </s> as the answer's end: H is read at the wrong token"
  file: hilmd/text.py
  original: 'ChatTemplate("USER: {image}\n{prompt} ASSISTANT:", answer_end="</s>")'
  replacement: 'ChatTemplate("USER: {image}\n{prompt} ASSISTANT:", answer_end="<pad>")'
  tests: [tests/test_base_llava.py]

- id: stage0-llava-projector-half
  why: "the stage-0 LLaVA's 2-layer projector drops the -I half: GELU(x) alone is not the aligned linear map"
  file: hilmd/artifacts.py
  original: "        l1.weight[c:2 * c] = -eye\n"
  replacement: "        l1.weight[c:2 * c] = 0\n"
  tests: [tests/test_base_llava.py]

- id: llava-release-expectation-unchecked
  why: "llm.config beside a LLaVA folder (what the row expects of the release) is not checked: another release loads silently"
  file: hilmd/model/bases/llava.py
  original: "        expect_config(folder, LlavaConfig.from_pretrained(folder).to_dict(), s.config or {})\n"
  replacement: "        pass\n"
  tests: [tests/test_base_llava.py]
