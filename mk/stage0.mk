# Stage 0: the tiny pretrained substitutes (hilmd/artifacts.py), cached under artifacts/.
.PHONY: artifacts
artifacts: install ## stage 0: train the tiny CLIP, Llama + tokenizer and HRS backbones offline (cached)
	$(PY) -m hilmd.artifacts
