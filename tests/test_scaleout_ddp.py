"""Scale-out: the global batch -> accumulation rule, and 2-process DDP (gloo, CPU) == 1 process."""

import json
import subprocess
import sys
from pathlib import Path

import pytest
import torch

from hilmd.scaleout import accumulation_steps

RUNNER = Path(__file__).with_name("scaleout_run.py")


def test_accumulation_from_global_batch():
    assert accumulation_steps(64, 8, 8) == 1
    assert accumulation_steps(64, 4, 8) == 2
    assert accumulation_steps(64, 8, 1) == 8
    assert accumulation_steps(64, 2, 2) == 16
    with pytest.raises(ValueError, match="not divisible.*3 device"):
        accumulation_steps(64, 8, 3)
    with pytest.raises(ValueError, match="positive"):
        accumulation_steps(64, 0, 1)


def is_param(key: str) -> bool:
    return not any(s in key for s in ("running_mean", "running_var", "num_batches_tracked"))


def launch(out: Path, *args: str) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, str(RUNNER), "--out", str(out), *args],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )


def finish(proc: subprocess.Popen, timeout: float = 240) -> str:
    out, _ = proc.communicate(timeout=timeout)
    assert proc.returncode == 0, out[-3000:]
    return out


def step_losses(out: Path) -> dict[int, float]:
    """Mean loss over every micro-batch (all ranks) that went into each optimizer step."""
    rows = [r for f in sorted(out.glob("rank*_losses.json")) for r in json.loads(f.read_text())]
    acc = json.loads((out / "accumulate.json").read_text())["accumulate"]
    by_step: dict[int, list[float]] = {}
    for r in rows:
        by_step.setdefault(r["batch_idx"] // acc, []).append(r["loss"])
    return {k: sum(v) / len(v) for k, v in sorted(by_step.items())}


@pytest.mark.slow
def test_ddp_two_processes_equal_one_process(tmp_path):
    """Global batch 4: 1 process x batch 2 x accumulate 2 == 2 processes (gloo) x batch 2 x accumulate 1."""
    one, two = tmp_path / "one", tmp_path / "two"
    common = ["--global-batch", "4", "--batch-size", "2", "--samples", "8", "--max-steps", "2"]
    procs = [
        launch(one, "--devices", "1", "--mirror-ranks", "2", *common),
        launch(two, "--devices", "2", *common),
    ]
    for p in procs:
        finish(p)
    assert json.loads((one / "accumulate.json").read_text()) == {"accumulate": 2, "world_size": 1}
    assert json.loads((two / "accumulate.json").read_text()) == {"accumulate": 1, "world_size": 2}
    # the same samples, micro-batch by micro-batch
    ids_one = [r["ids"] for r in json.loads((one / "rank0_losses.json").read_text())]
    ids_two = [
        r["ids"]
        for f in ("rank0_losses.json", "rank1_losses.json")
        for r in json.loads((two / f).read_text())
    ]
    assert sorted(map(tuple, ids_one)) == sorted(map(tuple, ids_two))
    # the same loss at both optimizer steps (the second one after the first update)
    l1, l2 = step_losses(one), step_losses(two)
    assert list(l1) == list(l2) == [0, 1]
    # Step 0 is before any update and must agree to float precision; step 1 follows one AdamW update,
    # whose round-off amplification (see below) moves the loss by ~2e-5 relative (seen with the HRS
    # position code): 1e-4 still tells a wrong gradient average (a factor 2 in the lr-sized update) apart.
    assert l1[0] == pytest.approx(l2[0], rel=1e-5, abs=1e-6)
    assert l1[1] == pytest.approx(l2[1], rel=1e-4, abs=1e-6)
    # the same weights: the difference is tiny against what training moved. (Not elementwise: AdamW
    # divides by sqrt(v), so float round-off in a near-zero gradient -- all-reduce vs accumulation
    # sum in another order -- becomes an lr-sized difference in a handful of entries.)
    init = torch.load(one / "init.pt", weights_only=True)
    w1, w2 = (torch.load(d / "final.pt", weights_only=True) for d in (one, two))
    keys = [k for k in w1 if is_param(k)]
    norm = lambda ts: sum((t.double() ** 2).sum() for t in ts).sqrt().item()  # noqa: E731
    moved = norm(w1[k] - init[k] for k in keys)
    diff = norm(w1[k] - w2[k] for k in keys)
    assert moved > 0.1, moved
    assert diff < 1e-2 * moved, (diff, moved)


@pytest.mark.parametrize("name", ["default", "ddp", "fsdp"])
def test_trainer_configs_instantiate(name):
    import yaml
    from jsonargparse import ArgumentParser
    from lightning.pytorch import Trainer

    from hilmd.scaleout import GlobalBatch, HiLMDDDPStrategy, HiLMDFSDPStrategy

    # the trainer group's own fields (`--trainer configs/trainer/<name>.yaml`)
    cfg = yaml.safe_load((Path(__file__).parents[1] / "configs" / "trainer" / f"{name}.yaml").read_text())
    if name != "default":
        assert cfg["precision"] == "bf16-mixed"
    cfg.update(accelerator="cpu", devices=1 if name == "default" else 2)  # no GPU here
    parser = ArgumentParser()
    parser.add_class_arguments(Trainer, "trainer", fail_untyped=False)
    trainer = parser.instantiate_classes(parser.parse_object({"trainer": cfg})).trainer
    assert any(isinstance(c, GlobalBatch) and c.global_batch == 64 for c in trainer.callbacks)
    expected = {"ddp": HiLMDDDPStrategy, "fsdp": HiLMDFSDPStrategy}.get(name)
    if expected:
        assert isinstance(trainer.strategy, expected)
    if name == "ddp":
        assert trainer.strategy._ddp_kwargs.get("find_unused_parameters") is False
    if name == "fsdp":
        assert trainer.strategy.kwargs.get("use_orig_params") is True


EVAL_RUNNER = Path(__file__).with_name("scaleout_eval_run.py")


@pytest.mark.slow
def test_ddp_evaluation_equals_one_process(tmp_path):
    """Validation of 5 clips on 2 processes (DistributedSampler pads rank 1 with a repeat of clip 0):
    the callback's files and the torchmetrics IoU logged on both ranks equal one process's."""
    one, two = tmp_path / "one", tmp_path / "two"
    procs = [subprocess.Popen([sys.executable, str(EVAL_RUNNER), "--out", str(d), "--devices", str(n)],
                              stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
             for d, n in ((one, 1), (two, 2))]
    for p in procs:
        finish(p)
    ranks = [json.loads((two / f"rank{r}_logged.json").read_text()) for r in (0, 1)]
    assert sorted(ranks[0]["ids"] + ranks[1]["ids"]) == [0, 0, 1, 2, 3, 4]    # the padded repeat happened
    single = json.loads((one / "rank0_logged.json").read_text())["logged"]
    m1, m2 = (json.loads((d / "val_metrics.json").read_text()) for d in (one, two))
    p1, p2 = (json.loads((d / "val_predictions.json").read_text()) for d in (one, two))
    assert sorted(p["id"] for p in p2) == [0, 1, 2, 3, 4]                       # one row per clip
    assert {p["id"]: p["caption"] for p in p1} == {p["id"]: p["caption"] for p in p2}
    assert m2["n"] == 5
    for key in ("miou", "iou_s", "iou_m", "iou_l", "bleu4", "cider"):
        if m1.get(key) is None:
            assert m2.get(key) is None and f"val/{key}" not in ranks[0]["logged"]
            continue
        assert m2[key] == pytest.approx(m1[key], rel=1e-5, abs=1e-6), key
        for r in ranks:      # the same number on both ranks, from the synced metric / the broadcast
            assert r["logged"][f"val/{key}"] == pytest.approx(single[f"val/{key}"], rel=1e-5, abs=1e-5), key
            assert r["logged"][f"val/{key}"] == pytest.approx(m2[key], rel=1e-5, abs=1e-5), key


def test_the_launcher_sets_the_number_of_nodes():
    from hilmd.scaleout import launcher_num_nodes, resolve_num_nodes

    torchrun = {"WORLD_SIZE": "16", "LOCAL_WORLD_SIZE": "8", "GROUP_WORLD_SIZE": "2", "RANK": "9", "LOCAL_RANK": "1",
                "GROUP_RANK": "1", "MASTER_ADDR": "127.0.0.1", "MASTER_PORT": "29500", "TORCHELASTIC_RUN_ID": "x"}
    slurm = {"SLURM_NTASKS": "24", "SLURM_NNODES": "3", "SLURM_JOB_NAME": "train", "SLURM_NODELIST": "n[1-3]",
             "SLURM_PROCID": "0", "SLURM_LOCALID": "0", "SLURM_NODEID": "0"}
    assert launcher_num_nodes(torchrun) == 2
    assert launcher_num_nodes({k: v for k, v in torchrun.items() if k != "GROUP_WORLD_SIZE"}) == 2
    assert launcher_num_nodes(slurm) == 3
    assert launcher_num_nodes({}) is None
    assert resolve_num_nodes(1, slurm) == 3 and resolve_num_nodes(None, torchrun) == 2 and resolve_num_nodes(1, {}) == 1
    with pytest.raises(ValueError, match="trainer.num_nodes=4 but the launcher started 3 nodes"):
        resolve_num_nodes(4, slurm)
    import yaml

    ddp = yaml.safe_load((Path(__file__).parents[1] / "configs" / "trainer" / "ddp.yaml").read_text())
    assert "num_nodes" not in ddp    # it follows the launcher


def _free_port() -> int:
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.mark.slow
def test_two_nodes_on_localhost_equal_one_process(tmp_path):
    """Two torchrun agents (--nnodes 2 --nproc-per-node 1, c10d rendezvous on 127.0.0.1, gloo, CPU) ==
    one process with the same global batch 4: the same first gradient, the same loss at each step;
    GlobalBatch counts the nodes (accumulation 1 on 2 nodes x batch 2, 2 in one process)."""
    import os

    one, two = tmp_path / "one", tmp_path / "two"
    common = ["--global-batch", "4", "--batch-size", "2", "--samples", "8", "--max-steps", "2"]
    endpoint = f"127.0.0.1:{_free_port()}"
    env = dict(os.environ, GLOO_SOCKET_IFNAME="lo", TP_SOCKET_IFNAME="lo")
    nodes = [subprocess.Popen(
        [sys.executable, "-m", "torch.distributed.run", "--nnodes", "2", "--nproc-per-node", "1",
         "--rdzv-backend", "c10d", "--rdzv-endpoint", endpoint, "--local-addr", "127.0.0.1",
         str(RUNNER), "--out", str(two), "--num-nodes", "auto", *common],
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=env) for _ in range(2)]
    single = launch(one, "--devices", "1", "--mirror-ranks", "2", *common)
    try:
        for p in [*nodes, single]:
            finish(p)
    finally:
        for p in nodes:
            if p.poll() is None:
                p.kill()
    assert json.loads((two / "accumulate.json").read_text()) == {"accumulate": 1, "world_size": 2, "num_nodes": 2}
    assert json.loads((one / "accumulate.json").read_text()) == {"accumulate": 2, "world_size": 1}
    g1, g2 = (torch.load(d / "first_grad.pt", weights_only=True) for d in (one, two))
    assert sorted(g1) == sorted(g2) and len(g1) > 10
    for k in g1:
        assert torch.allclose(g1[k], g2[k], rtol=1e-4, atol=1e-6), k
    l1, l2 = step_losses(one), step_losses(two)
    assert list(l1) == list(l2) == [0, 1]
    assert l1[0] == pytest.approx(l2[0], rel=1e-5, abs=1e-6)
    assert l1[1] == pytest.approx(l2[1], rel=1e-4, abs=1e-6)
