"""HF-native MLLM bases (LLaVA-1.5, Qwen2.5-VL): their own towers, projections and LLMs, loaded as shipped."""
