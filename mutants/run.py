"""Planted faults: apply each mutant of ``mutants/mutants.yaml`` in a scratch copy and run the tests.

    python mutants/run.py [--targeted] [--only ID ...] [--write docs/mutants.md] [--list]

Each mutant names a file, an exact snippet of it (which must occur exactly once), its replacement
and the test files that should kill it. The tracked (and untracked, not ignored) files of the
checkout are copied once into a temporary folder; there, one mutant at a time, the snippet is
replaced, pytest runs with ``-x`` (the mutant's own test files first, then -- without
``--targeted`` -- the rest of the suite), and the file is restored. The checkout itself is never
written to.

First the same tests run on the unmutated copy (the baseline): if they fail, nothing is reported
(every mutant would look killed). A mutant is *killed* when a test fails, *survived* when every test passes, and an *ERROR* when its
snippet is not found exactly once (the code moved: re-point the mutant) or pytest could not run
(exit status 2-5: a collection error, no tests, a usage error). An error is never counted as killed.
The exit status is 0 only when every mutant was killed.

``--targeted`` runs only each mutant's own test files: fast, and what ``docs/mutants.md`` records;
the full mode (the default) is the stronger check for a change that should be caught elsewhere too.
"""

from __future__ import annotations

import argparse
import datetime as dt
import os
import shutil
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import yaml

ROOT = Path(__file__).resolve().parents[1]
DEFAULT_LIST = ROOT / "mutants" / "mutants.yaml"


@dataclass
class Mutant:
    id: str
    file: str
    original: str
    replacement: str
    tests: list[str]
    why: str = ""


@dataclass
class Result:
    mutant: Mutant
    status: str  # killed | survived | ERROR
    seconds: float
    detail: str


def load_mutants(path: Path) -> list[Mutant]:
    raw = yaml.safe_load(path.read_text())
    if not isinstance(raw, list):
        raise SystemExit(f"{path}: expected a list of mutants, got {type(raw).__name__}")
    out, seen = [], set()
    for i, m in enumerate(raw):
        missing = [k for k in ("id", "file", "original", "replacement", "tests") if k not in m]
        if missing:
            raise SystemExit(f"{path}: mutant #{i} ({m.get('id', '?')}) lacks {missing}")
        if m["id"] in seen:
            raise SystemExit(f"{path}: duplicate mutant id {m['id']!r}")
        if m["original"] == m["replacement"]:
            raise SystemExit(f"{path}: mutant {m['id']!r} replaces its snippet by itself")
        if not m["tests"]:
            raise SystemExit(f"{path}: mutant {m['id']!r} names no test file")
        seen.add(m["id"])
        out.append(Mutant(m["id"], m["file"], m["original"], m["replacement"], list(m["tests"]), m.get("why", "")))
    return out


def copy_checkout(dst: Path) -> None:
    """The tracked and untracked-but-not-ignored files of the checkout (no data/, results/, .venv)."""
    files = subprocess.run(
        ["git", "ls-files", "-z", "--cached", "--others", "--exclude-standard"],
        cwd=ROOT, check=True, capture_output=True,
    ).stdout.decode().split("\0")
    for rel in filter(None, files):
        src = ROOT / rel
        if src.is_symlink() or not src.is_file():  # .venv is a symlink in some checkouts; deleted files
            continue
        target = dst / rel
        target.parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(src, target)


def _pytest(copy: Path, args: list[str], timeout: float) -> tuple[int, str]:
    env = {**os.environ, "PYTHONPATH": str(copy), "PYTHONDONTWRITEBYTECODE": "1"}
    cmd = [sys.executable, "-m", "pytest", "-x", "-q", "-p", "no:cacheprovider", "--no-header", *args]
    try:
        proc = subprocess.run(cmd, cwd=copy, env=env, capture_output=True, text=True, timeout=timeout)
    except subprocess.TimeoutExpired:
        return -1, f"timeout after {timeout:.0f} s"
    return proc.returncode, proc.stdout + proc.stderr


def _first_failure(output: str) -> str:
    for line in output.splitlines():
        if line.startswith(("FAILED ", "ERROR ")):
            return line.split(" - ")[0]
    return output.strip().splitlines()[-1] if output.strip() else ""


def run_one(m: Mutant, copy: Path, targeted: bool, timeout: float) -> Result:
    t0 = time.perf_counter()
    path = copy / m.file
    if not path.is_file():
        return Result(m, "ERROR", 0.0, f"{m.file} does not exist")
    text = path.read_text()
    count = text.count(m.original)
    if count != 1:
        return Result(m, "ERROR", 0.0, f"patch does not apply: the snippet occurs {count} times in {m.file}")
    missing = [t for t in m.tests if not (copy / t.split("::")[0]).exists()]
    if missing:
        return Result(m, "ERROR", 0.0, f"test files missing: {missing}")
    path.write_text(text.replace(m.original, m.replacement))
    try:
        runs = [m.tests]
        if not targeted:
            own = {t.split("::")[0] for t in m.tests}
            runs.append(["tests", *[f"--ignore={t}" for t in sorted(own)]])
        for args in runs:
            rc, out = _pytest(copy, args, timeout)
            if rc == 1:
                return Result(m, "killed", time.perf_counter() - t0, _first_failure(out))
            if rc != 0:
                return Result(m, "ERROR", time.perf_counter() - t0,
                              f"pytest exit {rc}: {_first_failure(out)}")
        return Result(m, "survived", time.perf_counter() - t0, "every test passed")
    finally:
        path.write_text(text)


def _commit() -> str:
    def git(*a):
        return subprocess.run(["git", *a], cwd=ROOT, capture_output=True, text=True).stdout.strip()

    sha = git("rev-parse", "--short=12", "HEAD") or "unknown"
    return sha + (" (with uncommitted changes)" if git("status", "--porcelain", "--untracked-files=no") else "")


def to_markdown(results: list[Result], targeted: bool, total: float) -> str:
    when = dt.datetime.now(dt.timezone.utc).strftime("%Y-%m-%d %H:%M UTC")
    mode = "targeted (each mutant's own test files)" if targeted else "full suite, own test files first"
    killed = sum(r.status == "killed" for r in results)
    lines = [
        "# Planted faults (`make mutants`)",
        "",
        "Each fault of `mutants/mutants.yaml` is applied alone in a scratch copy of the repository and the",
        "tests run with `-x` (`mutants/run.py` says how). Every one must be killed; a fault whose snippet",
        "no longer occurs exactly once is an ERROR to re-point, never a pass.",
        "",
        f"Last run: {when}, commit {_commit()}, mode: {mode}.",
        f"Result: {killed} of {len(results)} killed, {total:.0f} s in all.",
        "",
        "| mutant | fault | result | time (s) | killed by |",
        "|---|---|---|---:|---|",
    ]
    for r in results:
        detail = r.detail.replace("|", "\\|")
        lines.append(f"| `{r.mutant.id}` | {r.mutant.why} | {r.status} | {r.seconds:.1f} | {detail} |")
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--mutants", type=Path, default=DEFAULT_LIST)
    p.add_argument("--targeted", "--quick", action="store_true", help="only each mutant's own test files")
    p.add_argument("--only", nargs="+", metavar="ID", help="run these mutants only")
    p.add_argument("--timeout", type=float, default=900, help="seconds per pytest call")
    p.add_argument("--write", type=Path, help="write the result table (markdown) here")
    p.add_argument("--list", action="store_true", help="list the mutants and exit")
    p.add_argument("--no-baseline", action="store_true",
                   help="skip the unmutated run of the same tests (a failing baseline would make every mutant 'killed')")
    a = p.parse_args(argv)
    mutants = load_mutants(a.mutants)
    if a.list:
        for m in mutants:
            print(f"{m.id:28s} {m.file:36s} {' '.join(m.tests)}")
        return 0
    if a.only:
        unknown = set(a.only) - {m.id for m in mutants}
        if unknown:
            raise SystemExit(f"unknown mutant ids: {sorted(unknown)}")
        mutants = [m for m in mutants if m.id in a.only]
    results = []
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="hilmd-mutants-") as tmp:
        copy = Path(tmp) / "repo"
        copy_checkout(copy)
        if not a.no_baseline:
            files = sorted({t for m in mutants for t in m.tests}) if a.targeted else ["tests"]
            b0 = time.perf_counter()
            rc, out = _pytest(copy, files, a.timeout * max(1, len(files)))
            if rc != 0:
                print(f"ERROR baseline: the unmutated tests fail (pytest exit {rc}): {_first_failure(out)}")
                print(out[-3000:])
                return 2
            print(f"baseline: {' '.join(files)} pass unmutated ({time.perf_counter() - b0:.0f} s)", flush=True)
        for m in mutants:
            r = run_one(m, copy, a.targeted, a.timeout)
            mark = {"killed": "killed  ", "survived": "SURVIVED", "ERROR": "ERROR   "}[r.status]
            print(f"{mark} {m.id:28s} {r.seconds:7.1f} s  {r.detail}", flush=True)
            results.append(r)
    total = time.perf_counter() - t0
    bad = [r for r in results if r.status != "killed"]
    print(f"\n{len(results) - len(bad)} of {len(results)} killed in {total:.0f} s"
          + (f"; NOT killed: {', '.join(r.mutant.id + ' (' + r.status + ')' for r in bad)}" if bad else ""))
    if a.write:
        a.write.write_text(to_markdown(results, a.targeted, total))
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
