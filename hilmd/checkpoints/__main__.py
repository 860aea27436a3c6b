"""``python -m hilmd.checkpoints convert --base B [inputs] --out DIR`` (see ``hilmd.checkpoints``)."""

from __future__ import annotations

import argparse
import sys

from . import BASES, DTYPES, CheckpointError, convert


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m hilmd.checkpoints",
                                description="Released weights -> the local folders the paper configs use.")
    sub = p.add_subparsers(dest="command", required=True)
    c = sub.add_parser("convert", help="convert one base's release files into DIR",
                       description="Writes DIR/vision, DIR/qformer (+ video_qformer, llm), DIR/hilmd_paths.yaml "
                                   "and DIR/conversion.json. See docs/checkpoints.md.")
    c.add_argument("--base", required=True, choices=BASES)
    c.add_argument("--eva-vit", help="minigpt4, video_llama: LAVIS's eva_vit_g.pth")
    c.add_argument("--qformer", help="minigpt4, video_llama: BLIP-2's stage-1 blip2_pretrained_flant5xxl.pth")
    c.add_argument("--minigpt4", help="minigpt4: MiniGPT-4's checkpoint (pretrained_minigpt4.pth)")
    c.add_argument("--video-llama", help="video_llama: the vision-language checkpoint (finetune-vicuna7b-v2.pth)")
    c.add_argument("--llm", help="minigpt4, video_llama: the Vicuna / LLaMA folder (recorded in the overlay, not copied)")
    c.add_argument("--hf", help="blip2, instructblip: the Hugging Face model + processor folder")
    c.add_argument("--out", required=True, help="the output folder DIR (built in DIR.tmp, renamed at the end)")
    c.add_argument("--force", action="store_true", help="replace an existing DIR")
    c.add_argument("--dtype", default="keep", choices=list(DTYPES), help="cast floating tensors (default: keep)")
    c.add_argument("--no-hash", dest="hash_inputs", action="store_false",
                   help="record the inputs' paths without sizes and sha256 in conversion.json")
    c.add_argument("--vit-layers", type=int, help="EVA blocks the model keeps (default 39, as LAVIS builds)")
    c.add_argument("--vit-heads", type=int, help="ViT attention heads (default width / 88, EVA-g's 16)")
    c.add_argument("--qformer-heads", type=int, help="Q-Former attention heads (default width / 64, BERT's 12)")
    a = p.parse_args(argv)
    try:
        convert(a.base, a.out, force=a.force, dtype=a.dtype, hash_inputs=a.hash_inputs,
                eva_vit=a.eva_vit, qformer=a.qformer, minigpt4=a.minigpt4, video_llama=a.video_llama,
                hf=a.hf, llm=a.llm, vit_layers=a.vit_layers, vit_heads=a.vit_heads, qformer_heads=a.qformer_heads)
    except CheckpointError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
