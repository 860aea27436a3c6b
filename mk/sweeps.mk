# Sweeps (one per table / figure of the paper's Section 4) and Optuna tuning.
# Included by the Makefile (`include mk/sweeps.mk`); uses its SCALE (default tiny), SEEDS and install.
#   make table-ablation-adapters                 the tiny-scale run of tab:numberofim, then its table
#   make table-sota SCALE=smoke SEEDS=3          mean ± std over 3 seeds
#   make table-sota SWEEP_ARGS="--only Ours"     any other option of `python -m hilmd.sweep run`
#   make table-trends SEEDS=3 JOBS=2             2 cells at a time (CPU: cores/2 threads each; GPUs: one each)
#   make tune TRIALS=20                          Optuna, SQLite under results/optuna/ (TRIALS: the study's
#                                                total of finished trials; a rerun goes on to it)
#   make tune-workers WORKERS=2                  N local workers sharing one study (journal file) up to TRIALS
PY ?= .venv/bin/python
SCALE ?= tiny
SEEDS ?= 1
SWEEP_OUT ?= results
SWEEP_ARGS ?=
JOBS ?= 1
TRIALS ?= 20
STUDY ?= hilmd-tune
STORAGE ?=
WORKERS ?= 2
TUNE_ARGS ?=

define hilmd_sweep
	@case "$(SCALE)" in smoke|tiny|paper) ;; *) echo "SCALE must be smoke, tiny or paper (got $(SCALE))"; exit 2;; esac
	$(PY) -m hilmd.sweep run sweeps/$(1).yaml --scale $(SCALE) --seeds $(SEEDS) --jobs $(JOBS) --out $(SWEEP_OUT) $(SWEEP_ARGS)
endef

.PHONY: table-sota
table-sota: install ## tab:sota, comparison with the state of the art (SCALE=smoke|tiny|paper)
	$(call hilmd_sweep,sota)

.PHONY: table-ablation-modules
table-ablation-modules: install ## tab:eachmodule, each module of the spatial stream (SCALE=smoke|tiny|paper)
	$(call hilmd_sweep,ablation-modules)

.PHONY: table-ablation-generator
table-ablation-generator: install ## tab:generator, caption generators (LLMs, decoder) (SCALE=smoke|tiny|paper)
	$(call hilmd_sweep,ablation-generator)

.PHONY: table-versatility
table-versatility: install ## tab:applied, the spatial stream on BLIP-2 and Video-LLaMA (SCALE=smoke|tiny|paper)
	$(call hilmd_sweep,versatility)

.PHONY: table-ablation-frame
table-ablation-frame: install ## tab:frame, which frame is the HR frame (SCALE=smoke|tiny|paper)
	$(call hilmd_sweep,ablation-frame)

.PHONY: table-ablation-num-frames
table-ablation-num-frames: install ## tab:combiningframe, 1-3 HR frames (SCALE=smoke|tiny|paper)
	$(call hilmd_sweep,ablation-num-frames)

.PHONY: table-ablation-joint
table-ablation-joint: install ## tab:joint, joint vs independent training (SCALE=smoke|tiny|paper)
	$(call hilmd_sweep,ablation-joint)

.PHONY: table-ablation-backbone
table-ablation-backbone: install ## tab:HRES, HRS encoder backbones at 400^2 (SCALE=smoke|tiny|paper)
	$(call hilmd_sweep,ablation-backbone)

.PHONY: table-ablation-scales
table-ablation-scales: install ## tab:multiscale, 1-3 feature scales (SCALE=smoke|tiny|paper)
	$(call hilmd_sweep,ablation-scales)

.PHONY: table-ablation-adapters
table-ablation-adapters: install ## tab:numberofim, number of P-Adapters (the README's main job) (SCALE=smoke|tiny|paper)
	$(call hilmd_sweep,ablation-adapters)

.PHONY: table-ablation-alpha
table-ablation-alpha: install ## tab:alpha, P-Adapter with / without alpha (SCALE=smoke|tiny|paper)
	$(call hilmd_sweep,ablation-alpha)

.PHONY: table-ablation-detector
table-ablation-detector: install ## tab:qdh, detector types (SCALE=smoke|tiny|paper)
	$(call hilmd_sweep,ablation-detector)

.PHONY: table-ablation-training
table-ablation-training: install ## tab:training, frozen vs LoRA LLM (SCALE=smoke|tiny|paper)
	$(call hilmd_sweep,ablation-training)

.PHONY: table-ablation-position
table-ablation-position: install ## tab:position, box as vocabulary / numbers / detector (SCALE=smoke|tiny|paper)
	$(call hilmd_sweep,ablation-position)

.PHONY: table-shikra-rd
table-shikra-rd: install ## tab:shikrard, Shikra-RD referential dialogue (SCALE=smoke|tiny|paper)
	$(call hilmd_sweep,shikra-rd)

.PHONY: table-open-loop
table-open-loop: install ## tab:open-loop, language trajectory prediction (ADE/FDE) (SCALE=smoke|tiny|paper)
	$(call hilmd_sweep,open-loop)

.PHONY: figure-resolution
figure-resolution: install ## fig:compare, B4 / mIoU against input resolution, baseline vs ours (SCALE=smoke|tiny|paper)
	@test -f $(SWEEP_OUT)/profile/resolution_cost.json || $(PY) -m hilmd.profile --resolutions 224 400 672 1000 --out $(SWEEP_OUT)/profile
	$(call hilmd_sweep,resolution)

HILMD_TABLES := sota ablation-modules ablation-generator versatility ablation-frame ablation-num-frames \
	ablation-joint ablation-backbone ablation-scales ablation-adapters ablation-alpha ablation-detector \
	ablation-training ablation-position shikra-rd open-loop

.PHONY: tables
tables: install ## every table and the figure of Section 4 in turn (make -k tables goes on past a failed sweep)
	@status=0; for t in $(HILMD_TABLES) resolution; do \
	  $(PY) -m hilmd.sweep run sweeps/$$t.yaml --scale $(SCALE) --seeds $(SEEDS) --jobs $(JOBS) --out $(SWEEP_OUT) $(SWEEP_ARGS) || status=1; \
	done; exit $$status

.PHONY: tune
tune: install ## Optuna over lambda_det and the two learning rates (TRIALS=20, STUDY, STORAGE=sqlite default)
	$(PY) -m hilmd.tune --scale $(SCALE) --n-trials $(TRIALS) --study-name $(STUDY) \
	  $(if $(STORAGE),--storage $(STORAGE)) $(TUNE_ARGS)

.PHONY: tune-workers
tune-workers: install ## WORKERS local tune processes sharing one study (journal file under results/optuna)
	@mkdir -p results/optuna; pids=""; \
	for i in $$(seq $(WORKERS)); do \
	  $(PY) -m hilmd.tune --scale $(SCALE) --n-trials $(TRIALS) --study-name $(STUDY) \
	    --storage $(or $(STORAGE),journal:results/optuna/$(STUDY).journal) $(TUNE_ARGS) & pids="$$pids $$!"; \
	done; status=0; for p in $$pids; do wait $$p || status=1; done; exit $$status

.PHONY: table-trends
table-trends: install ## the paper's findings side by side (HRS, detector, HR frame, alpha, video); docs/results.md uses SEEDS=5
	$(call hilmd_sweep,trends)

.PHONY: report
report: install ## docs/results.md from the finished sweeps' records (+ docs/results_notes.md); REPORT_SWEEPS=trends to choose
	$(PY) -m hilmd.report --results $(SWEEP_OUT) $(if $(wildcard docs/results_notes.md),--intro docs/results_notes.md) $(if $(REPORT_SWEEPS),--sweeps $(REPORT_SWEEPS))
