"""``python -m hilmd.sweeps.guard PARENT_PID -- COMMAND ...``: run a sweep cell so that it dies with its runner.

The runner starts every cell through this guard. On Linux it asks the kernel for SIGKILL when the
parent dies (``prctl(PR_SET_PDEATHSIG)``, kept across ``exec``) and then becomes the command
(``execvp``: same pid, so the runner's ``wait4`` and signals reach the cell itself). Elsewhere it runs
the command as a child and watches ``os.getppid()``, ending the command's process group when the
runner is gone. Either way a runner killed with SIGKILL leaves no cell behind that goes on writing
into a directory that the next run reuses.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

PR_SET_PDEATHSIG = 1


def set_parent_death_signal(sig: int = signal.SIGKILL) -> bool:
    """``prctl(PR_SET_PDEATHSIG, sig)`` through libc; False where it is not available."""
    if not sys.platform.startswith("linux"):
        return False
    try:
        import ctypes

        libc = ctypes.CDLL(None, use_errno=True)
        return libc.prctl(PR_SET_PDEATHSIG, int(sig), 0, 0, 0) == 0
    except (OSError, AttributeError):
        return False


def _watch(parent: int, command: list[str], poll_s: float = 0.5) -> int:
    proc = subprocess.Popen(command)
    while proc.poll() is None:
        if os.getppid() != parent:
            try:
                os.killpg(os.getpgid(proc.pid), signal.SIGKILL)
            except OSError:
                proc.kill()
            proc.wait()
            return 137
        time.sleep(poll_s)
    return proc.returncode


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if len(argv) < 3 or argv[1] != "--":
        sys.stderr.write("usage: python -m hilmd.sweeps.guard PARENT_PID -- COMMAND ...\n")
        return 2
    parent, command = int(argv[0]), argv[2:]
    if set_parent_death_signal():
        if os.getppid() != parent:   # the runner died before the request was in place
            return 137
        os.execvp(command[0], command)
    return _watch(parent, command)


if __name__ == "__main__":
    sys.exit(main())
