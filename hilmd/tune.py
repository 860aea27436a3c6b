"""``python -m hilmd.tune``: the entry point of the Optuna search (``hilmd.sweeps.tune``)."""

from hilmd.sweeps.tune import main

if __name__ == "__main__":
    raise SystemExit(main())
