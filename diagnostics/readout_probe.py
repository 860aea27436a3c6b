"""Where does a trained run lose what its clips show? Linear probes along the caption pathway.

``python -m diagnostics.readout_probe RUN_DIR [RUN_DIR ...] [--label suggestion|object|scenario|risk]
[--steps 400] [--seed 0] [--no-captions] [--by-row]``

RUN_DIR is a CLI run directory (``config.yaml`` + ``checkpoints/final.ckpt``; every sweep cell is
one). For the training and validation clips of the run's own benchmark, this takes three readings
of the label (by default the caption's suggestion, a near-deterministic function of the scenario):

* ``tokens``: a linear probe on Z_v, the visual tokens the run's trained visual side puts into the
  LLM's image slot (after ST- and P-Adapters and the projection);
* ``state``: a linear probe on the LLM's last-layer hidden state at the last prompt token, where
  it starts writing the answer (what the LLM has read out of Z_v when it decides);
* ``captions``: the run's own greedy captions on the validation clips, scored as
  ``hilmd.evaluation.parts`` scores them (skipped with ``--no-captions``).

All three on the validation split, beside the majority class, one line per run; ``--by-row`` adds
a markdown table of each sweep row's mean ± std over its seeds. A probe above the captions says
that the information reached that point and was lost after it. Probes are trained on the
training split (``hilmd.evaluation.probe.linear_probe``, full-batch, standardised features).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import torch

from hilmd.evaluation.parts import caption_part, summarize, sweep_row
from hilmd.evaluation.probe import LABELS, clip_labels, linear_probe


def readings(run: Path, label: str, steps: int, seed: int, captions: bool) -> dict[str, float]:
    from hilmd.cli import load_run

    model, dm = load_run(run, overrides=["--data.init_args.shuffle=false"])
    dm.setup("fit")
    label_of = clip_labels(dm.drama_root, label, dm.rolisp_dir)
    names = sorted(set(label_of.values()))
    feats: dict[str, dict[str, list]] = {}
    hits = []
    with torch.no_grad():
        for split, loader in (("train", dm.train_dataloader()), ("val", dm.val_dataloader())):
            f = feats.setdefault(split, {"tokens": [], "state": [], "y": []})
            for batch in loader:
                z_v, _ = model.encode_visual(batch)
                emb = model.embed_with_visual(batch["gen_input_ids"], z_v)
                out = model.llm(emb, batch["gen_attention_mask"])
                f["tokens"].append(z_v.flatten(1).float())
                f["state"].append(out.hidden_states[-1][:, -1].float())   # prompts are left-padded
                f["y"] += [names.index(label_of[i]) for i in batch["image_id"]]
                if captions and split == "val" and label != "scenario":
                    hits += [caption_part(p["caption"], label) == label_of[p["image_id"]]
                             for p in model.generate(batch)]
    y = {s: torch.tensor(feats[s]["y"]) for s in feats}
    out = {}
    for key in ("tokens", "state"):
        r = linear_probe((torch.cat(feats["train"][key]), y["train"]), (torch.cat(feats["val"][key]), y["val"]),
                         steps=steps, seed=seed)
        out[key], out["majority"] = r["accuracy"], r["majority"]
    if hits:
        out["captions"] = 100 * sum(hits) / len(hits)
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("runs", nargs="+", type=Path)
    ap.add_argument("--label", default="suggestion", choices=LABELS)
    ap.add_argument("--steps", type=int, default=400)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--no-captions", action="store_true", help="skip generating the validation captions")
    ap.add_argument("--by-row", action="store_true", help="also a table of mean ± std over each sweep row's seeds")
    a = ap.parse_args(argv)
    print(f"val {a.label} accuracy (%): probes on the LLM's visual tokens and on its state where it starts "
          f"writing, and the run's own captions")
    rows: dict[str, list[dict]] = {}
    for run in a.runs:
        r = readings(run, a.label, a.steps, a.seed, not a.no_captions)
        rows.setdefault(sweep_row(run), []).append(r)
        caps = f"{r['captions']:5.1f}" if "captions" in r else "   - "
        print(f"{run.name}: tokens {r['tokens']:5.1f}  state {r['state']:5.1f}  captions {caps}  "
              f"(majority {r['majority']:.1f})", flush=True)
    if a.by_row:
        keys = [k for k in ("tokens", "state", "captions") if all(k in r for v in rows.values() for r in v)]
        print(f"\n| row ({a.label}, val) | seeds | " + " | ".join(keys) + " | majority |")
        print("|---|---|" + "---|" * (len(keys) + 1))
        for name, runs in rows.items():
            s = summarize(runs)
            print(f"| {name} | {len(runs)} | " + " | ".join(f"{s[k][0]:.1f} ± {s[k][1]:.1f}" for k in keys)
                  + f" | {s['majority'][0]:.1f} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
