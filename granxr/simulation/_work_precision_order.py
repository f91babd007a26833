"""The observed order of convergence of :func:`~granxr.simulation.work_precision`
(:func:`observed_order`) and the Richardson estimate of the finest run's own error, with why
(not) the order is established.

Re-exported by :mod:`granxr.simulation.timestep_benchmark`, its public home.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

_ORDER_RANGE = (0.25, 8.0)  # an observed order outside this is not taken as established
_ORDER_AGREEMENT = 1.5  # orders from two triples of time steps agree within this factor
_NOISE = 2.0  # differences must exceed this many standard errors of the seed mean


def observed_order(h: Sequence[float], f: Sequence[float]) -> float:
    """The order p of ``f(h) = f0 + C h**p`` through three points ``h[0] < h[1] < h[2]``.

    NaN when the differences change sign or vanish, or no p in [1e-3, 30] fits.

    Examples
    --------
    >>> round(observed_order([1.0, 2.0, 4.0], [1 + 1.0, 1 + 4.0, 1 + 16.0]), 6)
    2.0
    >>> round(observed_order([1.0, 2.0, 3.0], [5 + 0.5, 5 + 1.0, 5 + 1.5]), 6)
    1.0
    >>> observed_order([1.0, 2.0, 4.0], [1.0, 2.0, 1.5])
    nan
    """
    h1, h2, h3 = (float(x) for x in h)
    d1, d2 = float(f[1]) - float(f[0]), float(f[2]) - float(f[1])
    if not (h1 < h2 < h3) or not (d1 * d2 > 0) or not math.isfinite(d2 / d1):
        return math.nan
    target = math.log(d2 / d1)

    def g(p: float) -> float:
        return math.log((h3**p - h2**p) / (h2**p - h1**p)) - target

    lo, hi = 1e-3, 30.0
    if g(lo) > 0 or g(hi) < 0:
        return math.nan
    for _ in range(200):  # bisection: the bracket halves every pass
        mid = 0.5 * (lo + hi)
        if g(mid) > 0:
            hi = mid
        else:
            lo = mid
        if hi - lo < 1e-12:
            break
    return 0.5 * (lo + hi)


def _order_of(dts, values, seeds_given) -> dict[str, Any]:
    """Observed order, Richardson estimate of the finest run's error, and why (not)."""
    n_dt = values.shape[0]
    usable = [i for i in range(n_dt) if np.isfinite(values[i]).any()]
    out = {"order": math.nan, "finest_error": math.nan, "extrapolated": math.nan,
           "established": 0, "note": ""}  # fmt: skip
    if len(usable) < 3 or usable[0] != 0:
        out["note"] = (f"order not established: {len(usable)} time steps with usable runs "
                       "(three are needed, the finest among them)")  # fmt: skip
        return out
    triple = usable[:3]
    common = np.isfinite(values[triple]).all(axis=0)
    if not common.any():
        out["note"] = "order not established: no seed has usable runs at the three finest dts"
        return out
    sub = values[:, common]
    h = [dts[i] for i in triple]
    mean = sub[triple].mean(axis=1)
    n = int(common.sum())
    if mean[1] == mean[0] and mean[2] == mean[1]:
        out["note"] = (
            "order not established: the observable is the same at the three finest time "
            "steps (it does not depend on dt at its precision)"
        )
        return out
    p = observed_order(h, mean)
    out["order"] = p
    if not math.isfinite(p):
        out["note"] = (
            "order not established: the differences between the three finest time steps "
            "do not shrink monotonically (noisy or chaotic observable)"
        )
        return out
    reasons = []
    if not _ORDER_RANGE[0] <= p <= _ORDER_RANGE[1]:
        reasons.append(f"the observed order {p:.3g} is outside {_ORDER_RANGE}")
    if n >= 2:
        se = sub[triple].std(axis=1, ddof=1) / math.sqrt(n)
        for a, b in ((0, 1), (1, 2)):
            noise = _NOISE * math.hypot(se[a], se[b])
            if abs(mean[b] - mean[a]) <= noise:
                reasons.append(f"the change from dt={h[a]:g} to {h[b]:g} s "
                               f"({abs(mean[b] - mean[a]):.3g}) is within {_NOISE:g} standard "
                               f"errors of the seed mean ({noise:.3g})")  # fmt: skip
    if len(usable) >= 4:
        nxt = usable[1:4]
        both = np.isfinite(values[nxt]).all(axis=0) & common
        if both.any():
            p2 = observed_order([dts[i] for i in nxt], values[nxt][:, both].mean(axis=1))
            if not (math.isfinite(p2) and 1 / _ORDER_AGREEMENT <= p2 / p <= _ORDER_AGREEMENT):
                reasons.append(f"the next three time steps give order {p2:.3g}, not {p:.3g}")
    if reasons:
        out["note"] = "order not established: " + "; ".join(reasons)
        return out
    ratio = (h[1] / h[0]) ** p
    finest = (mean[1] - mean[0]) / (ratio - 1.0)  # f(h1) - f0
    out.update(established=1, finest_error=abs(finest), extrapolated=float(mean[0] - finest))
    out["note"] = f"observed order {p:.3g} from dt = {h[0]:g}, {h[1]:g}, {h[2]:g} s" + (
        f" ({n} seeds)" if seeds_given else
        " (one seed: the scatter between seeds, DEM being chaotic, is not measured)"
    )  # fmt: skip
    return out
