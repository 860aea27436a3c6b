"""Exact resume through the CLI: a smoke fit SIGKILLed mid-training and resumed with the README's
command (``fit --config <run>/config.yaml --ckpt_path <run>/checkpoints/last.ckpt``) ends with the
same trainable weights, bit for bit, and the same metrics.csv as the uninterrupted run."""

from __future__ import annotations

import csv
import os
import subprocess
import sys
from pathlib import Path

import pytest
import torch

ROOT = Path(__file__).resolve().parents[1]
# 24 clips -> 16 training samples, batch 4: 4 optimizer steps an epoch; 7 steps cross into epoch 1
FIT = ["fit", "--config", "configs/hilmd.yaml", "--config", "configs/data/drama.yaml",
       "--config", "configs/scale/smoke.yaml", "--trainer.max_steps=7", "--wandb.mode=disabled"]


def cli(*args: str, timeout: float = 240) -> subprocess.CompletedProcess:
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(ROOT), str(ROOT / "tests")]))
    return subprocess.run([sys.executable, "-m", "hilmd.cli", *args], cwd=ROOT, env=env, capture_output=True,
                          text=True, timeout=timeout)


def weights(run: Path) -> dict:
    return torch.load(run / "checkpoints" / "final.ckpt", map_location="cpu", weights_only=True)["state_dict"]


@pytest.fixture(scope="module")
def data_and_full(tmp_path_factory):
    base = tmp_path_factory.mktemp("resume")
    data, full = base / "data", base / "full"
    r = cli(*FIT, f"--data.init_args.drama_root={data}", f"--run_dir={full}", "--checkpoint_every=3")
    assert r.returncode == 0, r.stderr[-3000:]
    return data, full


# (checkpoint every, killed before the batch after step): the last checkpoint is mid-epoch 0 (step 3:
# 12 of 16 samples) or at the end of epoch 0 (step 4), the resumed run crosses into epoch 1 or starts it
@pytest.mark.parametrize("every,kill", [(3, 5), (4, 6)])
def test_killed_fit_resumed_with_the_readme_command_equals_uninterrupted(data_and_full, tmp_path, every, kill):
    data, full = data_and_full
    run = tmp_path / "killed"
    r = cli(*FIT, f"--data.init_args.drama_root={data}", f"--run_dir={run}", f"--checkpoint_every={every}",
            "--trainer.callbacks+=resume_helpers.KillOnce", f"--trainer.callbacks.step={kill}",
            f"--trainer.callbacks.marker={tmp_path / 'killed.marker'}")
    assert r.returncode == -9, (r.returncode, r.stderr[-3000:])   # SIGKILL: no teardown, no final.ckpt
    assert not (run / "checkpoints" / "final.ckpt").exists()
    last = run / "checkpoints" / "last.ckpt"
    state = torch.load(last, map_location="cpu", weights_only=True)
    assert state["global_step"] == every
    with open(run / "csv" / "metrics.csv", newline="") as f:
        steps_before = {int(row["step"]) for row in csv.DictReader(f)}
    assert steps_before == set(range(kill))   # every step logged before the kill (losses, learning rates)

    r = cli("fit", "--config", str(run / "config.yaml"), "--ckpt_path", str(last))
    assert r.returncode == 0, r.stderr[-3000:]
    a, b = weights(full), weights(run)
    assert set(a) == set(b) and len(a) > 10
    assert [k for k in a if not torch.equal(a[k], b[k])] == []
    # the resumed metrics.csv holds the steps before the checkpoint, then the resumed ones: the same file
    assert (run / "csv" / "metrics.csv").read_text() == (full / "csv" / "metrics.csv").read_text()
    assert "not resumable" not in r.stderr   # Lightning's warning for a loader without state


@pytest.mark.parametrize("workers", [0, 1])
def test_resumable_sampler_draws_exactly_what_random_sampler_draws(workers):
    """Uninterrupted, the DataModules' loader gives DataLoader(shuffle=True, generator=g)'s batches:
    whole epochs and epochs cut short (max_steps), with and without (persistent) workers."""
    import itertools

    from torch.utils.data import DataLoader

    from hilmd.scaleout import ResumableDataLoader, ResumableRandomSampler

    data = list(range(10))
    kw = dict(batch_size=4, num_workers=workers, persistent_workers=workers > 0)
    g1, g2 = torch.Generator(), torch.Generator()
    plain = DataLoader(data, shuffle=True, generator=g1, **kw)
    ours = ResumableDataLoader(data, sampler=ResumableRandomSampler(data, generator=g2), generator=g2, **kw)
    for take in (None, 2):   # whole epochs, then two batches an epoch
        g1.manual_seed(3)
        g2.manual_seed(3)
        a = [[b.tolist() for b in itertools.islice(plain, take)] for _ in range(3)]
        b = [[b.tolist() for b in itertools.islice(ours, take)] for _ in range(3)]
        assert a == b and a[0] != a[1]
