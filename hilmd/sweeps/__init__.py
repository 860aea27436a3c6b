"""Sweeps: every table and figure of the paper's Section 4 as a W&B sweep file.

A table is two files in ``sweeps/``:

``<name>.yaml``
    a plain W&B sweep config (``method: grid``; ``parameters`` as flat dotted LightningCLI keys;
    ``command: [${env}, python, -m, hilmd.cli, fit, --config, ..., ${args}]``). It holds only keys
    of W&B's sweep schema (whose top level forbids extra keys), so ``wandb sweep`` takes it as is.
    A table whose rows are not a cartesian product has one grid parameter ``config`` whose values
    are YAML files (a baseline ``configs/base/*.yaml`` or a row file ``sweeps/rows/<name>/*.yaml``)
    that LightningCLI composes after the base config: ``--config=<row file>``.
``<name>.paper.yaml``
    the paper's table: its ``kind`` (``paper-table``, ``paper-figure`` or ``table``, one of the
    project's own: ``hilmd.sweeps.spec.KINDS``; make, the tests and the report find the tables by
    it), caption, columns, and one entry per printed row with its label, the grid values that make
    the row (``cell``) and the paper's numbers, transcribed as printed. Rows of systems the project
    does not build have ``run: false``.

:mod:`hilmd.sweeps.spec` reads both, :mod:`hilmd.sweeps.runner` runs the cells,
:mod:`hilmd.sweeps.render` writes the table beside the paper's, :mod:`hilmd.sweeps.stats` holds
Kendall's tau-b.
"""
