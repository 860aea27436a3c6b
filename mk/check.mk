# Preflight of the sweeps (issue 20): every cell's config resolved by the CLI's parser and its model built
# on the meta device with one training forward pass, no weights read; one line per cell, exit 1 on a failure.
#   make check-sweeps SCALE=paper        (smoke | tiny | paper; the sweep runner checks its own sweep first)
.PHONY: check-sweeps
check-sweeps: install ## preflight every cell of every sweep on the meta device, seconds per cell (SCALE=smoke|tiny|paper)
	@case "$(SCALE)" in smoke|tiny|paper) ;; *) echo "SCALE must be smoke, tiny or paper (got $(SCALE))"; exit 2;; esac
	$(PY) -m hilmd.sweep check $(filter-out %.paper.yaml,$(sort $(wildcard sweeps/*.yaml))) --scale $(SCALE)
