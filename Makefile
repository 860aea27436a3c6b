# hilmd — run `make help` for the list of targets.
SHELL := /bin/bash
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
SCALE ?= tiny
SEEDS ?= 1
export HF_HUB_OFFLINE ?= 1
export TRANSFORMERS_OFFLINE ?= 1
export WANDB_MODE ?= offline
export PYTHONHASHSEED ?= 0

.DEFAULT_GOAL := help

# The stamp is rebuilt whenever a dependency file changes, so `make install` is idempotent
# and reinstalls exactly when pyproject.toml or constraints.txt move.
$(VENV)/.installed: pyproject.toml constraints.txt requirements-nodeps.txt Makefile
	@test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet -c constraints.txt -e ".[dev]"
	$(PY) -m pip install --quiet --no-deps -r requirements-nodeps.txt
	@touch $@

.PHONY: help
help: ## list the targets
	@{ grep -hE '^[a-zA-Z0-9_%-]+:.*## ' $(MAKEFILE_LIST); $(MAKE) --no-print-directory -s help-tables; } | sort \
	  | awk 'BEGIN {FS = ":.*## "}; {printf "  \033[36m%-28s\033[0m %s\n", $$1, $$2}'

.PHONY: install
install: $(VENV)/.installed ## create .venv from nothing and install the pinned dependencies

.PHONY: test
test: install ## run the test suite (what .ci/run calls)
	$(PY) -m pytest -q

.PHONY: lint
lint: install ## ruff check (the code is wrapped by hand at 110 columns, not by ruff format)
	$(VENV)/bin/ruff check hilmd tests diagnostics mutants

.PHONY: format
format: install ## ruff's autofixes (import order, upgrades)
	$(VENV)/bin/ruff check --fix hilmd tests diagnostics mutants

# Targets of the sweeps, stage 0 and the profile live in mk/*.mk, one file per area.
-include $(sort $(wildcard mk/*.mk))

.PHONY: clean
clean: ## remove generated run outputs (keeps .venv, data and artifacts)
	rm -rf results lightning_logs wandb .pytest_cache
