"""``python -m hilmd.report``: the entry point of the results page (``hilmd.sweeps.report``)."""

from hilmd.sweeps.report import main

if __name__ == "__main__":
    raise SystemExit(main())
