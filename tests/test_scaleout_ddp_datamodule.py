"""2-process DDP (gloo, CPU) through the real CLI and DataModule, as configs/trainer/ddp.yaml runs it:
``use_distributed_sampler: true`` (Lightning shards the loaders with DistributedSampler, which pads a
split that does not divide by the world size with repeats) and validation on.

* evaluation: each id of the val / test split is scored once (the gather drops the padding's
  repeats), and the metrics equal one process's on the same weights;
* gradients: the gradient of the first optimizer step equals one process's over the same global
  batch -- checked on the gradients themselves, since AdamW's first update is about lr * sign(g) and
  would hide a gradient summed over the ranks instead of averaged.

``tests/test_scaleout_ddp.py`` checks the loss and the weights with a test-only harness (its own
sampler, validation off); this file checks the path a user runs.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
import torch

ROOT = Path(__file__).resolve().parents[1]
TESTS = Path(__file__).resolve().parent

# smoke scale, batch 1, 8 training clips, global batch 8: one optimizer step is the whole epoch in
# 1 process (8 micro-batches) and in 2 (4 each), so both average the same 8 per-sample gradients;
# the epoch's end runs validation (3 clips: DistributedSampler pads rank 1 with a repeat).
OVERLAY = """
trainer:
  max_steps: 1
  limit_val_batches: 1.0
  limit_test_batches: 1.0
  check_val_every_n_epoch: 1
  use_distributed_sampler: true
  deterministic: true
  callbacks:
    - class_path: hilmd.scaleout.GlobalBatch
      init_args: {{global_batch: 8}}
    - class_path: ddp_probe.GradProbe
      init_args: {{out: {probe}}}
"""


def _cli(tmp_path: Path, name: str, subcommand: str, devices: int, *extra: str) -> Path:
    run = tmp_path / name
    overlay = tmp_path / f"{name}.yaml"
    strategy = "\n  strategy: {class_path: hilmd.scaleout.HiLMDDDPStrategy}" if devices > 1 else ""
    overlay.write_text(OVERLAY.format(probe=run / "probe") + strategy)
    args = [
        sys.executable, "-m", "hilmd.cli", subcommand, "--config", "configs/hilmd.yaml",
        "--config", "configs/data/drama.yaml", "--config", "configs/scale/smoke.yaml", "--config", str(overlay),
        f"--run_dir={run}", f"--data.init_args.drama_root={tmp_path / 'data'}", "--wandb.mode=disabled",
        "--data.init_args.batch_size=1", f"--trainer.devices={devices}", *extra,
    ]
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT), str(TESTS)]), "CUDA_VISIBLE_DEVICES": "",
           "OMP_NUM_THREADS": "1"}
    env.pop("HILMD_RUN_DIR", None)
    proc = subprocess.run(args, cwd=ROOT, env=env, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, (proc.stdout + proc.stderr)[-4000:]
    return run


def _ids(path: Path) -> list:
    return [p["id"] for p in json.loads(path.read_text())]


def _split_ids(tmp_path: Path, split: str) -> set:
    data = json.loads((tmp_path / "data" / "rolisp" / f"{split}.json").read_text())
    return {a["id"] for a in data["annotations"]}


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """The same fit in 1 and 2 processes (validation at the epoch's end, then test)."""
    tmp = tmp_path_factory.mktemp("ddp_dm")
    # dropout off (LoRA's, the Q-Former's): its masks follow the RNG, which meets the samples in another order
    args = ("--data.init_args.limit_train=8", "--test_after_fit=true", "--model.init_args.llm.lora_dropout=0",
            '--model.init_args.projection.config={"hidden_size": 16, "num_hidden_layers": 1, '
            '"num_attention_heads": 2, "intermediate_size": 32, "hidden_dropout_prob": 0.0, '
            '"attention_probs_dropout_prob": 0.0}')
    one = _cli(tmp, "one", "fit", 1, *args)     # generates the data first (no race on it)
    two = _cli(tmp, "two", "fit", 2, *args)
    return tmp, one, two


@pytest.mark.slow
def test_ddp_evaluation_scores_each_id_once(runs):
    tmp, one, two = runs
    for stage, split in (("val", "val"), ("test", "test")):
        want = _split_ids(tmp, split)
        for run in (one, two):
            ids = _ids(run / f"{stage}_predictions.json")
            assert len(ids) == len(set(ids)), f"{run.name} {stage}: duplicated ids {sorted(ids)}"
            assert set(ids) == want, (run.name, stage, sorted(ids), sorted(want))
            assert json.loads((run / f"{stage}_metrics.json").read_text())["n"] == len(want)
    assert len(_split_ids(tmp, "val")) % 2 == 1, "the val split must not divide by 2 (DistributedSampler pads it)"


@pytest.mark.slow
def test_ddp_first_gradient_equals_one_process(runs):
    _, one, two = runs
    seen = [json.loads((two / "probe" / f"rank{r}_ids.json").read_text()) for r in (0, 1)]
    ref = json.loads((one / "probe" / "rank0_ids.json").read_text())
    assert [s["world_size"] for s in seen] == [2, 2] and ref["world_size"] == 1
    assert ref["accumulate"] == 8 and [s["accumulate"] for s in seen] == [4, 4]
    # the global batch: the same 8 clips, split over the ranks without overlap
    assert sorted(seen[0]["ids"] + seen[1]["ids"]) == sorted(ref["ids"]) and len(set(ref["ids"])) == 8
    g1 = torch.load(one / "probe" / "rank0_grads.pt", weights_only=True)
    g2 = [torch.load(two / "probe" / f"rank{r}_grads.pt", weights_only=True) for r in (0, 1)]
    assert set(g1) == set(g2[0]) == set(g2[1]) and len(g1) > 10
    flat = lambda g: torch.cat([g[k].flatten().double() for k in sorted(g)])  # noqa: E731
    v1, v2a, v2b = flat(g1), flat(g2[0]), flat(g2[1])
    assert v1.norm() > 0
    torch.testing.assert_close(v2a, v2b, rtol=0, atol=0)      # all-reduced: both ranks apply the same step
    ratio = (v2a.norm() / v1.norm()).item()
    assert ratio == pytest.approx(1.0, abs=1e-3), f"DDP gradient / 1-process gradient norm = {ratio:.4f}"
    torch.testing.assert_close(v2a, v1, rtol=1e-3, atol=1e-6 * v1.abs().max().item())


@pytest.mark.slow
def test_ddp_validation_metrics_equal_one_process(runs):
    """``validate`` of the same (initial) weights in 1 and 2 processes: equal metrics. (Not after the fits:
    each rank's BatchNorm running statistics follow its own batches -- sync_batchnorm is off.)"""
    tmp = runs[0]
    one, two = (_cli(tmp, f"validate{n}", "validate", n) for n in (1, 2))
    assert len(_ids(two / "val_predictions.json")) == len(_split_ids(tmp, "val"))
    for stage in ("val",):
        m1, m2 = (json.loads((r / f"{stage}_metrics.json").read_text()) for r in (one, two))
        numbers = [k for k, v in m1.items() if isinstance(v, (int, float)) and not isinstance(v, bool)]
        assert {"bleu4", "miou", "n"} <= set(numbers), sorted(m1)
        for k in numbers:
            assert m2[k] == pytest.approx(m1[k], rel=1e-6, abs=1e-9), (stage, k, m1[k], m2[k])


@pytest.mark.slow
def test_run_metrics_equal_compute_metrics_on_its_own_predictions(runs):
    """<stage>_metrics.json is hilmd.evaluation.compute_metrics on <stage>_predictions.json and the
    split's annotations file, as ``python -m hilmd.evaluate`` scores them (1 process and 2)."""
    from hilmd.evaluation import compute_metrics

    tmp, one, two = runs
    for run in (one, two):
        for stage in ("val", "test"):
            written = json.loads((run / f"{stage}_metrics.json").read_text())
            preds = json.loads((run / f"{stage}_predictions.json").read_text())
            anns = json.loads((tmp / "data" / "rolisp" / f"{stage}.json").read_text())["annotations"]
            again = compute_metrics(anns, preds, metrics=["bleu", "rouge_l", "cider", "iou"],
                                    size_bins=tuple(written["size_bins"]))
            numbers = [k for k, v in again.items() if isinstance(v, (int, float)) and not isinstance(v, bool)]
            assert {"bleu4", "miou", "cider", "n"} <= set(numbers), sorted(again)
            # rel 1e-6: the run scores the loader's float32 boxes, the file holds float64 ones
            for k in numbers:
                assert written[k] == pytest.approx(again[k], rel=1e-6, abs=1e-9), (run.name, stage, k)
