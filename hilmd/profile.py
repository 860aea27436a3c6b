"""``python -m hilmd.profile``: the entry point of the profile at the paper's sizes
(``hilmd.profiling.resolution``)."""

from hilmd.profiling.resolution import main

if __name__ == "__main__":
    raise SystemExit(main())
