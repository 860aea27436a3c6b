"""How much of the scene does each visual stream carry? Scenario classification on the tiny benchmark.

``python -m diagnostics.scene_identification [--stream clip|video|hrs|pixels] [--train probe|st|finetune]
[--label scenario|risk|object|suggestion] [--steps 400] [--seed 0] [--data data/synthetic_tiny]
[--clip artifacts/tiny-v3/clip_vision]``

The synthetic benchmark records each clip's scenario (crossing pedestrian, cut-in, braking lead,
red light, cones, ...: 14 kinds, ``synthetic_scenes.jsonl``); the caption's risk sentence and the
suggestion follow from it. This trains a classifier of the scenario (or, with ``--label``, of one
part of the reference caption, the classes the captions' part accuracies score) from the clip on
the training split and prints its validation accuracy beside the majority class's:

* ``clip``: the stage-0 CLIP tower on the 64² frame the temporal stream sees (its pooled tokens,
  exactly as the model computes them); ``probe`` keeps it frozen under a linear head (what a
  frozen-ViT model can read off its tokens), ``finetune`` trains it too (what 64² can carry);
* ``video``: the same tower on all the clip's frames (5 at the tiny scale), the head on every
  frame's tokens side by side; ``probe`` runs the frozen tower frame by frame (can a linear head
  read motion off frozen per-frame tokens?), ``st`` adds the video model's ST-Adapters to the
  frozen tower and trains them with the head (what HiLM-D's video stream can learn to see, at the
  tiny scale's adapter width 32 and learning rate 1e-3), ``finetune`` trains the tower as well;
* ``hrs``: the HRS CNN on the HR frame (192² at the tiny scale), trained from scratch with the
  head (``finetune`` only: it has no pretrained weights to probe);
* ``pixels``: a linear head on the 64² frame average-pooled to 16² (the floor).

Fixed features (``probe``, ``pixels``) are standardised and the head trained full-batch for
``--steps``; trained encoders see mini-batches of ``--batch`` with left-right flips.

What it answers (docs/results.md): whether the tiny model's captions could name the scenario from
the low-resolution stream at all, and how much more the HR frame holds.
"""

from __future__ import annotations

import argparse
import time

import torch
import torch.nn.functional as F

from hilmd.data.testing import split_loaders
from hilmd.evaluation.probe import LABELS, clip_labels, linear_probe


def load(root: str, video: int, hr: int, label: str = "scenario") -> tuple[dict, list[str]]:
    """Clips (T x 64², uint8), HR keyframes (uint8) and class labels of the train and val splits."""
    label_of = clip_labels(root, label)
    names = sorted(set(label_of.values()))
    out = {}
    for split, dl in split_loaders(root, video_size=video, hr_size=hr).items():
        lo, hi, y = [], [], []
        for b in dl:
            lo.append((b["video"] * 255).round().to(torch.uint8))
            hi.append((b["hr"][:, -1] * 255).round().to(torch.uint8))
            y += [names.index(label_of[i]) for i in b["image_id"]]
        out[split] = (torch.cat(lo), torch.cat(hi), torch.tensor(y))
    return out, names


def build(stream: str, train: str, clip: str, classes: int, num_frames: int = 5):
    """(feature function of uint8 frames, its modules, head, trainable parameters, which frame it reads)."""
    if train == "st" and stream != "video":
        raise SystemExit("--train st trains the ST-Adapters of the video stream: use --stream video")
    if stream == "pixels":
        head = torch.nn.Linear(3 * 16 * 16, classes)
        feats = lambda x: F.adaptive_avg_pool2d(x[:, -1].float() / 255, 16).flatten(1)  # noqa: E731
        return feats, [], head, list(head.parameters()), 0
    if stream in ("clip", "video"):
        from hilmd.model.vision import TemporalStream, build_vit

        frames = num_frames if stream == "video" else 1
        st = train == "st"
        enc = TemporalStream(build_vit("clip", pretrained=clip), "clip", num_frames=frames if st else 1,
                             st_adapter=st, st_adapter_dim=32, pool_tokens=16)
        enc.vit.requires_grad_(train == "finetune")
        head = torch.nn.Linear(frames * enc.tokens_per_frame * enc.dim, classes)   # every token, in place
        params = list(head.parameters())
        params += list(enc.vit.parameters()) if train == "finetune" else []
        params += list(enc.st_adapters.parameters()) if st else []
        if st:   # the ST-Adapters see the clip together
            feats = lambda x: enc(x.float() / 255).flatten(1)  # noqa: E731
        else:    # one frame at a time (the keyframe for ``clip``), tokens side by side
            feats = lambda x: torch.cat([enc(x[:, t:t + 1].float() / 255).flatten(1)  # noqa: E731
                                         for t in range(x.shape[1] - frames, x.shape[1])], dim=1)
        return feats, [enc], head, params, 0
    if train != "finetune":
        raise SystemExit("--stream hrs has no pretrained weights to probe: use --train finetune")
    from hilmd.model.hrs_encoder import HRSEncoder, build_backbone

    enc = HRSEncoder(build_backbone("hrs_resnet", {"widths": [32, 64, 128, 256], "depths": [1, 1, 1, 1]}), 3, 128)
    head = torch.nn.Linear(3 * 128, classes)
    feats = lambda x: torch.cat([t.mean(1) for t in enc(x[:, None].float() / 255)], dim=1)  # noqa: E731
    return feats, [enc], head, list(enc.parameters()) + list(head.parameters()), 1


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--data", default="data/synthetic_tiny")
    ap.add_argument("--clip", default="artifacts/tiny-v3/clip_vision")
    ap.add_argument("--stream", default="clip", choices=["clip", "video", "hrs", "pixels"])
    ap.add_argument("--train", default="probe", choices=["probe", "st", "finetune"])
    ap.add_argument("--video", type=int, default=64)
    ap.add_argument("--hr", type=int, default=192)
    ap.add_argument("--steps", type=int, default=400)
    ap.add_argument("--batch", type=int, default=32)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--label", default="scenario", choices=LABELS,
                    help="what to predict: the scenario, or a part of the reference caption")
    a = ap.parse_args(argv)
    torch.manual_seed(a.seed)
    data, names = load(a.data, a.video, a.hr, a.label)
    feats, modules, head, params, which = build(a.stream, a.train, a.clip, len(names), data["train"][0].shape[1])
    lr = 2e-3 if a.stream == "hrs" else 1e-3 if a.train == "st" else 5e-4   # st: the tiny scale's lr_mllm
    opt = torch.optim.AdamW(params, lr=lr, weight_decay=0.05)
    x_tr, y_tr = data["train"][which], data["train"][2]
    x_va, y_va = data["val"][which], data["val"][2]
    g = torch.Generator().manual_seed(a.seed)
    t0 = time.time()

    def val_acc() -> float:
        for m in modules:
            m.eval()
        with torch.no_grad():
            right = sum(int((head(feats(x_va[i:i + 64])).argmax(1) == y_va[i:i + 64]).sum())
                        for i in range(0, len(y_va), 64))
        for m in modules:
            m.train()
        return right / len(y_va)

    if a.train == "probe" or a.stream == "pixels":   # fixed features: standardised, full-batch linear head
        with torch.no_grad():
            f_tr = torch.cat([feats(x_tr[i:i + 64]) for i in range(0, len(y_tr), 64)])
            f_va = torch.cat([feats(x_va[i:i + 64]) for i in range(0, len(y_va), 64)])
        r = linear_probe((f_tr, y_tr), (f_va, y_va), steps=a.steps, head=head)
        acc, majority = r["accuracy"], r["majority"]
        print(f"val {a.label} accuracy {acc:.1f} %  (majority class {majority:.1f} %, {len(names)} classes, "
              f"{len(y_tr)} train / {len(y_va)} val clips)  {vars(a)}")
        return
    for m in modules:
        m.train()
    for step in range(a.steps):
        idx = torch.randint(len(y_tr), (a.batch,), generator=g)
        x = x_tr[idx]
        flip = torch.rand((len(idx),) + (1,) * (x.ndim - 1), generator=g) < 0.5   # left-right flips
        x = torch.where(flip, x.flip(-1), x)
        loss = F.cross_entropy(head(feats(x)), y_tr[idx])
        opt.zero_grad()
        loss.backward()
        opt.step()
        if (step + 1) % 100 == 0 or step == a.steps - 1:
            print(f"step {step + 1:4d} {time.time() - t0:5.0f}s loss {float(loss):.3f} val acc {100 * val_acc():.1f} %",
                  flush=True)
    majority = 100 * torch.bincount(y_va).max().item() / len(y_va)
    print(f"val {a.label} accuracy {100 * val_acc():.1f} %  (majority class {majority:.1f} %, {len(names)} "
          f"classes, {len(y_tr)} train / {len(y_va)} val clips)  {vars(a)}")


if __name__ == "__main__":
    main()
