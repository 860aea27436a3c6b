"""Kendall's tau-b (scipy's), mean ± std and the rows' pairs against the seed spread, for the sweep tables."""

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


def pairs_against_spread(paper: Sequence[float], ours: Sequence[float], spreads: Sequence[float]) -> dict:
    """How the rows' pairs that Kendall's tau orders stand against the seed spread.

    ``spreads[i]`` is row i's seed spread (its std over seeds, or one reference std for every row).
    A pair of rows (not tied in the paper's values) is *apart* when our two values differ by more
    than the larger of the two rows' spreads (the rule of the findings: a gap larger than the
    spread), else *inside* the spread. Apart pairs are concordant or discordant with the paper. The
    sign of tau is settled by the spread when it holds whichever way the inside pairs fall:
    ``concordant - discordant > inside`` (agrees) or ``discordant - concordant > inside``
    (disagrees); otherwise the ordering is within the seed spread."""
    if not (len(paper) == len(ours) == len(spreads)):
        raise ValueError(f"pairs_against_spread: {len(paper)}, {len(ours)}, {len(spreads)} values")
    p, o = _snap(paper), _snap(ours)
    concordant = discordant = inside = 0
    for i in range(len(p)):
        for j in range(i + 1, len(p)):
            dp = (p[i] > p[j]) - (p[i] < p[j])
            if dp == 0:
                continue
            gap = o[i] - o[j]
            if abs(gap) > max(float(spreads[i]), float(spreads[j])):
                if ((gap > 0) - (gap < 0)) == dp:
                    concordant += 1
                else:
                    discordant += 1
            else:
                inside += 1
    settled = ("agrees" if concordant - discordant > inside
               else "disagrees" if discordant - concordant > inside else None)
    return {"pairs": concordant + discordant + inside, "apart": concordant + discordant,
            "concordant": concordant, "discordant": discordant, "inside": inside, "settled": settled}
