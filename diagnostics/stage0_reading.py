"""Does the stage-0 LM read its image slot? Caption accuracy, part by part, on held-out stage-0 clips.

    python -m diagnostics.stage0_reading [--artifacts artifacts/tiny-v3] [--clips 150] [--seed 4242] [--render 512x320]

Renders a stage-0 world the LM never saw (another seed), and lets the frozen stage-0 LM write the
ROLISP caption of each clip greedily, with three things in its image slot:

* ``text``: the scene's text description (every object, where, how it moves), i.e. perfect
  perception: the ceiling of what the LM can make of what it is shown;
* ``visual``: the stage-0 projection of the frozen CLIP tower's pooled keyframe tokens, as the
  fine-tuned model starts (the image-only model; the video model adds four more frames);
* ``empty``: the text "empty road" for every clip: the LM's language prior.

Each caption sentence is scored by exact match (``hilmd.evaluation.parts``) beside the accuracy of
always writing the most frequent reference sentence. Prints one line per slot and, with
``--json``, writes them.
"""

from __future__ import annotations

import argparse
import copy
import json
import sys
from dataclasses import replace
from pathlib import Path

import torch

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from hilmd.artifacts import Stage0Recipe, corpus, encode, keyframe_features, render_world  # noqa: E402
from hilmd.evaluation.parts import part_accuracy  # noqa: E402
from hilmd.text import TextProcessor  # noqa: E402

KEYS = ("risk", "object", "intention", "suggestion", "distinct", "mode_share")


def load(artifacts: Path):
    from safetensors.torch import load_file
    from transformers import LlamaForCausalLM, PreTrainedTokenizerFast

    tok = PreTrainedTokenizerFast.from_pretrained(artifacts / "llm")
    lm = LlamaForCausalLM.from_pretrained(artifacts / "llm").eval()
    w = load_file(str(artifacts / "projection" / "model.safetensors"))
    proj = torch.nn.Linear(w["weight"].shape[1], w["weight"].shape[0])
    proj.load_state_dict(w)
    return tok, lm, proj.eval()


@torch.no_grad()
def greedy(lm, tok, emb: torch.Tensor, max_new_tokens: int = 48) -> str:
    """Greedy decoding from input embeddings (1 x T x D), as ``HiLMD.generate`` decodes."""
    out = lm.generate(inputs_embeds=emb, attention_mask=torch.ones(emb.shape[:2], dtype=torch.long),
                      max_new_tokens=max_new_tokens, do_sample=False, num_beams=1,
                      eos_token_id=tok.eos_token_id, pad_token_id=tok.pad_token_id)
    return tok.decode(out[0], skip_special_tokens=True).strip()


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--artifacts", type=Path, default=None, help="a stage-0 folder (default: the current recipe's)")
    ap.add_argument("--clips", type=int, default=150)
    ap.add_argument("--seed", type=int, default=4242, help="the held-out world's seed (stage 0 trains on 7770)")
    ap.add_argument("--render", default=None, metavar="WxH",
                    help="render the held-out clips at this size (default: the recipe's; the benchmark's "
                         "keyframes are 512x320, its video half that)")
    ap.add_argument("--json", type=Path, default=None)
    args = ap.parse_args(argv)
    from hilmd.artifacts import artifacts_dir

    art = args.artifacts or artifacts_dir()
    recipe = Stage0Recipe(**{k: v for k, v in json.loads((art / "stage0.json").read_text())["recipe"].items()
                             if k in Stage0Recipe.__dataclass_fields__})
    tok, lm, proj = load(art)
    size = {}
    if args.render:
        w, h = (int(v) for v in args.render.lower().split("x"))
        size = {"width": w, "height": h}
    world = render_world(replace(recipe, seed=args.seed, clips=args.clips, **size), progress=False)
    convs = corpus(world)[0::3]          # the plain-caption conversation of each clip
    visual = keyframe_features(world, art / "clip_vision", recipe)
    tp = TextProcessor(copy.deepcopy(tok), num_visual_tokens=visual.shape[1])
    embed = lm.get_input_embeddings()
    refs = {str(i): answer for i, (_, _, answer) in enumerate(convs)}
    out = {}
    for slot in ("text", "visual", "empty"):
        preds = {}
        for i, (scene, prompt, _) in enumerate(convs):
            with torch.no_grad():
                if slot == "visual":
                    ids = torch.tensor([tp.prompt_ids(prompt)])
                    holes = ids == tp.image_token_id
                    emb = embed(ids.masked_fill(holes, tok.pad_token_id))
                    emb = emb.masked_scatter(holes[..., None], proj(visual[i:i + 1]))
                else:
                    text = scene if slot == "text" else "empty road"
                    emb = embed(torch.tensor([encode(tok, text, prompt, "")[:-1]]))   # no eos: the answer follows
            preds[str(i)] = greedy(lm, tok, emb)
        acc = part_accuracy(preds, refs)
        out[slot] = {k: round(v, 1) for k, v in acc.items()}
        cells = "  ".join(f"{k} {acc[k]:.1f}" + (f" (prior {acc[k + '_prior']:.1f})" if k + "_prior" in acc else "")
                          for k in KEYS)
        print(f"{slot:>6}: {cells}", flush=True)
    if args.json:
        args.json.write_text(json.dumps({"artifacts": str(art), "clips": args.clips, "seed": args.seed, **out},
                                        indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
