"""The machine a run's numbers come from, and the kernel pin that makes the small scales machine-independent.

A tiny-scale cell trains a few hundred steps; the last bits of every matmul, convolution and
reduction are amplified into different metrics (issue 27: the same commit, data and stage-0 files
gave row 3 mIoU 8.2 on an AVX-512 machine against 10.0 where the table was recorded). Those bits
depend on which kernels run: ATen's vectorised code path (``AVX512`` / ``AVX2`` / ``DEFAULT``),
MKL's code path for BLAS, oneDNN's ISA for convolutions, and the number of threads that split each
sum. The **kernel pin** fixes all four through the environment variables the libraries read when
they initialise, so it must be in the environment *before* the process imports torch:

==========================  ========  =========================================================
``ATEN_CPU_CAPABILITY``     avx2      ATen's dispatch (``torch.backends.cpu.get_cpu_capability()``)
``MKL_CBWR``                AVX2      MKL's conditional numerical reproducibility (its AVX2 path)
``ONEDNN_MAX_CPU_ISA``      AVX2      oneDNN's (mkldnn's) highest ISA
``OMP_NUM_THREADS``         2         torch / OpenMP threads (``MKL_NUM_THREADS`` alike)
==========================  ========  =========================================================

so that a smoke or tiny run gives the same numbers on any x86-64 CPU with AVX2 (the pinned class).
The project sets it for ``smoke`` and ``tiny`` runs (``PINNED_SCALES``) at its entry points:
``python -m hilmd.cli`` (when a ``configs/scale/{smoke,tiny}*.yaml`` is composed; a command on a
run's own ``config.yaml`` or checkpoint -- a resume, a test of a trained run -- takes the pin that
run recorded, ``recorded_pin``), ``python -m
hilmd.sweep run --scale smoke|tiny`` (its stage 0 and every cell) and ``python -m hilmd.artifacts``
re-execute themselves once with the pin added (``reexec_pinned``), before torch is imported; a cell
the sweep runner starts gets it in its environment (``pinned_env``). A variable already set by the
user wins (it is then recorded as it is, and the record says the pin is not complete);
``HILMD_KERNEL_PIN=off`` turns the pin off. The paper scale (GPUs, bf16) is not pinned. Code that
imports ``hilmd.cli`` in-process (the test suite) is never re-executed: it runs with the
environment it was given.

``machine_record()`` is what ``run_info.json`` and the sweep's ``cell.json`` record: the CPU model
and its vector extensions, torch's capability in use, the BLAS (MKL) and oneDNN versions, the pin
variables as the process sees them, the thread counts; ``machine_class()`` is the one-line name of
the class of machines a record's numbers hold on, which the tables print.
"""

from __future__ import annotations

import json
import os
import platform
import re
import sys
from collections.abc import Mapping, Sequence
from pathlib import Path

PIN_ENV = "HILMD_KERNEL_PIN"       # "off" (or 0 / false / no): no pin
PINNED_SCALES = ("smoke", "tiny")
PIN_THREADS = 2
KERNEL_PIN: dict[str, str] = {
    "ATEN_CPU_CAPABILITY": "avx2",
    "MKL_CBWR": "AVX2",
    "ONEDNN_MAX_CPU_ISA": "AVX2",
    "OMP_NUM_THREADS": str(PIN_THREADS),
    "MKL_NUM_THREADS": str(PIN_THREADS),
}
PINNED_CLASS = f"x86-64 with AVX2 (kernels pinned to AVX2, {PIN_THREADS} threads)"
_REEXEC_MARK = "HILMD_KERNEL_PIN_REEXEC"   # set on the re-executed process: never twice
_SCALE_CONFIG = re.compile(r"(?:^|/)configs/scale/(smoke|tiny|paper)(?:-[\w.-]+)?\.ya?ml$")


def pin_enabled(env: Mapping[str, str] | None = None) -> bool:
    env = os.environ if env is None else env
    return env.get(PIN_ENV, "on").strip().lower() not in ("off", "0", "false", "no")


def pinned_env(scale: str | None, env: Mapping[str, str] | None = None) -> dict[str, str]:
    """``env`` (the process's by default) with the kernel pin added for a pinned scale; a variable
    already set in ``env`` is kept (the user's choice wins), and nothing is added with the pin off or
    for another scale."""
    out = dict(os.environ if env is None else env)
    if scale in PINNED_SCALES and pin_enabled(out):
        for key, value in KERNEL_PIN.items():
            out.setdefault(key, value)
    return out


def scale_of_argv(argv: Sequence[str]) -> str | None:
    """The scale a CLI command line composes: the last ``--config configs/scale/<scale>[-*].yaml``."""
    scale = None
    args = list(argv)
    for i, a in enumerate(args):
        value = a.split("=", 1)[1] if a.startswith("--config=") else (
            args[i + 1] if a == "--config" and i + 1 < len(args) else None)
        if value:
            m = _SCALE_CONFIG.search(value.replace(os.sep, "/"))
            if m:
                scale = m.group(1)
    return scale


def scale_option(argv: Sequence[str], default: str = "tiny") -> str:
    """The value of ``--scale S`` / ``--scale=S`` in ``argv`` (the last one), else ``default``."""
    scale = default
    args = list(argv)
    for i, a in enumerate(args):
        if a.startswith("--scale="):
            scale = a.split("=", 1)[1]
        elif a == "--scale" and i + 1 < len(args):
            scale = args[i + 1]
    return scale


def recorded_pin(argv: Sequence[str]) -> dict[str, str] | None:
    """The pin variables of the run a command line continues or evaluates: the ``run_info.json`` beside
    a ``--config`` file or a ``--ckpt_path`` (or one folder up: ``<run>/checkpoints/last.ckpt``), as
    its ``hardware`` recorded them (``{}``: that run had none); None when no such record is found.
    A resume then runs the kernels the interrupted run ran (its bit-identity needs them), whatever the
    command line says of the scale."""
    args = list(argv)
    paths = []
    for i, a in enumerate(args):
        for opt in ("--config", "--ckpt_path"):
            if a.startswith(opt + "="):
                paths.append(a.split("=", 1)[1])
            elif a == opt and i + 1 < len(args):
                paths.append(args[i + 1])
    for value in paths:
        here = Path(value).parent
        for folder in (here, here.parent):
            info = folder / "run_info.json"
            if info.is_file():
                try:
                    pin = (json.loads(info.read_text()).get("hardware") or {}).get("kernel_pin") or {}
                except (OSError, ValueError):
                    continue
                return {k: v for k, v in (pin.get("variables") or {}).items() if k in KERNEL_PIN and v is not None}
    return None


def cli_env(argv: Sequence[str], env: Mapping[str, str] | None = None) -> dict[str, str]:
    """The environment ``python -m hilmd.cli argv`` should run in: the recorded pin of the run it
    continues (``recorded_pin``), else the pin of the scale it composes (``pinned_env``); a variable
    already set in ``env`` wins, and ``HILMD_KERNEL_PIN=off`` adds nothing."""
    base = dict(os.environ if env is None else env)
    recorded = recorded_pin(argv)
    if recorded is None:
        return pinned_env(scale_of_argv(argv), base)
    if pin_enabled(base):
        for key, value in recorded.items():
            base.setdefault(key, value)
    return base


def reexec_pinned(scale: str | None, module: str, argv: Sequence[str] | None = None,
                  env: Mapping[str, str] | None = None) -> None:
    """Re-execute ``python -m module argv`` once with the kernel pin when ``scale`` is pinned (or with
    ``env``, when given) and the environment lacks part of it (the libraries read it at start-up
    only). Returns when nothing is to be done; otherwise does not return. Call it before importing
    torch (it works after too, at the cost of the import)."""
    env = pinned_env(scale) if env is None else dict(env)
    if env == dict(os.environ) or os.environ.get(_REEXEC_MARK):
        return
    env[_REEXEC_MARK] = "1"
    argv = sys.argv[1:] if argv is None else list(argv)
    print(f"[hilmd] {'scale ' + scale if scale else 'the run it continues'}: kernel pin {pin_text(env)} "
          "(HILMD_KERNEL_PIN=off: none); restarting",
          file=sys.stderr, flush=True)
    sys.stdout.flush()
    os.execve(sys.executable, [sys.executable, "-m", module, *argv], env)


def pin_state(env: Mapping[str, str] | None = None) -> dict:
    """The pin variables as ``env`` has them, and whether they make the whole pin."""
    env = os.environ if env is None else env
    values = {k: env.get(k) for k in KERNEL_PIN}
    return {"variables": values, "complete": all(values[k] == v for k, v in KERNEL_PIN.items()),
            "disabled": not pin_enabled(env)}


def pin_text(env: Mapping[str, str] | None = None) -> str:
    env = os.environ if env is None else env
    return " ".join(f"{k}={env[k]}" for k in KERNEL_PIN if env.get(k) is not None) or "none"


def cpu_info() -> dict:
    """CPU model, vendor and the vector extensions that choose kernels (``/proc/cpuinfo``; ``platform``
    elsewhere)."""
    model = vendor = None
    flags: set[str] = set()
    try:
        text = Path("/proc/cpuinfo").read_text()
    except OSError:
        text = ""
    for line in text.splitlines():
        key, _, value = line.partition(":")
        key, value = key.strip(), value.strip()
        if key == "model name" and model is None:
            model = value
        elif key == "vendor_id" and vendor is None:
            vendor = value
        elif key in ("flags", "Features") and not flags:
            flags = set(value.split())
    wanted = ("avx", "avx2", "fma", "avx512f", "avx512bw", "avx512_vnni", "avx512_bf16", "amx_bf16",
              "amx_tile", "neon", "asimd", "sve")
    return {"model": model or platform.processor() or None, "vendor": vendor,
            "arch": platform.machine(), "isa": [f for f in wanted if f in flags]}


def torch_kernels() -> dict:
    """What torch runs: its CPU capability, MKL / oneDNN (versions from ``torch.__config__.show()``),
    its thread counts."""
    import torch

    config = torch.__config__.show()

    def version(pattern: str) -> str | None:
        m = re.search(pattern, config)
        return m.group(1).strip() if m else None

    blas = re.search(r"BLAS_INFO=(\w+)", config)
    return {
        "cpu_capability": torch.backends.cpu.get_cpu_capability(),
        "blas": blas.group(1) if blas else None,
        "mkl": version(r"Math Kernel Library Version ([^\n]+)") if torch.backends.mkl.is_available() else None,
        "onednn": version(r"MKL-DNN (v[\d.]+)") if torch.backends.mkldnn.is_available() else None,
        "threads": torch.get_num_threads(),
        "interop_threads": torch.get_num_interop_threads(),
    }


def machine_record(with_torch: bool = True, env: Mapping[str, str] | None = None) -> dict:
    """Everything that decides a small run's last bits: CPU, kernels, pin (as ``env``, the process's
    environment by default, has it), threads; ``with_torch=False``: without importing torch (no
    ``torch`` entry)."""
    rec = {"cpu": cpu_info(), "cpu_count": os.cpu_count(),
           "cores_usable": len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else None,
           "platform": platform.platform(), "kernel_pin": pin_state(env)}
    if with_torch:
        try:
            rec["torch"] = torch_kernels()
        except Exception as err:   # noqa: BLE001 - a record must never stop a run
            rec["torch"] = {"error": repr(err)}
    rec["class"] = machine_class(rec)
    return rec


def machine_class(rec: Mapping | None) -> str:
    """One line: the class of machines a record's numbers hold on. Pinned (every variable of the pin,
    torch's capability AVX2 where torch was seen): ``PINNED_CLASS``. Otherwise the machine itself:
    its CPU model, the capability in use and the threads -- the numbers hold on that class only."""
    if not rec:
        return "unknown machine (not recorded)"
    pin = rec.get("kernel_pin") or {}
    kernels = rec.get("torch") or {}
    capability = kernels.get("cpu_capability")
    if pin.get("complete") and capability in (None, "AVX2"):
        return PINNED_CLASS
    cpu = rec.get("cpu") or {}
    threads = kernels.get("threads") or (pin.get("variables") or {}).get("OMP_NUM_THREADS") or "default"
    return (f"{cpu.get('model') or 'unknown CPU'} ({cpu.get('arch') or '?'}), {capability or 'unknown'} kernels, "
            f"{threads} threads, not pinned")


if __name__ == "__main__":   # `python -m hilmd.machine`: this process's record, as JSON
    print(json.dumps(machine_record(), indent=1))
