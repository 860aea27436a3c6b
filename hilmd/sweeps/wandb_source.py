"""Results from a W&B sweep's runs (``wandb sweep`` + ``wandb agent``), for the same table.

A run belongs to a paper row when its config holds the row's grid values (the agent stores the
sweep's parameters, flat dotted keys, in the run's config); its metrics are the run summary's
``test/<key>`` values. Only finished runs count.
"""

from __future__ import annotations

from typing import Any

from hilmd.sweeps.spec import Sweep, auto_label


def _lookup(config: dict, key: str) -> Any:
    if key in config:
        v = config[key]
        return v.get("value", v) if isinstance(v, dict) and set(v) <= {"value", "desc"} else v
    node: Any = config
    for part in key.split("."):
        if isinstance(node, dict) and part in node:
            node = node[part]
        else:
            return None
    return node


def collect_wandb(
    sweep: Sweep, sweep_path: str, api: Any = None, prefix: str = "test/"
) -> dict[str, list[dict]]:
    """Metrics by row label from the runs of W&B sweep ``ENTITY/PROJECT/SWEEP_ID``."""
    if api is None:
        import wandb

        api = wandb.Api()
    found: dict[str, list[dict]] = {}
    names = list(sweep.config["parameters"])
    for run in api.sweep(sweep_path).runs:
        if getattr(run, "state", "finished") != "finished":
            continue
        config = dict(run.config or {})
        params = {k: _lookup(config, k) for k in names}
        row = sweep.row_for(params)
        label = row.label if row else auto_label(params)
        summary = dict(run.summary or {})
        metrics = {
            k[len(prefix) :]: v for k, v in summary.items() if isinstance(k, str) and k.startswith(prefix)
        }
        if not metrics:
            continue
        metrics["_seed"] = _lookup(config, "seed_everything")
        metrics["_run"] = getattr(run, "name", None)
        found.setdefault(label, []).append(metrics)
    return found
