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

# One target per table, found from the sweeps/*.paper.yaml files and the `kind` each declares (a new
# table is a sweep file and its paper file, no line here): `kind: paper-table` (a table of the paper)
# and `kind: table` (one of the project's own, e.g. trends) get `table-<name>`, listed by `make help`
# with the sweep file's description (a leading "HiLM-D " dropped); `kind: paper-figure` has a rule of
# its own below (`figure-<name>`). `make tables` runs the paper's tables and figures.
HILMD_KINDS := $(shell grep -H '^kind:' sweeps/*.paper.yaml | sed 's|^sweeps/\(.*\)\.paper\.yaml:kind: *"\{0,1\}\([a-z-]*\).*|\2:\1|')
hilmd_of_kind = $(sort $(patsubst $(1):%,%,$(filter $(1):%,$(HILMD_KINDS))))
HILMD_TABLES := $(sort $(call hilmd_of_kind,paper-table) $(call hilmd_of_kind,table))
HILMD_PAPER := $(call hilmd_of_kind,paper-table) $(call hilmd_of_kind,paper-figure)

.PHONY: $(addprefix table-,$(HILMD_TABLES))
$(addprefix table-,$(HILMD_TABLES)): table-%: install
	$(call hilmd_sweep,$*)

.PHONY: help-tables
help-tables:
	@for n in $(HILMD_TABLES); do \
	  d=$$(sed -n 's/^description: *"\{0,1\}\(HiLM-D \)\{0,1\}\([^"]*\)"\{0,1\} *$$/\2/p' sweeps/$$n.yaml | head -1); \
	  echo "table-$$n: ## $${d:-(no description in sweeps/$$n.yaml)} (SCALE=smoke|tiny|paper)"; \
	done

.PHONY: figure-resolution
figure-resolution: install ## fig:compare, B4 / mIoU against input resolution, baseline vs ours (SCALE=smoke|tiny|paper)
	@test -f $(SWEEP_OUT)/profile/resolution_cost.json || $(PY) -m hilmd.profile --resolutions 224 400 672 1000 --out $(SWEEP_OUT)/profile
	$(call hilmd_sweep,resolution)

.PHONY: tables
tables: install ## every table and the figure of Section 4 in turn (make -k tables goes on past a failed sweep)
	@status=0; for t in $(HILMD_PAPER); do \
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

.PHONY: report
report: install ## docs/results.md from the finished sweeps' records (+ docs/results_notes.md); REPORT_SWEEPS=trends to choose
	$(PY) -m hilmd.report --results $(SWEEP_OUT) $(if $(wildcard docs/results_notes.md),--intro docs/results_notes.md) $(if $(REPORT_SWEEPS),--sweeps $(REPORT_SWEEPS))
