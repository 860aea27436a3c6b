"""``python -m hilmd.tune``: the entry point of the Optuna search (``hilmd.sweeps.tune``)."""

from hilmd.sweeps.tune import main

if __name__ == "__main__":
    import sys

    from hilmd.machine import reexec_pinned, scale_option

    args = sys.argv[1:]   # trials run in this process: at --scale smoke|tiny (tiny the default) under the pin
    reexec_pinned(scale_option(args), "hilmd.tune")
    raise SystemExit(main())
