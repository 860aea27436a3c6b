"""``python -m hilmd.evaluate``: the entry point of the metrics of a predictions file
(``hilmd.evaluation.cli``)."""

from hilmd.evaluation.cli import main

if __name__ == "__main__":
    raise SystemExit(main())
