"""``python -m hilmd.profile``: the entry point of the profile at the paper's sizes
(``hilmd.profiling.cli``)."""

from hilmd.profiling.cli import main

if __name__ == "__main__":
    raise SystemExit(main())
