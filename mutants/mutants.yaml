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

- id: hr-frames-one-not-mean
  why: "with num_hr_frames K > 1 the HRS encoder's tokens come from the last of the K frames, not their average"
  file: hilmd/model/hrs_encoder.py
  original: "t = t.view(b, k, t.shape[1], self.dim).mean(dim=1)"
  replacement: "t = t.view(b, k, t.shape[1], self.dim)[:, -1]"
  tests: [tests/test_model_units.py]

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
  why: "detector.token: answer_end reads H one token before the answer's last token (hidden.py: every pass reads it there)"
  file: hilmd/model/hidden.py
  original: "torch.where(answer, idx, -1).max(dim=1).values, prompt_end)"
  replacement: "torch.where(answer, idx, -1).max(dim=1).values - 1, prompt_end)"
  tests: [tests/test_model_alignment.py]

- id: answer-end-h-off-by-one-after-generation
  why: "detector.token: answer_end reads H one token before the generated answer's end"
  file: hilmd/model/hidden.py
  original: "answer = torch.arange(n_gen, device=answer_states.device)[None] < lengths_t[:, None]"
  replacement: "answer = torch.arange(n_gen, device=answer_states.device)[None] < lengths_t[:, None] - 1"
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
  file: hilmd/model/build.py
  original: "else place(spatial.num_p_adapters))"
  replacement: "else place(2))"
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
  file: hilmd/model/policy.py
  original: "mods: list[nn.Module] = [m.vision.vit, *m.projection.frozen_modules()]"
  replacement: "mods: list[nn.Module] = [m.vision.vit]"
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
  original: "_blip2, final_norm_on_tokens=False, config=hf_config(\"Blip2VisionConfig\")))"
  replacement: "_blip2, final_norm_on_tokens=True, config=hf_config(\"Blip2VisionConfig\")))"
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

- id: import-cycle-deferred-into-a-function
  why: parts.py takes the id matching from metrics.py again (metrics imports parts inside compute_metrics), a cycle hidden by a function-level import
  file: hilmd/evaluation/parts.py
  original: "from .matching import match_predictions, normalize_annotations"
  replacement: "from .metrics import match_predictions, normalize_annotations"
  tests: [tests/test_import_cycles.py]

- id: own-tables-without-a-make-target
  why: "make lists only the paper's tables: a table of the project's own (kind: table, e.g. trends) has no table-<name> target"
  file: mk/sweeps.mk
  original: "HILMD_TABLES := $(sort $(call hilmd_of_kind,paper-table) $(call hilmd_of_kind,table))"
  replacement: "HILMD_TABLES := $(call hilmd_of_kind,paper-table)"
  tests: [tests/test_sweep_render.py]

- id: paper-file-kind-defaulted
  why: a paper file without a kind is taken as a table of the paper instead of being refused
  file: hilmd/sweeps/spec.py
  original: 'kind = paper.get("kind") if isinstance(paper, dict) else None'
  replacement: 'kind = paper.get("kind", "paper-table") if isinstance(paper, dict) else None'
  tests: [tests/test_sweep_files.py]

- id: loss-weights-ignored
  why: "loss.weights is dropped: every head term keeps its spec's default weight"
  file: hilmd/model/build.py
  original: "weights = term_weights(det_spec.loss_weights, loss.weights, loss.giou_weight,"
  replacement: "weights = term_weights(det_spec.loss_weights, None, loss.giou_weight,"
  tests: [tests/test_model_loss_weights.py]

- id: giou-weight-not-mapped
  why: "loss.giou_weight turns the GIoU term on but no longer sets its weight (the tiny scale's 2.0 would become 1)"
  file: hilmd/model/loss.py
  original: "        out[\"loss_giou\"] = float(giou_weight)"
  replacement: "        out[\"loss_giou\"] = 1.0"
  tests: [tests/test_model_loss_weights.py]

- id: settings-names-frozen-at-import
  why: "detector.type is typed by the names registered at import (a Literal), so a part registered later is no CLI choice"
  file: hilmd/model/settings.py
  original: "DetectorType = name_type(DETECTORS, \"DetectorType\", __name__)"
  replacement: "DetectorType = __import__(\"typing\").Literal[DETECTORS.names()]"
  tests: [tests/test_model_registry.py]

- id: preflight-keys-per-name
  why: "the preflight's unknown-key check knows only the encoders named in it (a new backbone's misspelt key passes)"
  file: hilmd/sweeps/check.py
  original: "    if name not in registry or registry.get(name).config is None:"
  replacement: "    if name not in (\"hrs_resnet\", \"none\") or registry.get(name).config is None:"
  tests: [tests/test_sweep_check.py]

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

- id: qwen-packed-tokens-attend-another-clips-i
  why: "Qwen2.5-VL's packed batch: every token's P-Adapter attends to clip 0's spatial tokens I"
  file: hilmd/model/bases/qwen2_5_vl.py
  original: |-
    if self._entry_sample is None:
                return entry
  replacement: |-
    if self._entry_sample is None:
                return torch.zeros_like(entry)
  tests: [tests/test_qwen2_5_vl.py]

- id: qwen-window-order-ignored
  why: "Qwen2.5-VL's tokens are taken in patch order although the tower runs its blocks in window order (a temporal adapter with spatial extent mixes the wrong neighbours)"
  file: hilmd/model/bases/qwen2_5_vl.py
  original: "return places[window_permutation(grid_thw, vision_config)]"
  replacement: "return places"
  tests: [tests/test_qwen2_5_vl.py]

- id: qwen-alpha-zero-not-identity
  why: "Qwen2.5-VL's P-Adapters are built ungated, so alpha = 0 does not give transformers' own forward"
  file: hilmd/model/bases/qwen2_5_vl.py
  original: "p = {k: PAdapter(dim, spatial_dim, num_heads, gated=alpha_gate) for k in blocks}"
  replacement: "p = {k: PAdapter(dim, spatial_dim, num_heads, gated=False) for k in blocks}"
  tests: [tests/test_qwen2_5_vl.py]

- id: qwen-image-token-count
  why: "Qwen2.5-VL's visual tokens per clip counted without the 2x2 merge (t*h*w/m instead of t*h*w/m^2)"
  file: hilmd/model/bases/qwen2_5_vl.py
  original: "return grid_thw.prod(-1) // (merge * merge)"
  replacement: "return grid_thw.prod(-1) // merge"
  tests: [tests/test_qwen2_5_vl.py]

- id: qwen-template-answer-end-wrong
  why: "the qwen2_5_vl chat template closes the answer with the tokenizer's eos instead of <|im_end|>: H is read at the wrong token"
  file: hilmd/text.py
  original: '                               answer_end="<|im_end|>"),'
  replacement: '                               answer_end=None),'
  tests: [tests/test_base_qwen2_5_vl.py]

- id: qwen-decoding-step-without-rope-delta
  why: "a decoding step HiLMD runs itself (H at the answer's last token) gets Qwen's 1-D position without the mRoPE delta"
  file: hilmd/model/bases/qwen2_5_vl.py
  original: 'kwargs["position_ids"] = (pos + module.rope_deltas.to(pos.device))[None].expand(3, -1, -1)'
  replacement: 'kwargs["position_ids"] = pos[None].expand(3, -1, -1)'
  tests: [tests/test_base_qwen2_5_vl.py]

- id: qwen-text-positions-only
  why: "Qwen2.5-VL's LLM reads plain 1-D positions on all three mRoPE axes (the clip's t / h / w ignored)"
  file: hilmd/model/bases/qwen2_5_vl.py
  original: |-
    pos = torch.cat([pos, rest[None].expand(3, -1, -1)], dim=2)
            return pos
  replacement: |-
    pos = torch.cat([pos, rest[None].expand(3, -1, -1)], dim=2)
            return index[None].expand(3, -1, -1)
  tests: [tests/test_base_qwen2_5_vl.py]

- id: spread-pair-takes-the-smaller
  why: a pair of rows is judged against the smaller of its two seed spreads (pairs read as apart that are not)
  file: hilmd/sweeps/stats.py
  original: "if abs(gap) > max(float(spreads[i]), float(spreads[j])):"
  replacement: "if abs(gap) > min(float(spreads[i]), float(spreads[j])):"
  tests: [tests/test_sweep_render.py]

- id: tau-inside-the-spread-keeps-its-verdict
  why: a tau whose sign the seed spread does not settle still reads "agrees" / "no agreement"
  file: hilmd/sweeps/render.py
  original: "if tau is not None and against.get(\"inside\") and against.get(\"settled\") is None:"
  replacement: "if False:"
  tests: [tests/test_sweep_render.py]

- id: pin-for-every-scale
  why: the kernel pin is set for the paper scale too (its GPUs and bf16 are not the tiny scale's class)
  file: hilmd/machine.py
  original: "if scale in PINNED_SCALES and pin_enabled(out):"
  replacement: "if pin_enabled(out):"
  tests: [tests/test_machine.py]

- id: pin-overrides-the-users-threads
  why: the pin replaces a thread count the user set
  file: hilmd/machine.py
  original: "            out.setdefault(key, value)"
  replacement: "            out[key] = value"
  tests: [tests/test_machine.py]

- id: machine-class-trusts-the-variables
  why: a record with the pin's variables but other kernels in use (AVX512) is named the pinned class
  file: hilmd/machine.py
  original: "if pin.get(\"complete\") and capability in (None, \"AVX2\"):"
  replacement: "if pin.get(\"complete\"):"
  tests: [tests/test_machine.py]

- id: step-profile-parts-not-found
  why: the per-part counts look the parts up without the root module's name (every part reads 0)
  file: diagnostics/step_profile.py
  original: "parts = {name: mods.get(f\"{root}.{name}\", 0) for name in parts_of(model)}"
  replacement: "parts = {name: mods.get(name, 0) for name in parts_of(model)}"
  tests: [tests/test_step_profile.py]

- id: step-profile-peak-is-the-slower-rate
  why: the fraction of peak divides by the slower of the machine's two rates
  file: diagnostics/step_profile.py
  original: "peak = max(rates[\"matmul_gmacs\"], rates[\"conv_gmacs\"])"
  replacement: "peak = min(rates[\"matmul_gmacs\"], rates[\"conv_gmacs\"])"
  tests: [tests/test_step_profile.py]

- id: stage0-backbones-always-built
  why: stage 0 trains both HRS backbones whatever the sweep names
  file: hilmd/artifacts.py
  original: "for b in BACKBONES if b in backbones)):"
  replacement: "for b in BACKBONES)):"
  tests: [tests/test_artifacts.py]

- id: report-machine-of-the-reporter
  why: the report names the machine it runs on, not the one the cells ran on
  file: hilmd/sweeps/report.py
  original: "    return \" | \".join(seen) or \"not recorded in the cells\""
  replacement: "    import platform\n    return platform.platform()"
  tests: [tests/test_report.py]

- id: resume-ignores-the-recorded-pin
  why: a resume from the run's own config.yaml (no scale file on its command line) runs without the pin its run had
  file: hilmd/machine.py
  original: "    recorded = recorded_pin(argv)\n"
  replacement: "    recorded = None\n"
  tests: [tests/test_machine.py, tests/test_resume_cli.py]

- id: llava-release-expectation-unchecked
  why: "llm.config beside a LLaVA folder (what the row expects of the release) is not checked: another release loads silently"
  file: hilmd/model/bases/llava.py
  original: "        expect_config(folder, LlavaConfig.from_pretrained(folder).to_dict(), s.config or {})\n"
  replacement: "        pass\n"
  tests: [tests/test_base_llava.py]
