"""hilmd: HiLM-D (IJCV 2025) reproduced as a PyTorch Lightning experiment framework."""

__version__ = "0.1.0"
