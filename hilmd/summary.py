"""The model summary printed when ``fit`` starts: honest about what trains.

Lightning's own summary has a FLOPs column that is zero for every module (it counts FLOPs only
through ``example_input_array``, which a video + HR-frame + text batch does not fit) and a "Total
Flops: 0" line. :class:`PartsSummary` prints Lightning's module table without that column, then one
row per part of the model (``parameter_counts()``: ST-Adapters, P-Adapters, HRS encoder, the LLM,
LoRA, ...) with its trainable and frozen parameters and the mode of the modules that hold them
(``train``, ``eval`` or ``mixed``: the train() / eval() state that dropout and BatchNorm follow, not
whether the weights train -- LoRA's matrices train inside the frozen LLM, in eval mode). FLOPs per
part come from ``python -m hilmd.profile`` (``hilmd.flops``), which runs a real batch.
"""

from __future__ import annotations

from lightning.pytorch.callbacks import ModelSummary
from lightning.pytorch.utilities.model_summary import summarize
from lightning.pytorch.utilities.model_summary.model_summary import get_human_readable_count
from lightning.pytorch.utilities.rank_zero import rank_zero_info


def _table(cols: list[tuple[str, list[str]]]) -> str:
    widths = [max([len(h)] + [len(v) for v in vals]) for h, vals in cols]
    rows = [" | ".join(h.ljust(w) for (h, _), w in zip(cols, widths))]
    rows.append("-" * len(rows[0]))
    for i in range(len(cols[0][1]) if cols else 0):
        rows.append(" | ".join(vals[i].ljust(w) for (_, vals), w in zip(cols, widths)))
    return "\n".join(rows)


def part_modes(pl_module) -> dict[str, str]:
    """``train`` | ``eval`` | ``mixed`` per part: the modes of the modules that own the part's parameters."""
    part_of = getattr(pl_module, "_part", None)
    if part_of is None:
        return {}
    modules = dict(pl_module.named_modules())
    seen: dict[str, set[bool]] = {}
    for name, _ in pl_module.named_parameters():
        owner = modules.get(name.rpartition(".")[0], pl_module)
        seen.setdefault(part_of(name), set()).add(owner.training)
    return {p: "mixed" if len(m) > 1 else ("train" if m.pop() else "eval") for p, m in seen.items()}


def parts_table(pl_module) -> str:
    counts = {k: v for k, v in pl_module.parameter_counts().items() if k != "all"}
    modes = part_modes(pl_module)
    names = list(counts)
    cols = [("Part", names),
            ("Trainable", [get_human_readable_count(counts[n]["trainable"]) for n in names]),
            ("Frozen", [get_human_readable_count(counts[n]["total"] - counts[n]["trainable"]) for n in names]),
            ("Mode", [modes.get(n, "?") for n in names])]
    return _table(cols)


def summary_text(pl_module, max_depth: int = 1) -> str:
    s = summarize(pl_module, max_depth=max_depth)
    cols = [(h, [str(v) for v in vals]) for h, vals in s._get_summary_data() if h != "FLOPs"]
    modes = s.total_training_modes
    lines = [_table(cols),
             f"{get_human_readable_count(s.trainable_parameters):<10} Trainable params",
             f"{get_human_readable_count(s.total_parameters - s.trainable_parameters):<10} Non-trainable params",
             f"{get_human_readable_count(s.total_parameters):<10} Total params",
             f"{s.model_size:<10,.3f} Total estimated model params size (MB)",
             f"{modes['train']:<10} Modules in train mode",
             f"{modes['eval']:<10} Modules in eval mode"]
    if hasattr(pl_module, "parameter_counts"):
        lines += ["", parts_table(pl_module)]
    return "\n".join(lines)


class PartsSummary(ModelSummary):
    """Lightning's ``ModelSummary`` without its FLOPs column, with the model's parts (module docstring)."""

    text: str | None = None   # the last summary printed

    def on_fit_start(self, trainer, pl_module) -> None:
        if self._max_depth and trainer.is_global_zero:
            self.text = summary_text(pl_module, self._max_depth)
            rank_zero_info("\n" + self.text)
