# Real-scale profile (issue 8): FLOPs and training memory against resolution at paper size, on meta tensors.
PROFILE_RESOLUTIONS ?= 224 336 400 448 672 1000
PROFILE_OUT ?= results/profile

.PHONY: figure-resolution-cost
figure-resolution-cost: install ## FLOPs / training memory vs resolution of the real HiLMD at paper size on meta (Fig. compare a, b), the paper's counting -> results/profile
	$(PY) -m hilmd.profile --resolutions $(PROFILE_RESOLUTIONS) --out $(PROFILE_OUT)
	$(PY) -m hilmd.profile --params | tee $(PROFILE_OUT)/params.txt
	$(PY) -m hilmd.profile --reading --counting macs --out $(PROFILE_OUT) | tee $(PROFILE_OUT)/reading.md
