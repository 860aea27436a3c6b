"""The local sweep runner against a fake CLI: resume after a kill, failures recorded, seeds, records.

The fake CLI stands in for ``python -m hilmd.cli``: it writes ``config.yaml`` and
``test_metrics.json`` into ``--run_dir`` (metrics derived from the overrides), logs each call, and
can be told to fail or to kill the runner that started it.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from hilmd.sweeps.runner import collect_local, job_slots, run_sweep
from hilmd.sweeps.spec import load_sweep

ROOT = Path(__file__).resolve().parents[1]
SWEEP = ROOT / "sweeps" / "ablation-adapters.yaml"

FAKE_CLI = textwrap.dedent(
    r"""
    import json, os, signal, sys, time
    from pathlib import Path
    args = sys.argv[1:]
    opts = dict(a[2:].split("=", 1) for a in args if a.startswith("--") and "=" in a)
    run_dir = Path(opts["run_dir"])
    with open(os.environ["FAKE_CLI_LOG"], "a") as f:
        f.write(run_dir.name + "\n")
    timeline = os.environ.get("FAKE_TIMELINE")
    if timeline:   # start / end times, pid and thread setting of each call, for the --jobs tests
        with open(timeline, "a") as f:
            f.write(json.dumps({"cell": run_dir.name, "event": "start", "t": time.time(), "pid": os.getpid(),
                                "omp": os.environ.get("OMP_NUM_THREADS")}) + "\n")
        time.sleep(float(os.environ.get("FAKE_SLEEP", "0")))
        with open(timeline, "a") as f:
            f.write(json.dumps({"cell": run_dir.name, "event": "end", "t": time.time()}) + "\n")
    joined = " ".join(args)
    beat = os.environ.get("FAKE_HEARTBEAT")
    if beat:   # write forever (with a grandchild in the same process group doing the same)
        import subprocess
        loop = "import sys, time\nwhile True:\n    open(sys.argv[1], 'a').write('.'); time.sleep(0.05)\n"
        subprocess.Popen([sys.executable, "-c", loop, beat + ".grandchild"])
        while True:
            with open(beat, "a") as f:
                f.write(".")
            time.sleep(0.05)
    kill = os.environ.get("FAKE_KILL_PARENT_ON")
    if kill and kill in joined:
        os.kill(os.getppid(), signal.SIGKILL)
        time.sleep(0.5)
        sys.exit(1)
    fail = os.environ.get("FAKE_FAIL_ON")
    if fail and fail in joined:
        sys.stderr.write("Traceback (most recent call last):\nRuntimeError: boom in the fake model\n")
        sys.exit(3)
    assert args[0] == "fit" and opts.get("test_after_fit") == "true", args
    run_dir.mkdir(parents=True, exist_ok=True)
    (run_dir / "config.yaml").write_text("\n".join(args) + "\n")
    n = int(opts.get("model.init_args.spatial.num_p_adapters", 0))
    seed = int(opts.get("seed_everything", 0))
    metrics = {"bleu4": 50.0 + n + 0.5 * seed, "miou": 40.0 + 4 * n - seed, "n": 10,
               "size_bins": {"small": "<32^2", "large": ">96^2"}}
    (run_dir / "test_metrics.json").write_text(json.dumps(metrics))
    """
)


@pytest.fixture
def fake(tmp_path):
    script = tmp_path / "fake_cli.py"
    script.write_text(FAKE_CLI)
    log = tmp_path / "calls.log"
    log.touch()
    env = {k: v for k, v in os.environ.items() if not k.startswith("FAKE_")}
    env.update(FAKE_CLI_LOG=str(log), WANDB_MODE="disabled", HILMD_HOME=str(tmp_path))
    return {"cli": [sys.executable, str(script)], "log": log, "env": env, "out": tmp_path / "results"}


def _calls(log: Path) -> list[str]:
    return [line for line in log.read_text().splitlines() if line]


def _sweep_command(out: Path, *extra) -> list[str]:
    """``python -m hilmd.sweep run`` on the adapters sweep at smoke scale, without stage 0."""
    return [sys.executable, "-m", "hilmd.sweep", "run", str(SWEEP), "--scale", "smoke", "--out", str(out),
            "--no-artifacts", *extra]


def _runner(fake, *extra, env=None):
    cmd = _sweep_command(fake["out"], "--cli", " ".join(fake["cli"]), *extra)
    return subprocess.run(
        cmd, cwd=ROOT, env={**fake["env"], **(env or {})}, capture_output=True, text=True, timeout=60
    )


def _records(out: Path) -> dict[str, dict]:
    recs = {}
    for p in out.glob("ablation-adapters/*/cell.json"):
        rec = json.loads(p.read_text())
        recs[rec["label"]] = {**rec, "_dir": p.parent.name}
    return recs


def test_killed_sweep_resumes_without_rerunning_finished_cells(fake):
    first = _runner(fake, env={"FAKE_KILL_PARENT_ON": "num_p_adapters=2"})
    assert first.returncode == -9, first.stderr  # the runner itself was killed during cell "2"
    recs = _records(fake["out"])
    assert recs["1"]["status"] == "done"
    assert recs["2"]["status"] == "running"  # left unfinished by the kill
    assert "3" not in recs
    calls_before = _calls(fake["log"])
    assert len(calls_before) == 2

    second = _runner(fake)
    assert second.returncode == 0, second.stdout + second.stderr
    calls = _calls(fake["log"])[len(calls_before) :]
    dirs = {lbl: rec for lbl, rec in _records(fake["out"]).items()}
    assert all(rec["status"] == "done" for rec in dirs.values()) and len(dirs) == 4
    first_dir = recs["1"]["_dir"]
    assert first_dir not in calls, "the finished cell ran again"
    assert len(calls) == 3  # cells 2 (rerun), 3, 4
    assert "done before, skipped" in second.stdout
    assert "ETA" in second.stdout
    table = (fake["out"] / "ablation-adapters" / "table.md").read_text()
    assert "| 3 | 56.3 | 53.0 | 60.5 | 52.0 |" in table  # B4 paper/ours, mIoU paper/ours for row 3


def test_failing_cell_is_recorded_and_the_others_run(fake):
    res = _runner(fake, env={"FAKE_FAIL_ON": "num_p_adapters=3"})
    assert res.returncode == 1, res.stdout + res.stderr
    recs = _records(fake["out"])
    assert [recs[k]["status"] for k in "1234"] == ["done", "done", "failed", "done"]
    assert "boom in the fake model" in recs["3"]["error"]
    assert recs["3"]["returncode"] == 3
    assert "FAILED" in res.stdout
    table = (fake["out"] / "ablation-adapters" / "table.md").read_text()
    assert "failed" in table and "boom" in table
    # rerun without the fault: only the failed cell runs, its failed attempt moved aside first
    n = len(_calls(fake["log"]))
    assert _runner(fake).returncode == 0
    assert len(_calls(fake["log"])) == n + 1
    attempts = list((fake["out"] / "ablation-adapters" / ".attempts").glob(f"{recs['3']['_dir']}-*/cell.json"))
    assert len(attempts) == 1 and json.loads(attempts[0].read_text())["status"] == "failed"
    assert _records(fake["out"])["3"]["previous_attempt"] == str(attempts[0].parent)
    assert _records(fake["out"])["3"]["status"] == "done"


def test_a_cell_whose_directory_is_a_file_fails_alone_and_the_table_renders(fake):
    cells = {c.label: c for c in load_sweep(SWEEP).cells("smoke", [0])}
    blocker = fake["out"] / "ablation-adapters" / cells["2"].dirname
    blocker.parent.mkdir(parents=True)
    blocker.write_text("not a directory\n")
    res = _runner(fake)
    assert res.returncode == 1, res.stdout + res.stderr
    recs = _records(fake["out"])
    assert sorted(recs) == ["1", "3", "4"] and all(r["status"] == "done" for r in recs.values())
    assert blocker.read_text() == "not a directory\n"   # the user's file is left alone
    sweep_json = json.loads((fake["out"] / "ablation-adapters" / "sweep.json").read_text())
    failed = [c for c in sweep_json["cells"] if c["status"] == "failed"]
    assert [c["label"] for c in failed] == ["2"] and "FileExistsError" in failed[0]["error"]
    table = (fake["out"] / "ablation-adapters" / "table.md").read_text()
    assert "| 3 | 56.3 | 53.0 |" in table and "- 2:" in table


def _wait_for(pred, seconds: float = 30.0) -> bool:
    import time

    deadline = time.time() + seconds
    while time.time() < deadline:
        if pred():
            return True
        time.sleep(0.1)
    return False


def _grows(path: Path, seconds: float = 0.6) -> bool:
    import time

    before = path.stat().st_size if path.exists() else 0
    time.sleep(seconds)
    return (path.stat().st_size if path.exists() else 0) > before


@pytest.mark.parametrize("sig", ["SIGTERM", "SIGINT", "SIGKILL"])
def test_a_signalled_runner_leaves_no_cell_writing(fake, tmp_path, sig):
    """SIGTERM / SIGINT: the runner ends each cell's whole process group (a grandchild too);
    SIGKILL: the cell dies with its runner (parent-death signal), so a rerun finds no orphan writing."""
    import signal

    beat = tmp_path / "heartbeat"
    env = {**fake["env"], "FAKE_HEARTBEAT": str(beat)}
    proc = subprocess.Popen(_sweep_command(fake["out"], "--cli", " ".join(fake["cli"])), cwd=ROOT, env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        assert _wait_for(lambda: beat.exists() and Path(str(beat) + ".grandchild").exists()), "the cell did not start"
        assert _grows(beat)
        proc.send_signal(getattr(signal, sig))
        rc = proc.wait(timeout=20)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert rc == (-9 if sig == "SIGKILL" else 128 + getattr(signal, sig))
    if sig == "SIGKILL":   # the CLI itself is gone at once; its own children are its business
        assert _wait_for(lambda: not _grows(beat, 0.3), 5), "the cell goes on writing after its runner died"
    else:
        assert _wait_for(lambda: not _grows(beat, 0.3) and not _grows(Path(str(beat) + ".grandchild"), 0.3), 5)
        assert [r["status"] for r in _records(fake["out"]).values()] == ["running"]
    if sig == "SIGKILL":   # kill the orphaned grandchild of the fake so it does not outlive the test
        import psutil

        for p in psutil.process_iter(["cmdline"]):
            if str(beat) + ".grandchild" in " ".join(p.info["cmdline"] or []):
                p.kill()


def test_two_runners_on_one_out_run_each_cell_once(fake, tmp_path):
    timeline = tmp_path / "timeline.jsonl"
    env = {**fake["env"], "FAKE_TIMELINE": str(timeline), "FAKE_SLEEP": "0.8"}
    cmd = _sweep_command(fake["out"], "--cli", " ".join(fake["cli"]))
    procs = [subprocess.Popen(cmd, cwd=ROOT, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
             for _ in range(2)]
    outs = [p.communicate(timeout=90) for p in procs]
    assert [p.returncode for p in procs] == [0, 0], outs
    starts = [e["cell"] for e in _timeline(timeline) if e["event"] == "start"]
    assert sorted(starts) == sorted(set(starts)) and len(starts) == 4, starts   # each cell once
    assert all(r["status"] == "done" for r in _records(fake["out"]).values())
    assert "| 3 | 56.3 | 53.0 | 60.5 | 52.0 |" in (fake["out"] / "ablation-adapters" / "table.md").read_text()


def test_cell_record_and_seeds(fake, tmp_path):
    sweep = load_sweep(SWEEP)
    logs: list[str] = []
    env_backup = dict(os.environ)
    os.environ.update(fake["env"])
    try:
        run = run_sweep(
            sweep,
            "smoke",
            [0, 1],
            fake["out"],
            only=["2", "3"],
            cli=fake["cli"],
            artifacts=False,
            log=logs.append,
        )
    finally:
        os.environ.clear()
        os.environ.update(env_backup)
    assert len(run.results) == 4 and not run.failed
    rec = json.loads((run.results[0].dir / "cell.json").read_text())
    for key in (
        "overrides",
        "seed",
        "scale",
        "git",
        "packages",
        "wall_time_s",
        "peak_rss_mib",
        "metrics",
        "command",
    ):
        assert key in rec, key
    assert rec["overrides"]["model.init_args.spatial.num_p_adapters"] == 2
    assert rec["git"]["commit"] and rec["packages"]["wandb"]
    assert rec["peak_rss_mib"] > 1  # a python process is several MiB
    assert rec["resolved_config"] == "config.yaml"
    assert "--config configs/scale/smoke.yaml" in rec["command_line"]
    assert "--seed_everything=1" in json.loads((run.results[1].dir / "cell.json").read_text())["command_line"]
    results = collect_local(sweep, fake["out"], "smoke")
    assert sorted(results) == ["2", "3"] and len(results["2"]) == 2
    from hilmd.sweeps.render import render

    table = render(sweep, results, "smoke", fake["out"] / "ablation-adapters")
    row3 = next(r for r in table["rows"] if r["label"] == "3")
    assert row3["values"]["bleu4"]["ours"] == pytest.approx(53.25)  # seeds 0, 1: 53.0, 53.5
    assert row3["values"]["bleu4"]["std"] == pytest.approx(0.353553, rel=1e-4)
    assert "53.2 ± 0.4" in (fake["out"] / "ablation-adapters" / "table.md").read_text()
    assert collect_local(sweep, fake["out"], "tiny") == {}  # another scale's cells are other cells


def test_keys_change_with_scale_seed_and_overrides():
    sweep = load_sweep(SWEEP)
    a = sweep.cells("tiny", [0])
    assert len({c.key for c in a}) == 4
    assert {c.key for c in a}.isdisjoint({c.key for c in sweep.cells("smoke", [0])})
    assert {c.key for c in a}.isdisjoint({c.key for c in sweep.cells("tiny", [1])})
    assert [c.key for c in a] == [c.key for c in load_sweep(SWEEP).cells("tiny", [0])]  # stable


def test_dry_run_prints_commands_and_runs_nothing(fake):
    res = _runner(fake, "--dry-run", "--only", "4")
    assert res.returncode == 0, res.stderr
    assert "num_p_adapters=4" in res.stdout and "num_p_adapters=3" not in res.stdout
    assert _calls(fake["log"]) == []


@pytest.mark.slow
def test_one_real_cell_runs_fit_then_test_at_smoke_scale(tmp_path):
    """The runner and the real ``hilmd.cli`` agree: run dir, --test_after_fit, metrics, resolved config."""
    import importlib.util

    for mod in ("hilmd.model", "hilmd.data", "hilmd.cli"):
        if importlib.util.find_spec(mod) is None:
            pytest.skip(f"{mod} is not written yet")
    env = {k: v for k, v in os.environ.items() if k != "HILMD_SWEEP_CLI"}
    env.update(WANDB_MODE="disabled", HILMD_HOME=str(tmp_path))
    cmd = _sweep_command(tmp_path / "results", "--only", "3", "--timeout", "300")
    res = subprocess.run(cmd, cwd=ROOT, env=env, capture_output=True, text=True, timeout=360)
    recs = list((tmp_path / "results" / "ablation-adapters").glob("*/cell.json"))
    assert len(recs) == 1
    rec = json.loads(recs[0].read_text())
    assert res.returncode == 0 and rec["status"] == "done", (rec.get("error"), res.stdout[-2000:])
    cell = recs[0].parent
    assert (cell / "config.yaml").is_file() and (cell / "run_info.json").is_file()
    assert "num_p_adapters: 3" in (cell / "config.yaml").read_text()
    assert 0 <= rec["metrics"]["miou"] <= 100 and "bleu4" in rec["metrics"]


def test_a_changed_scale_overlay_makes_new_cells(tmp_path):
    """Results of an older configs/scale/<scale>.yaml are never reused for the current one."""
    import shutil

    root = tmp_path / "repo"
    for rel in ("sweeps/ablation-adapters.yaml", "sweeps/ablation-adapters.paper.yaml", "configs/scale/tiny.yaml",
                "configs/hilmd.yaml", "configs/data/drama.yaml"):
        (root / rel).parent.mkdir(parents=True, exist_ok=True)
        if (ROOT / rel).is_file():
            shutil.copy(ROOT / rel, root / rel)
    before = [c.key for c in load_sweep(root / "sweeps/ablation-adapters.yaml", root).cells("tiny", [0])]
    with open(root / "configs/scale/tiny.yaml", "a") as f:
        f.write("\n# a change\n")
    after = [c.key for c in load_sweep(root / "sweeps/ablation-adapters.yaml", root).cells("tiny", [0])]
    assert len(before) == len(after) == 4 and set(before).isdisjoint(after)


# ----------------------------------------------------------------------------------------------
# --jobs: several cells at a time
# ----------------------------------------------------------------------------------------------
def test_job_slots_share_the_cores_or_deal_out_the_gpus():
    assert job_slots(1, cpus=8, gpus=[], base={}) == [{}]          # one job: the machine as it is
    assert job_slots(2, cpus=8, gpus=[], base={}) == [{"OMP_NUM_THREADS": "4", "MKL_NUM_THREADS": "4"}] * 2
    assert job_slots(3, cpus=2, gpus=[], base={})[2] == {"OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}
    assert job_slots(2, cpus=8, gpus=[], base={"OMP_NUM_THREADS": "3"}) == [{}, {}]   # the user's setting wins
    slots = job_slots(3, cpus=24, gpus=["0", "1"], base={})
    assert [s["CUDA_VISIBLE_DEVICES"] for s in slots] == ["0", "1", "0"]
    assert all(s["OMP_NUM_THREADS"] == "8" for s in slots)
    with pytest.raises(ValueError, match="jobs must be >= 1"):
        job_slots(0)


def _timeline(path: Path) -> list[dict]:
    return [json.loads(line) for line in path.read_text().splitlines() if line]


def _max_in_flight(events: list[dict]) -> int:
    n = best = 0
    for e in sorted(events, key=lambda e: (e["t"], e["event"] == "start")):   # an end before a start at a tie
        n += 1 if e["event"] == "start" else -1
        best = max(best, n)
    return best


def test_jobs_run_cells_two_at_a_time_with_the_same_results(fake, tmp_path):
    serial_out = tmp_path / "serial"
    serial = subprocess.run(_sweep_command(serial_out, "--cli", " ".join(fake["cli"])), cwd=ROOT, env=fake["env"],
                            capture_output=True, text=True, timeout=60)
    assert serial.returncode == 0, serial.stderr
    timeline = tmp_path / "timeline.jsonl"
    env = {k: v for k, v in fake["env"].items() if k not in ("OMP_NUM_THREADS", "MKL_NUM_THREADS")}
    # without the kernel pin (which fixes 2 threads at smoke / tiny: test_pinned_cells_...), the cores are shared
    env.update(FAKE_TIMELINE=str(timeline), FAKE_SLEEP="1.0", HILMD_KERNEL_PIN="off")
    res = subprocess.run(_sweep_command(fake["out"], "--cli", " ".join(fake["cli"]), "--jobs", "2"), cwd=ROOT,
                         env=env, capture_output=True, text=True, timeout=60)
    assert res.returncode == 0, res.stdout + res.stderr
    events = _timeline(timeline)
    assert len([e for e in events if e["event"] == "start"]) == 4
    assert _max_in_flight(events) == 2          # two at a time, never more
    threads = str(max(1, (os.cpu_count() or 1) // 2))
    assert {e["omp"] for e in events if e["event"] == "start"} == {threads}
    recs = _records(fake["out"])
    assert all(r["status"] == "done" and r["threads"] == threads for r in recs.values())
    assert "2 at a time" in res.stdout
    # the same cells, the same table as one at a time
    assert (fake["out"] / "ablation-adapters" / "table.csv").read_text() == \
        (serial_out / "ablation-adapters" / "table.csv").read_text()
    order = [c["label"] for c in json.loads((fake["out"] / "ablation-adapters" / "sweep.json").read_text())["cells"]]
    assert order == ["1", "2", "3", "4"]


def test_sigterm_ends_every_running_cell_and_leaves_them_running(fake, tmp_path):
    import signal
    import time

    timeline = tmp_path / "timeline.jsonl"
    env = {**fake["env"], "FAKE_TIMELINE": str(timeline), "FAKE_SLEEP": "30"}
    proc = subprocess.Popen(_sweep_command(fake["out"], "--cli", " ".join(fake["cli"]), "--jobs", "2"), cwd=ROOT,
                            env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.time() + 30
    while time.time() < deadline:
        if timeline.exists() and len(_timeline(timeline)) >= 2:
            break
        time.sleep(0.1)
    else:
        proc.kill()
        pytest.fail("the two cells did not start")
    proc.send_signal(signal.SIGTERM)
    rc = proc.wait(timeout=20)
    assert rc == 128 + signal.SIGTERM
    pids = [e["pid"] for e in _timeline(timeline) if e["event"] == "start"]
    assert len(pids) == 2
    for pid in pids:   # both children are gone (killed, and reaped by the runner)
        with pytest.raises(ProcessLookupError):
            os.kill(pid, 0)
    recs = _records(fake["out"])
    assert sorted(r["status"] for r in recs.values()) == ["running", "running"]   # a rerun reruns them
    assert not [e for e in _timeline(timeline) if e["event"] == "end"]


def test_pinned_cells_record_the_pin_and_keep_its_threads_whatever_the_jobs(fake, tmp_path):
    """At smoke scale every cell runs under the kernel pin (hilmd.machine): in its environment, in its
    cell.json, in the table's machine line; 2 jobs do not change its thread count."""
    from hilmd.machine import KERNEL_PIN, PINNED_CLASS

    timeline = tmp_path / "timeline.jsonl"
    env = {k: v for k, v in fake["env"].items() if k not in KERNEL_PIN and k != "HILMD_KERNEL_PIN"}
    env.update(FAKE_TIMELINE=str(timeline))
    res = subprocess.run(_sweep_command(fake["out"], "--cli", " ".join(fake["cli"]), "--jobs", "2", "--only", "1", "2"),
                         cwd=ROOT, env=env, capture_output=True, text=True, timeout=60)
    assert res.returncode == 0, res.stdout + res.stderr
    assert {e["omp"] for e in _timeline(timeline) if e["event"] == "start"} == {KERNEL_PIN["OMP_NUM_THREADS"]}
    for rec in _records(fake["out"]).values():
        assert rec["machine"]["kernel_pin"]["variables"] == KERNEL_PIN and rec["machine"]["kernel_pin"]["complete"]
        assert rec["machine"]["cpu"]["arch"] and rec["threads"] == "2"
    assert f"Machine: {PINNED_CLASS}" in (fake["out"] / "ablation-adapters" / "table.md").read_text()
    # a cell whose own process wrote run_info.json: its record of the machine replaces the runner's
    from hilmd.sweeps.runner import _run_hardware

    cell = next((fake["out"] / "ablation-adapters").glob("*/cell.json")).parent
    (cell / "run_info.json").write_text(json.dumps({"hardware": {"class": "x"}}))
    assert _run_hardware(cell) == {"class": "x"}
