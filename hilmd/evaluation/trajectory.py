"""Language trajectory QA: parse ``(x, y), (x, y), ...`` answers; ADE, FDE and per-step L2 (metres).

Definitions (T = ``num_steps`` waypoints, one every ``dt`` seconds; UniAD's open-loop planning
convention: 6 waypoints at 0.5 s over 3 s):

- per sample ``i`` and step ``t``: ``d_it = ||p_it - g_it||_2`` (BEV x, y);
- ``l2_<t>s`` = mean over samples of ``d_it`` at the step whose time is ``t`` seconds — the L2 *at*
  that step (UniAD's convention), not the average over steps up to ``t`` (ST-P3 / VAD's);
  keys ``l2_0.5s``, ``l2_1s``, ..., ``l2_3s``; ``l2_avg`` = mean of ``l2_1s``, ``l2_2s``, ``l2_3s``
  (the "Avg." column UniAD-style tables print) where those steps exist;
- ``ade`` = mean over samples of (mean over the T steps of ``d_it``); ``fde`` = mean over samples of
  ``d_iT``.

Parsing: the first T ``(x, y)`` pairs of the text are taken (brackets ``()`` or ``[]``, any spaces,
signs, decimals / exponents; text before, between and after is ignored). A generated answer with
fewer than T pairs is a PARSE FAILURE: it is excluded from ADE / FDE / L2 and counted in
``n_parse_fail`` (with ``parse_fail_rate``), so the distances are over ``n_valid`` samples; they are
``None`` when no sample parses. Extra pairs beyond T are ignored (counted in ``n_extra_waypoints``).
A reference with fewer than T pairs is an error (the data are wrong, not the model).
"""

from __future__ import annotations

import math
import re
from collections.abc import Sequence

_NUM = r"[-+−]?(?:\d+(?:\.\d*)?|\.\d+)(?:[eE][-+]?\d+)?"
_PAIR = re.compile(r"[\(\[]\s*(" + _NUM + r")\s*[,;]\s*(" + _NUM + r")\s*[\)\]]")


def parse_waypoints(text: str) -> list[tuple[float, float]]:
    """All ``(x, y)`` pairs found in ``text``, in order."""
    if not isinstance(text, str):
        return []
    return [(float(a.replace("−", "-")), float(b.replace("−", "-"))) for a, b in _PAIR.findall(text)]


def _fmt_t(t: float) -> str:
    return f"{round(t, 6):g}"


def trajectory_metrics(predictions: Sequence[str], references: Sequence[str], num_steps: int = 6,
                       dt: float = 0.5) -> dict:
    if len(predictions) != len(references):
        raise ValueError(f"{len(predictions)} predictions but {len(references)} references")
    if num_steps < 1:
        raise ValueError("num_steps must be >= 1")
    sums = [0.0] * num_steps
    ade_sum = fde_sum = 0.0
    n_valid = n_fail = n_extra = 0
    for k, (p, r) in enumerate(zip(predictions, references)):
        g = parse_waypoints(r)
        if len(g) < num_steps:
            raise ValueError(f"reference {k} has {len(g)} waypoints, fewer than num_steps={num_steps}: {r!r}"[:300])
        w = parse_waypoints(p)
        if len(w) < num_steps:
            n_fail += 1
            continue
        n_extra += len(w) > num_steps
        d = [math.hypot(w[t][0] - g[t][0], w[t][1] - g[t][1]) for t in range(num_steps)]
        if not all(math.isfinite(x) for x in d):
            n_fail += 1
            continue
        n_valid += 1
        for t in range(num_steps):
            sums[t] += d[t]
        ade_sum += sum(d) / num_steps
        fde_sum += d[-1]
    out: dict = {}
    mean = (lambda s: s / n_valid) if n_valid else (lambda s: None)
    out["ade"] = mean(ade_sum)
    out["fde"] = mean(fde_sum)
    per_step = {}
    for t in range(num_steps):
        key = f"l2_{_fmt_t((t + 1) * dt)}s"
        per_step[(t + 1) * dt] = out[key] = mean(sums[t])
    whole = [v for tt, v in per_step.items() if abs(tt - round(tt)) < 1e-9 and v is not None]
    out["l2_avg"] = sum(whole) / len(whole) if whole else None
    out["n_valid"] = n_valid
    out["n_parse_fail"] = n_fail
    out["parse_fail_rate"] = n_fail / len(predictions) if predictions else 0.0
    out["n_extra_waypoints"] = n_extra
    out["trajectory_steps"] = num_steps
    out["trajectory_dt"] = dt
    return out
