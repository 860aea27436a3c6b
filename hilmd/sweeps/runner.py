"""The local sweep runner: every cell of a grid as one ``hilmd.cli fit --test_after_fit=true`` process.

Layout under ``<out>/<sweep>/``::

    <row-slug>-seed<k>-<key>/      one cell = the CLI's run directory (--run_dir)
        cell.json                  status (running | done | failed), overrides, seed, scale, command,
                                   git commit, package versions, machine (CPU, torch's capability,
                                   MKL / oneDNN, kernel pin, threads), wall time, peak RSS, metrics, error
        config.yaml                the resolved config (written by the CLI)
        test_metrics.json          the metrics (written by the CLI's test after fit)
        stdout.log, stderr.log
    sweep.json                     the last run's cells and their status
    table.md, table.csv, table.png, ordering.json

A cell's key hashes its resolved overrides (row files inlined, scale values applied), the contents
of every config file it composes (base configs, config-file cell values, the scale overlays: a
changed ``configs/scale/tiny.yaml`` makes new cells, never reuses stale ones), flags, scale and seed. A cell is finished when its ``cell.json`` says
``done``; a rerun skips finished cells and reruns the others (a killed sweep leaves ``running``).
``cell.json`` is written atomically (temporary file + rename).

``--jobs N`` runs N cells at a time (``job_slots``: on CPU each gets cores/N torch threads, on a
GPU node one GPU each).

Nothing outlives or disturbs the sweep:

* one cell's failure of any kind (its CLI exits non-zero, its directory cannot be made, the runner's
  own code raises on it) is recorded with the cell (``cell.json``, ``sweep.json``) and the other
  cells run; the table renders from the cells that finished;
* each cell runs in its own process group, through ``hilmd.sweeps.guard`` (SIGKILL when the runner
  dies, Linux ``PR_SET_PDEATHSIG``); SIGTERM, SIGINT or SIGHUP on the runner ends every running
  cell's whole group and leaves it ``running``; a SIGKILL of the runner ends its cells too;
* a cell runs under an exclusive lock (``.locks/<cell>.lock``, ``fcntl.flock``): a second runner on
  the same ``--out`` waits for the cell the first is running and then takes its result instead of
  running it again; rendering and ``sweep.json`` are under ``.locks/sweep.lock``;
* a cell rerun after a failure or a kill first moves its previous attempt to
  ``.attempts/<cell>-<time>/`` (the CLI refuses a run directory that holds another run), so a cell's
  recorded metrics change only by rerunning that cell.
"""

from __future__ import annotations

import contextlib
import importlib.util
import json
import os
import shlex
import signal
import sys
import threading
import time
import traceback
from concurrent.futures import FIRST_COMPLETED, ThreadPoolExecutor, wait
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from hilmd.sweeps.spec import Cell, Sweep

CLI_ENV = "HILMD_SWEEP_CLI"  # a command prefix replacing `python -m hilmd.cli` (tests use a fake CLI)
STDERR_TAIL = 4000
DONE, FAILED, RUNNING = "done", "failed", "running"


def default_cli() -> list[str]:
    env = os.environ.get(CLI_ENV)
    if env:
        return shlex.split(env)
    return [sys.executable, "-m", "hilmd.cli"]


# ----------------------------------------------------------------------------------------------
# stage-0 hook
# ----------------------------------------------------------------------------------------------
def ensure_artifacts_hook(scale: str, log=print, cells: list[Cell] | None = None, sweep: Sweep | None = None) -> bool:
    """HOOK (stage 0): build the scale's pretrained substitutes before any cell runs.

    Calls ``hilmd.artifacts.ensure_artifacts(scale)`` when that module exists; skips otherwise. With
    the sweep's ``cells``, only what they need: the core and the optional backbones their command
    lines or config files name (``backbones_needed``). Errors raised inside it are not swallowed: a
    broken stage 0 stops the sweep before it starts.
    """
    if importlib.util.find_spec("hilmd.artifacts") is None:
        log(f"[sweep] stage 0: hilmd.artifacts not present, skipped (scale {scale})")
        return False
    from hilmd.artifacts import BACKBONES, backbones_needed, ensure_artifacts  # noqa: PLC0415

    if cells is None or sweep is None:
        ensure_artifacts(scale)
        return True
    texts = []
    for cell in cells:
        args = cell.cli_args(sweep.scale_config(scale))
        texts += args
        for i, a in enumerate(args[:-1]):
            if a == "--config" and (sweep.root / args[i + 1]).is_file():
                texts.append((sweep.root / args[i + 1]).read_text())
    needed = backbones_needed(texts)
    if scale == "tiny" and needed != BACKBONES:
        log(f"[sweep] stage 0: the core{' and ' + ', '.join(needed) if needed else ''} "
            f"(this sweep names no {', '.join(b for b in BACKBONES if b not in needed)})")
    ensure_artifacts(scale, backbones=needed)
    return True


# ----------------------------------------------------------------------------------------------
# records
# ----------------------------------------------------------------------------------------------
def write_json_atomic(path: Path, data: Any) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    tmp.write_text(json.dumps(data, indent=2, sort_keys=False, default=str) + "\n")
    os.replace(tmp, path)


def read_cell(cell_dir: Path) -> dict | None:
    try:
        return json.loads((cell_dir / "cell.json").read_text())
    except (OSError, ValueError):
        return None


def is_done(cell_dir: Path) -> bool:
    rec = read_cell(cell_dir)
    return bool(rec and rec.get("status") == DONE and (cell_dir / "test_metrics.json").is_file())


def environment_record(root: Path) -> dict:
    try:
        from hilmd.runinfo import git_info, package_versions

        return {"git": git_info(root), "packages": package_versions()}
    except Exception as err:  # the record must never stop a sweep
        return {"git": None, "packages": None, "error": repr(err)}


def _machine_record(env: dict[str, str]) -> dict | None:
    try:
        from hilmd.machine import machine_record

        return machine_record(with_torch=False, env=env)
    except Exception as err:  # noqa: BLE001 - the record must never stop a sweep
        return {"error": repr(err)}


def _run_hardware(cell_dir: Path) -> dict | None:
    """The machine as the cell's own process saw it (``run_info.json``'s ``hardware``), if written."""
    try:
        return json.loads((cell_dir / "run_info.json").read_text()).get("hardware")
    except (OSError, ValueError, AttributeError):
        return None


def _tail(path: Path, limit: int = STDERR_TAIL) -> str:
    try:
        data = path.read_bytes()
    except OSError:
        return ""
    return data[-limit:].decode("utf-8", "replace")


# ----------------------------------------------------------------------------------------------
# running one cell
# ----------------------------------------------------------------------------------------------
@dataclass
class CellResult:
    cell: Cell
    dir: Path
    status: str
    wall_time_s: float = 0.0
    skipped: bool = False
    error: str | None = None


class _Child:
    """The running cells' processes, so that SIGTERM on the runner ends them too; once ``stopping``
    is set, a cell whose process ends is left ``running`` (a rerun reruns it) instead of failed."""

    procs: set = set()
    lock = threading.Lock()
    stopping = False

    @classmethod
    def add(cls, proc) -> None:
        with cls.lock:
            cls.procs.add(proc)

    @classmethod
    def discard(cls, proc) -> None:
        with cls.lock:
            cls.procs.discard(proc)

    @classmethod
    def kill_all(cls) -> None:
        with cls.lock:
            cls.stopping = True
            for proc in cls.procs:
                kill_group(proc)


def kill_group(proc) -> None:
    """SIGKILL the cell's whole process group (its CLI, data workers, DDP children)."""
    try:
        os.killpg(proc.pid, signal.SIGKILL)
    except (ProcessLookupError, PermissionError):
        with contextlib.suppress(OSError):
            proc.kill()


# ----------------------------------------------------------------------------------------------
# locks: one runner per cell at a time
# ----------------------------------------------------------------------------------------------
def _lock_path(sweep_out: Path, name: str) -> Path:
    path = sweep_out / ".locks" / f"{name}.lock"
    path.parent.mkdir(parents=True, exist_ok=True)
    return path


def try_lock(sweep_out: Path, name: str):
    """An exclusive ``flock`` on ``.locks/<name>.lock`` (an open file: close it to release), or
    ``None`` when another process holds it. The holder's pid is written into the file."""
    import fcntl

    f = open(_lock_path(sweep_out, name), "a+")
    try:
        fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        f.close()
        return None
    f.seek(0)
    f.truncate()
    f.write(f"{os.getpid()}\n")
    f.flush()
    return f


def lock_holder(sweep_out: Path, name: str) -> str:
    try:
        return _lock_path(sweep_out, name).read_text().strip() or "?"
    except OSError:
        return "?"


@contextlib.contextmanager
def sweep_lock(sweep_out: Path):
    """The sweep's own lock (``sweep.json``, the table): waits for another runner's render."""
    import fcntl

    sweep_out = Path(sweep_out)
    with open(_lock_path(sweep_out, "sweep"), "a+") as f:
        fcntl.flock(f, fcntl.LOCK_EX)
        yield


def set_aside(cell_dir: Path, sweep_out: Path) -> Path | None:
    """Move an unfinished earlier attempt of a cell (a directory) to ``.attempts/<cell>-<time>/``."""
    if not cell_dir.is_dir() or cell_dir.is_symlink():
        return None
    if not any(cell_dir.iterdir()):
        return None
    stamp = time.strftime("%Y%m%d-%H%M%S", time.gmtime())
    dest = sweep_out / ".attempts" / f"{cell_dir.name}-{stamp}-{os.getpid()}"
    n = 1
    while dest.exists():
        n += 1
        dest = dest.with_name(f"{cell_dir.name}-{stamp}-{os.getpid()}-{n}")
    dest.parent.mkdir(parents=True, exist_ok=True)
    os.replace(cell_dir, dest)
    return dest


class _Stopped(Exception):
    """The runner is stopping: the cell's record stays ``running``."""


# ----------------------------------------------------------------------------------------------
# concurrent cells: one job slot per cell in flight
# ----------------------------------------------------------------------------------------------
def _visible_gpus() -> list[str]:
    env = os.environ.get("CUDA_VISIBLE_DEVICES")
    if env is not None:
        return [d.strip() for d in env.split(",") if d.strip()]
    try:
        import torch
    except ImportError:
        return []
    return [str(i) for i in range(torch.cuda.device_count())] if torch.cuda.is_available() else []


def job_slots(jobs: int, cpus: int | None = None, gpus: list[str] | None = None,
              base: dict[str, str] | None = None) -> list[dict[str, str]]:
    """The environment additions of each of ``jobs`` concurrent cells.

    One job: none (the cell has the machine, as without ``--jobs``). Several, on a machine with
    GPUs: the visible GPUs dealt out round-robin (``CUDA_VISIBLE_DEVICES``; a job per GPU is the
    usual choice), each job also getting its share of the cores. Several on CPU: each job gets
    ``cpus // jobs`` (at least 1) torch threads through ``OMP_NUM_THREADS`` / ``MKL_NUM_THREADS``,
    unless ``OMP_NUM_THREADS`` is set already (then it is kept).

    The thread count changes the order of floating-point sums, and a few hundred training steps
    amplify that into different metrics (measured at the tiny scale, seed 0: mIoU 11.1 with 2
    threads, 10.6 with 1): a sweep reruns to the same numbers with the same ``--jobs`` on the same
    machine, and ``cell.json`` records each cell's ``threads``. At the smoke and tiny scales the
    kernel pin (``hilmd.machine``) sets ``OMP_NUM_THREADS`` already, so every job keeps the pin's 2
    threads (the same numbers whatever ``--jobs``). On a 2-core machine two cells at a
    time finish about 10 % sooner than one at a time; on GPU nodes (a cell per GPU) it is the
    way to use them all.
    """
    if jobs < 1:
        raise ValueError(f"jobs must be >= 1, got {jobs}")
    if jobs == 1:
        return [{}]
    base = os.environ if base is None else base
    cpus = cpus or os.cpu_count() or 1
    gpus = _visible_gpus() if gpus is None else gpus
    threads = str(max(1, cpus // jobs))
    slots = []
    for j in range(jobs):
        env = {}
        if "OMP_NUM_THREADS" not in base:
            env["OMP_NUM_THREADS"] = env["MKL_NUM_THREADS"] = threads
        if gpus:
            env["CUDA_VISIBLE_DEVICES"] = gpus[j % len(gpus)]
        slots.append(env)
    return slots


def _peak_tree_rss(pid: int) -> int:
    try:
        import psutil
    except ImportError:
        return 0
    try:
        p = psutil.Process(pid)
        procs = [p, *p.children(recursive=True)]
    except psutil.Error:
        return 0
    total = 0
    for q in procs:
        try:
            total += q.memory_info().rss
        except psutil.Error:
            pass
    return total


def run_cell(
    cell: Cell,
    cell_dir: Path,
    sweep: Sweep,
    cli: list[str],
    env: dict[str, str],
    env_record: dict,
    timeout: float | None = None,
    slot: dict[str, str] | None = None,
) -> CellResult:
    import subprocess

    if slot:
        env = {**env, **slot}

    previous = set_aside(cell_dir, cell_dir.parent)
    cell_dir.mkdir(parents=True, exist_ok=True)   # a file in its place: FileExistsError, a failed cell
    args = cell.cli_args(sweep.scale_config(cell.scale))
    args += [
        f"--run_dir={cell_dir}",
        f"--seed_everything={cell.seed}",
        f"--wandb.group={sweep.name}",
        f"--wandb.name={cell.dirname}",
        f"--wandb.tags={json.dumps([f'sweep:{sweep.name}', f'scale:{cell.scale}', f'row:{cell.label}'])}",
    ]
    command = [*cli, *args]
    record = {
        "status": RUNNING,
        "sweep": sweep.name,
        "label": cell.label,
        "key": cell.key,
        "scale": cell.scale,
        "seed": cell.seed,
        "params": cell.params,
        "config_files": cell.config_files,
        "overrides": cell.overrides,
        "command": command,
        "command_line": shlex.join(command),
        "started": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
        # what the cell ran on: torch threads (OMP_NUM_THREADS; null = torch's default) and GPUs
        "threads": env.get("OMP_NUM_THREADS"),
        "cuda_visible_devices": env.get("CUDA_VISIBLE_DEVICES"),
        # CPU, kernel pin (as the cell's environment has it); replaced by the cell's own record
        # (run_info.json's "hardware": torch's capability, MKL / oneDNN, threads) when it has one
        "machine": _machine_record(env),
        "previous_attempt": str(previous) if previous else None,
        **env_record,
    }
    write_json_atomic(cell_dir / "cell.json", record)

    start = time.monotonic()
    peak_tree = 0
    rusage_maxrss_kib = 0
    timed_out = False
    with open(cell_dir / "stdout.log", "wb") as out, open(cell_dir / "stderr.log", "wb") as err:
        guarded = [sys.executable, "-m", "hilmd.sweeps.guard", str(os.getpid()), "--", *command]
        proc = subprocess.Popen(guarded, cwd=sweep.root, env=env, stdout=out, stderr=err, start_new_session=True)
        _Child.add(proc)
        if _Child.stopping:   # the runner was stopped while this cell was starting
            kill_group(proc)
        status = None
        try:
            while status is None:
                pid, st, usage = os.wait4(proc.pid, os.WNOHANG)
                if pid:
                    status = st
                    rusage_maxrss_kib = usage.ru_maxrss
                    break
                peak_tree = max(peak_tree, _peak_tree_rss(proc.pid))
                if timeout and time.monotonic() - start > timeout:
                    timed_out = True
                    kill_group(proc)
                    _, status, usage = os.wait4(proc.pid, 0)
                    rusage_maxrss_kib = usage.ru_maxrss
                    break
                time.sleep(0.2)
        finally:
            _Child.discard(proc)
        proc.returncode = os.waitstatus_to_exitcode(status)
    if _Child.stopping:
        raise _Stopped(cell.dirname)
    wall = time.monotonic() - start
    rc = proc.returncode

    metrics = None
    error = None
    metrics_path = cell_dir / "test_metrics.json"
    if rc == 0 and not timed_out:
        try:
            metrics = json.loads(metrics_path.read_text())
        except FileNotFoundError:
            error = "the CLI exited 0 but wrote no test_metrics.json (was --test_after_fit honoured?)"
        except ValueError as exc:
            error = f"test_metrics.json is not JSON: {exc}"
    elif timed_out:
        error = f"timed out after {timeout:.0f}s\n" + _tail(cell_dir / "stderr.log")
    else:
        error = f"exit status {rc}\n" + _tail(cell_dir / "stderr.log")

    record.update(
        status=DONE if error is None else FAILED,
        returncode=rc,
        wall_time_s=round(wall, 3),
        # ru_maxrss (KiB on Linux) is the CLI process itself; the polled tree adds data workers.
        peak_rss_mib=round(max(rusage_maxrss_kib * 1024, peak_tree) / 2**20, 1),
        peak_rss_source="max(wait4 ru_maxrss, polled process-tree RSS)",
        finished=time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
        metrics=metrics,
        error=error,
        resolved_config="config.yaml" if (cell_dir / "config.yaml").is_file() else None,
        machine=_run_hardware(cell_dir) or record["machine"],
    )
    write_json_atomic(cell_dir / "cell.json", record)
    return CellResult(cell, cell_dir, record["status"], wall, error=error)


# ----------------------------------------------------------------------------------------------
# running a sweep
# ----------------------------------------------------------------------------------------------
@dataclass
class SweepRun:
    sweep: Sweep
    out: Path
    results: list[CellResult] = field(default_factory=list)

    @property
    def failed(self) -> list[CellResult]:
        return [r for r in self.results if r.status == FAILED]


def _describe_slot(slot: dict[str, str]) -> str:
    parts = []
    if "OMP_NUM_THREADS" in slot:
        parts.append(f"{slot['OMP_NUM_THREADS']} thread(s)")
    if "CUDA_VISIBLE_DEVICES" in slot:
        parts.append(f"GPU {slot['CUDA_VISIBLE_DEVICES']}")
    return ", ".join(parts) or "default threads"


def _fmt_duration(s: float) -> str:
    s = int(round(s))
    h, rem = divmod(s, 3600)
    m, sec = divmod(rem, 60)
    return f"{h}h{m:02d}m{sec:02d}s" if h else (f"{m}m{sec:02d}s" if m else f"{sec}s")


def child_env(base: dict[str, str] | None = None, scale: str | None = None) -> dict[str, str]:
    """The cells' environment: ``base`` (the runner's), offline hubs, and at a smoke or tiny ``scale`` the
    kernel pin (``hilmd.machine.pinned_env``: ATen / MKL / oneDNN at AVX2, 2 threads; a variable set
    by the user wins, ``HILMD_KERNEL_PIN=off`` none)."""
    from hilmd.machine import pinned_env

    env = pinned_env(scale, os.environ if base is None else base)
    env.setdefault("WANDB_MODE", "offline")
    env.setdefault("HF_HUB_OFFLINE", "1")
    env.setdefault("TRANSFORMERS_OFFLINE", "1")
    env.setdefault("PYTHONHASHSEED", "0")
    return env


def run_sweep(
    sweep: Sweep,
    scale: str,
    seeds: list[int],
    out: Path,
    only: list[str] | None = None,
    dry_run: bool = False,
    cli: list[str] | None = None,
    artifacts: bool = True,
    timeout: float | None = None,
    log=print,
    jobs: int = 1,
    check: bool = True,
) -> SweepRun:
    cells = sweep.cells(scale, seeds, only)
    sweep_out = Path(out).resolve() / sweep.name
    run = SweepRun(sweep, sweep_out)
    cli = cli or default_cli()
    if dry_run:
        for i, cell in enumerate(cells, 1):
            state = "done" if is_done(sweep_out / cell.dirname) else "todo"
            log(
                f"[{i}/{len(cells)}] {cell.label} seed {cell.seed} ({state}): "
                f"{shlex.join([*cli, *cell.cli_args(sweep.scale_config(scale))])}"
            )
        return run
    if not cells:
        log(f"[sweep] {sweep.name}: no cell to run (check --only)")
        return run
    if check and cli == default_cli() and CLI_ENV not in os.environ:   # the real CLI: preflight first
        from hilmd.sweeps.check import preflight

        preflight(sweep, scale, only, log)
    if artifacts:
        ensure_artifacts_hook(scale, log, cells, sweep)
    env = child_env(scale=scale)
    env_record = environment_record(sweep.root)

    slots = job_slots(jobs, base=env)   # pinned: the pin's thread count, whatever --jobs
    stop_signals = [signal.SIGTERM, signal.SIGINT, signal.SIGHUP]
    previous = {sig: signal.getsignal(sig) for sig in stop_signals}

    def _on_term(signum, frame):  # end the running cells with the runner; they stay `running`
        _Child.kill_all()
        raise SystemExit(128 + signum)

    for sig in stop_signals:
        signal.signal(sig, _on_term)
    _Child.stopping = False
    sweep_out.mkdir(parents=True, exist_ok=True)
    todo = [c for c in cells if not is_done(sweep_out / c.dirname)]
    log(f"[sweep] {sweep.name} at scale {scale}: {len(cells)} cells, {len(cells) - len(todo)} already done"
        + (f"; {jobs} at a time ({_describe_slot(slots[0])} each)" if jobs > 1 else ""))
    results: dict[int, CellResult] = {}
    durations: list[float] = []
    free = list(range(len(slots)))
    heads = {i: f"[{i}/{len(cells)}] {sweep.name} | {cell.label} | seed {cell.seed}" for i, cell in enumerate(cells, 1)}

    started: dict[int, float] = {}

    def eta_s() -> float:
        """What is left: the running cells' remaining time (mean cell time minus their elapsed
        time), then the cells not started, ``jobs`` at a time."""
        mean = sum(durations) / len(durations) if durations else 0.0
        now = time.monotonic()
        remaining = sorted(max(0.0, mean - (now - t)) for t in started.values())
        waiting = len(todo) - len(durations) - len(started)
        lanes = remaining + [0.0] * (jobs - len(remaining))
        for _ in range(max(0, waiting)):   # each waiting cell goes to the lane that frees first
            lanes.sort()
            lanes[0] += mean
        return max(lanes) if lanes else 0.0

    def finished(i: int, res: CellResult) -> None:
        results[i] = res
        started.pop(i, None)
        durations.append(res.wall_time_s)
        left = len(todo) - len(durations)
        eta = eta_s()
        what = "done" if res.status == DONE else "FAILED"
        log(f"{heads[i]} | {what} in {_fmt_duration(res.wall_time_s)} | {left} left, ETA {_fmt_duration(eta)}")
        if res.error:
            last = res.error.strip().splitlines()[-1] if res.error.strip() else ""
            log(f"    error: {last}")

    pool = ThreadPoolExecutor(max_workers=len(slots), thread_name_prefix="cell")
    running: dict = {}

    def collect(timeout: float | None = None) -> None:
        done, _ = wait(running, timeout=timeout, return_when=FIRST_COMPLETED)
        for fut in done:
            j, k, lock = running.pop(fut)
            free.append(k)
            lock.close()   # the cell's lock is released once its record is final
            finished(j, fut.result())

    queue = list(enumerate(cells, 1))
    waiting_logged: set[int] = set()
    try:
        while queue or running:
            launched = False
            for item in list(queue):
                i, cell = item
                cell_dir = sweep_out / cell.dirname
                if is_done(cell_dir):
                    queue.remove(item)
                    results[i] = CellResult(cell, cell_dir, DONE, skipped=True)
                    log(f"{heads[i]} | done" + (" by another runner" if i in waiting_logged else " before, skipped"))
                    continue
                if not free:
                    break
                lock = try_lock(sweep_out, cell.dirname)
                if lock is None:   # another runner is running this cell: wait for its result
                    if i not in waiting_logged:
                        waiting_logged.add(i)
                        log(f"{heads[i]} | running in another runner (pid {lock_holder(sweep_out, cell.dirname)}), "
                            "waiting for it")
                    continue
                if is_done(cell_dir):   # finished by another runner just now
                    lock.close()
                    continue        # skipped on the next pass
                queue.remove(item)
                k = free.pop(0)
                where = f" ({_describe_slot(slots[k])})" if jobs > 1 else ""
                log(f"{heads[i]} | running in {cell_dir}{where}")
                started[i] = time.monotonic()
                fut = pool.submit(_run_cell_safely, cell, cell_dir, sweep, cli, env, env_record, timeout, slots[k])
                running[fut] = (i, k, lock)
                launched = True
            if running:
                collect(timeout=None if not queue or not free else 0.5)
            elif queue and not launched:
                time.sleep(0.5)   # every cell left is another runner's: poll its lock
    except BaseException:
        _Child.kill_all()   # SIGTERM, Ctrl-C or an error: no cell outlives the runner
        raise
    finally:
        pool.shutdown(wait=True)
        for _j, _k, lock in running.values():
            lock.close()
        for sig, handler in previous.items():
            signal.signal(sig, handler)
    run.results = [results[i] for i in sorted(results)]
    with sweep_lock(sweep_out):
        write_json_atomic(
            sweep_out / "sweep.json",
            {
                "sweep": sweep.name,
                "scale": scale,
                "seeds": seeds,
                "cells": [
                    {
                        "label": r.cell.label,
                        "seed": r.cell.seed,
                        "dir": r.dir.name,
                        "status": r.status,
                        "skipped": r.skipped,
                        **({"error": r.error} if r.error else {}),
                    }
                    for r in run.results
                ],
            },
        )
    return run


def _run_cell_safely(cell: Cell, cell_dir: Path, sweep: Sweep, *args) -> CellResult:
    """``run_cell``, with any error of the runner's own on this cell recorded as the cell's failure."""
    try:
        return run_cell(cell, cell_dir, sweep, *args)
    except _Stopped:
        raise
    except Exception as err:   # noqa: BLE001 - one cell must not stop the sweep
        error = f"the runner could not run this cell: {err!r}\n{traceback.format_exc()}"
        with contextlib.suppress(Exception):   # where the cell's directory takes a record
            rec = read_cell(cell_dir) or {"sweep": sweep.name, "label": cell.label, "key": cell.key,
                                          "scale": cell.scale, "seed": cell.seed}
            rec.update(status=FAILED, error=error)
            write_json_atomic(cell_dir / "cell.json", rec)
        return CellResult(cell, cell_dir, FAILED, error=error)


# ----------------------------------------------------------------------------------------------
# collecting results
# ----------------------------------------------------------------------------------------------
def collect_local(sweep: Sweep, out: Path, scale: str) -> dict[str, list[dict]]:
    """Metrics of the finished cells of this sweep's current grid at ``scale``, by row label.

    Cells whose key is not the key the current files give (an edited row file, another scale) are
    ignored, so a table never mixes stale results in.
    """
    sweep_out = Path(out) / sweep.name
    found: dict[str, list[dict]] = {}
    if not sweep_out.is_dir():
        return found
    records = []
    for path in sorted(sweep_out.glob("*/cell.json")):
        rec = read_cell(path.parent)
        if rec and rec.get("status") == DONE and rec.get("scale") == scale:
            rec["_dirname"] = path.parent.name
            records.append(rec)
    seeds = sorted({int(r.get("seed", 0)) for r in records})
    if not seeds:
        return found
    current = {c.key: c for c in sweep.cells(scale, seeds)}
    for rec in records:
        cell = current.get(rec.get("key"))
        if cell is None or rec.get("metrics") is None:
            continue
        found.setdefault(cell.label, []).append(
            {**rec["metrics"], **_cell_extras(rec, path_of(sweep_out, rec))}
        )
    return found


def path_of(sweep_out: Path, rec: dict) -> Path:
    return sweep_out / f"{rec.get('_dirname') or ''}"


def _cell_extras(rec: dict, cell_dir: Path) -> dict:
    """Columns from the cell's own record: seed, cost, trainable parameters (run_info.json)."""
    extras = {"_seed": rec.get("seed"), "_wall_time_s": rec.get("wall_time_s")}
    if rec.get("machine"):
        from hilmd.machine import machine_class

        extras["_machine"] = machine_class(rec["machine"])
    if rec.get("peak_rss_mib") is not None:
        extras["_peak_rss_mib"] = rec["peak_rss_mib"]
        extras["_peak_rss_gib"] = rec["peak_rss_mib"] / 1024
    try:
        info = json.loads((cell_dir / "run_info.json").read_text())
        trainable = (info.get("parameters") or {}).get("trainable")
        if trainable is not None:
            extras["_trainable_m"] = trainable / 1e6
    except (OSError, ValueError, AttributeError):
        pass
    return extras


def failures_local(sweep: Sweep, out: Path, scale: str) -> dict[str, str]:
    sweep_out = Path(out) / sweep.name
    failed = {}
    for path in sorted(sweep_out.glob("*/cell.json")) if sweep_out.is_dir() else []:
        rec = read_cell(path.parent)
        if rec and rec.get("status") == FAILED and rec.get("scale") == scale:
            failed[rec.get("label", path.parent.name)] = (rec.get("error") or "").strip()
    return failed
