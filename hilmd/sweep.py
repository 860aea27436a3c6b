"""``python -m hilmd.sweep run|table|check|list``: the entry point of the sweeps (``hilmd.sweeps.cli``)."""

from hilmd.sweeps.cli import main

if __name__ == "__main__":
    raise SystemExit(main())
