"""The released weights of a base model -> the local folders the paper configs point to.

``python -m hilmd.checkpoints convert --base minigpt4|blip2|instructblip|video_llama [inputs] --out DIR``

* ``minigpt4``: ``--eva-vit eva_vit_g.pth --qformer blip2_pretrained_flant5xxl.pth
  --minigpt4 pretrained_minigpt4.pth [--llm VICUNA_FOLDER]``
* ``video_llama``: ``--eva-vit … --qformer … --video-llama finetune-vicuna7b-v2.pth [--llm FOLDER]``
* ``blip2`` / ``instructblip``: ``--hf FOLDER`` (a Hugging Face ``Blip2ForConditionalGeneration`` /
  ``InstructBlipForConditionalGeneration`` folder with its processor files; causal LMs only)

``DIR`` then holds ``vision/`` (``Blip2VisionModel``), ``qformer/`` (``Blip2QFormerModel`` or
``InstructBlipQFormerModel`` + ``hilmd_projection.safetensors``: ``query_tokens``, ``proj.weight``,
``proj.bias``), for Video-LLaMA ``video_qformer/`` (its ``hilmd_projection.safetensors`` holds
``query_tokens``, ``frame_position_embedding`` and ``proj.*``; the image Q-Former's then holds
``query_tokens`` only), for BLIP-2 / InstructBLIP ``llm/`` (the causal LM and its tokenizer),
``hilmd_paths.yaml`` (the config overlay: ``--config DIR/hilmd_paths.yaml``) and ``conversion.json``
(the inputs with sizes and sha256, the counts). Each conversion prints, per output group, how many
source tensors were loaded, ignored by design (and why) and missing; a missing tensor, a shape that
does not fit, a file of another base, a truncated or absent file is an error naming the file (and
key), and nothing is written (the folder is built in ``DIR.tmp`` and renamed at the end).
See docs/checkpoints.md.
"""

from __future__ import annotations

from pathlib import Path

import torch

from .common import CheckpointError, Plan, read_torch, write_plan

BASES = ("minigpt4", "blip2", "instructblip", "video_llama")
DTYPES = {"keep": None, "float32": torch.float32, "float16": torch.float16, "bfloat16": torch.bfloat16}

__all__ = ["BASES", "CheckpointError", "convert", "plan"]


def plan(base: str, *, eva_vit=None, qformer=None, minigpt4=None, video_llama=None, hf=None, llm=None,
         vit_layers: int | None = None, vit_heads: int | None = None, qformer_heads: int | None = None) -> Plan:
    """Read the inputs of ``base`` and map them (nothing is written)."""
    given = {"--eva-vit": eva_vit, "--qformer": qformer, "--minigpt4": minigpt4, "--video-llama": video_llama,
             "--hf": hf, "--llm": llm}
    needs = {"minigpt4": ("--eva-vit", "--qformer", "--minigpt4"), "video_llama": ("--eva-vit", "--qformer", "--video-llama"),
             "blip2": ("--hf",), "instructblip": ("--hf",)}
    optional = {"minigpt4": ("--llm",), "video_llama": ("--llm",), "blip2": (), "instructblip": ()}
    if base not in needs:
        raise CheckpointError(f"unknown --base {base!r}: one of {', '.join(BASES)}")
    absent = [k for k in needs[base] if given[k] is None]
    extra = [k for k, v in given.items() if v is not None and k not in needs[base] + optional[base]]
    if absent or extra:
        raise CheckpointError(f"--base {base} takes {' '.join(f'{k} FILE' for k in needs[base])}"
                              + (f" [{' '.join(optional[base])} FOLDER]" if optional[base] else "")
                              + (f"; missing {absent}" if absent else "") + (f"; not for this base: {extra}" if extra else ""))
    for role in needs[base]:  # every input is there before any GB-sized file is read
        if role != "--hf" and not Path(given[role]).is_file():
            raise CheckpointError(f"{role}: no such file {given[role]}")
    arch = {"vit_layers": vit_layers, "vit_heads": vit_heads, "qformer_heads": qformer_heads}
    if base in ("blip2", "instructblip"):
        if any(v is not None for v in arch.values()):
            raise CheckpointError(f"--base {base}: the architecture comes from the folder's config.json; "
                                  f"--vit-layers / --vit-heads / --qformer-heads are for the LAVIS bases")
        from .hf import plan_hf

        return plan_hf(base, hf)
    eva = read_torch(eva_vit, "--eva-vit")
    qf = read_torch(qformer, "--qformer")
    if base == "minigpt4":
        from .minigpt4 import plan_minigpt4

        return plan_minigpt4(eva, qf, read_torch(minigpt4, "--minigpt4"), llm, **arch)
    from .video_llama import plan_video_llama

    return plan_video_llama(eva, qf, read_torch(video_llama, "--video-llama"), llm, **arch)


def convert(base: str, out: str | Path, *, force: bool = False, dtype: str = "keep", hash_inputs: bool = True,
            echo=print, **inputs) -> Path:
    """Plan, print the count table, then (when nothing is missing) write ``out``. Returns its path."""
    from transformers.utils import logging as hf_logging

    if dtype not in DTYPES:
        raise CheckpointError(f"--dtype {dtype!r}: one of {', '.join(DTYPES)}")
    hf_logging.disable_progress_bar()
    p = plan(base, **inputs)
    echo(f"{base}: tensors per output group")
    echo(p.report.table())
    p.report.raise_if_missing()
    final = write_plan(p, out, force=force, dtype=DTYPES[dtype], hash_inputs=hash_inputs)
    echo(f"wrote {final} (use it with --config {final / 'hilmd_paths.yaml'})")
    return final
