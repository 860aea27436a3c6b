"""Kendall's tau-b (scipy's) and mean ± std for the sweep tables."""

from __future__ import annotations

import math
from collections.abc import Sequence

# Two values closer than this (relative to the column's scale) are the same number: metrics that
# are 0.0 up to 1e-14 of float noise must read as a constant column, not as an ordering.
REL_TOL = 1e-9


def _snap(values: Sequence[float]) -> list[float]:
    """Values rounded onto a grid of ``REL_TOL`` times their largest magnitude (float noise removed)."""
    vals = [float(v) for v in values]
    scale = max((abs(v) for v in vals), default=0.0) or 1.0
    step = REL_TOL * scale
    return [round(v / step) * step for v in vals]


def is_constant(values: Sequence[float]) -> bool:
    """All values equal up to float noise (``REL_TOL`` of the largest magnitude; 0 against 1e-14 is
    constant)."""
    vals = [float(v) for v in values]
    if not vals:
        return True
    spread = max(vals) - min(vals)
    return spread <= REL_TOL * max(1.0, max(abs(v) for v in vals))


def kendall_tau_b(x: Sequence[float], y: Sequence[float]) -> float | None:
    """Kendall's tau-b of two paired samples (``scipy.stats.kendalltau``, variant b); ``None`` where
    it is undefined: fewer than two pairs, or a side constant up to float noise."""
    if len(x) != len(y):
        raise ValueError(f"kendall_tau_b: {len(x)} != {len(y)} values")
    if len(x) < 2 or is_constant(x) or is_constant(y):
        return None
    from scipy.stats import kendalltau

    tau = kendalltau(_snap(x), _snap(y), variant="b").statistic
    return None if tau is None or math.isnan(tau) else float(tau)


def mean_std(values: Sequence[float]) -> tuple[float | None, float | None]:
    """Mean and sample standard deviation (n - 1); std is None for a single value."""
    vals = [float(v) for v in values if v is not None and not math.isnan(float(v))]
    if not vals:
        return None, None
    m = sum(vals) / len(vals)
    if len(vals) < 2:
        return m, None
    var = sum((v - m) ** 2 for v in vals) / (len(vals) - 1)
    return m, math.sqrt(var)
