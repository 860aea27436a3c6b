# Planted faults (issue 21): each fault of mutants/mutants.yaml applied alone in a scratch copy, the
# tests run with -x; every one must be killed. Not part of `make test` (minutes).
# MUTANTS_ARGS: --targeted (only each mutant's own test files; what docs/mutants.md records), --only ID ...
MUTANTS_ARGS ?=

.PHONY: mutants
mutants: install ## planted faults: killed / survived per fault (MUTANTS_ARGS=--targeted: own tests only) -> docs/mutants.md
	$(PY) mutants/run.py $(MUTANTS_ARGS) --write docs/mutants.md
