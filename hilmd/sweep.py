"""``python -m hilmd.sweep run|table|check|list``: the entry point of the sweeps (``hilmd.sweeps.cli``)."""

from hilmd.sweeps.cli import main

if __name__ == "__main__":
    import sys

    from hilmd.machine import reexec_pinned, scale_option

    args = sys.argv[1:]   # `run --scale smoke|tiny` (tiny is the default): stage 0 and the cells under the pin
    if args[:1] == ["run"]:
        reexec_pinned(scale_option(args), "hilmd.sweep")
    raise SystemExit(main())
