"""Kendall's tau-b and mean ± std, written out (scipy is not a dependency of this project)."""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Sequence


def kendall_tau_b(x: Sequence[float], y: Sequence[float]) -> float | None:
    """Kendall's tau-b of two paired samples; ``None`` where it is undefined.

    tau_b = (n_c - n_d) / sqrt((n_0 - n_1) (n_0 - n_2)), with n_0 = n(n-1)/2 pairs, n_c / n_d the
    concordant / discordant pairs, n_1 = sum t(t-1)/2 over groups of ties in x, n_2 the same in y.
    A pair tied in x or y is neither concordant nor discordant. Undefined (None) for fewer than two
    pairs or when either side is constant.
    """
    if len(x) != len(y):
        raise ValueError(f"kendall_tau_b: {len(x)} != {len(y)} values")
    n = len(x)
    if n < 2:
        return None
    concordant = discordant = 0
    for i in range(n):
        for j in range(i + 1, n):
            s = _sign(x[i] - x[j]) * _sign(y[i] - y[j])
            if s > 0:
                concordant += 1
            elif s < 0:
                discordant += 1
    n0 = n * (n - 1) / 2
    n1 = sum(t * (t - 1) / 2 for t in Counter(x).values())
    n2 = sum(t * (t - 1) / 2 for t in Counter(y).values())
    denom = math.sqrt((n0 - n1) * (n0 - n2))
    if denom == 0:
        return None
    return (concordant - discordant) / denom


def _sign(v: float) -> int:
    return (v > 0) - (v < 0)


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
