"""The machine record (run_info.json, cell.json) and the kernel pin of the smoke and tiny scales (issue 27)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from hilmd.machine import (
    KERNEL_PIN,
    PINNED_CLASS,
    machine_class,
    machine_record,
    pin_state,
    pinned_env,
    scale_of_argv,
    scale_option,
)

ROOT = Path(__file__).resolve().parents[1]
CLEAN = {k: v for k, v in os.environ.items() if k not in KERNEL_PIN and not k.startswith("HILMD_KERNEL_PIN")}


def test_the_pin_is_added_for_smoke_and_tiny_only_and_the_users_setting_wins():
    for scale in ("smoke", "tiny"):
        env = pinned_env(scale, {"PATH": "/bin"})
        assert {k: env[k] for k in KERNEL_PIN} == KERNEL_PIN == {
            "ATEN_CPU_CAPABILITY": "avx2", "MKL_CBWR": "AVX2", "ONEDNN_MAX_CPU_ISA": "AVX2",
            "OMP_NUM_THREADS": "2", "MKL_NUM_THREADS": "2"}
        assert env["PATH"] == "/bin" and pin_state(env)["complete"]
    assert pinned_env("paper", {"PATH": "/bin"}) == {"PATH": "/bin"}
    assert pinned_env(None, {}) == {}
    mine = pinned_env("tiny", {"OMP_NUM_THREADS": "8"})
    assert mine["OMP_NUM_THREADS"] == "8" and mine["MKL_CBWR"] == "AVX2"
    assert not pin_state(mine)["complete"]                      # recorded as not the pin
    for off in ("off", "0", "false", "OFF"):
        assert pinned_env("tiny", {"HILMD_KERNEL_PIN": off}) == {"HILMD_KERNEL_PIN": off}


def test_the_scale_of_a_command_line():
    assert scale_of_argv(["fit", "--config", "configs/hilmd.yaml", "--config", "configs/scale/tiny.yaml"]) == "tiny"
    assert scale_of_argv(["fit", "--config=/x/configs/scale/smoke-nuscenes.yaml"]) == "smoke"
    assert scale_of_argv(["fit", "--config", "configs/scale/smoke.yaml", "--config", "configs/scale/paper.yaml"]) == "paper"
    assert scale_of_argv(["fit", "--config", "configs/hilmd.yaml", "--model.x=configs/scale/tiny.yaml"]) is None
    assert scale_option(["run", "s.yaml"]) == "tiny"
    assert scale_option(["run", "s.yaml", "--scale", "paper"]) == "paper"
    assert scale_option(["run", "--scale=smoke"]) == "smoke"


def test_the_record_names_the_cpu_the_kernels_and_the_pin():
    rec = machine_record()
    import torch

    assert rec["cpu"]["arch"] and rec["cpu_count"] == os.cpu_count()
    assert rec["torch"]["cpu_capability"] == torch.backends.cpu.get_cpu_capability()
    assert rec["torch"]["threads"] == torch.get_num_threads()
    if torch.backends.mkl.is_available():
        assert rec["torch"]["blas"] == "mkl" and rec["torch"]["mkl"]
    if torch.backends.mkldnn.is_available():
        assert rec["torch"]["onednn"].startswith("v")
    assert set(rec["kernel_pin"]["variables"]) == set(KERNEL_PIN)
    assert "torch" not in machine_record(with_torch=False)


def test_the_machine_class():
    pinned = {"kernel_pin": {"complete": True}, "torch": {"cpu_capability": "AVX2", "threads": 2}}
    assert machine_class(pinned) == PINNED_CLASS
    assert machine_class({"kernel_pin": {"complete": True}}) == PINNED_CLASS   # torch not seen (a cell's start)
    # the pin's variables, but torch ran other kernels (a CPU without AVX2, or set too late): not pinned
    other = {"kernel_pin": {"complete": True}, "torch": {"cpu_capability": "AVX512", "threads": 2},
             "cpu": {"model": "AMD EPYC", "arch": "x86_64"}}
    assert machine_class(other) == "AMD EPYC (x86_64), AVX512 kernels, 2 threads, not pinned"
    assert machine_class(None).startswith("unknown")


def test_run_info_holds_the_machine():
    from hilmd.runinfo import run_info

    info = run_info()
    assert info["hardware"]["torch"]["cpu_capability"] and info["hardware"]["class"]


def _child(code: str, env: dict) -> dict:
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, env=env, capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    return json.loads(out.stdout)


def test_reexec_restarts_once_with_the_pin_and_torch_runs_avx2():
    """``reexec_pinned`` on an unpinned process: ``python -m hilmd.machine`` (the record as JSON) runs
    instead, with the whole pin in its environment and torch's kernels at AVX2."""
    code = "from hilmd.machine import reexec_pinned; reexec_pinned('smoke', 'hilmd.machine', []); print('{}')"
    rec = _child(code, CLEAN)
    assert rec["kernel_pin"]["complete"] and rec["torch"]["threads"] == 2
    if "avx2" in rec["cpu"]["isa"]:
        assert rec["torch"]["cpu_capability"] == "AVX2" and rec["class"] == PINNED_CLASS
    # pinned already, the pin off, or another scale: nothing is restarted
    assert _child(code, {**CLEAN, **KERNEL_PIN}) == {}
    assert _child(code, {**CLEAN, "HILMD_KERNEL_PIN": "off"}) == {}
    assert _child(code.replace("'smoke'", "'paper'"), CLEAN) == {}


def test_reexec_is_not_done_twice():
    """A process that was restarted once and still lacks the pin (something stripped it) goes on."""
    env = {**CLEAN, "HILMD_KERNEL_PIN_REEXEC": "1"}
    code = "from hilmd.machine import reexec_pinned; reexec_pinned('tiny', 'hilmd.machine', []); print('{}')"
    assert _child(code, env) == {}


@pytest.mark.parametrize("entry", ["hilmd.cli"])
def test_the_cli_at_smoke_scale_restarts_under_the_pin(entry, tmp_path):
    out = subprocess.run(
        [sys.executable, "-m", entry, "fit", "--config", "configs/hilmd.yaml", "--config", "configs/data/drama.yaml",
         "--config", "configs/scale/smoke.yaml", "--print_config"],
        cwd=ROOT, env={**CLEAN, "HILMD_HOME": str(tmp_path)}, capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr[-2000:]
    assert "[hilmd] scale smoke: kernel pin ATEN_CPU_CAPABILITY=avx2" in out.stderr
    assert "class_path: hilmd.model.HiLMD" in out.stdout


def test_a_resume_takes_the_pin_its_run_recorded(tmp_path):
    """``fit --config <run>/config.yaml --ckpt_path <run>/checkpoints/last.ckpt`` composes no scale file:
    it runs under the pin the interrupted run recorded in its run_info.json (or none, if it had none)."""
    from hilmd.machine import cli_env, recorded_pin

    run = tmp_path / "run"
    (run / "checkpoints").mkdir(parents=True)
    (run / "config.yaml").write_text("{}\n")
    resume = ["fit", "--config", str(run / "config.yaml"), "--ckpt_path", str(run / "checkpoints" / "last.ckpt")]
    assert recorded_pin(resume) is None and cli_env(resume, {}) == {}   # no record: the scale rule (none here)
    (run / "run_info.json").write_text(json.dumps({"hardware": {"kernel_pin": {"variables": KERNEL_PIN}}}))
    assert recorded_pin(resume) == KERNEL_PIN and cli_env(resume, {}) == KERNEL_PIN
    assert cli_env([f"--ckpt_path={run / 'checkpoints' / 'last.ckpt'}"], {}) == KERNEL_PIN
    assert cli_env(resume, {"HILMD_KERNEL_PIN": "off"}) == {"HILMD_KERNEL_PIN": "off"}
    unpinned = {k: None for k in KERNEL_PIN}
    (run / "run_info.json").write_text(json.dumps({"hardware": {"kernel_pin": {"variables": unpinned}}}))
    # the run had no pin: its resume has none, even beside a tiny scale file
    assert cli_env([*resume, "--config", "configs/scale/tiny.yaml"], {}) == {}
    assert cli_env(["fit", "--config", "configs/scale/tiny.yaml"], {}) == KERNEL_PIN
