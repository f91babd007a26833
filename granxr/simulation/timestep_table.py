"""Steps per contact for a restitution accuracy: the measured table and its interpolation.

The table is measured by ``benchmarks/build_steps_table.py``; :func:`steps_for_accuracy` reads
it, and :mod:`granxr.simulation.timestep` turns steps into a time step.

Examples
--------
>>> round(steps_for_accuracy(1e-2, model="hooke", restitution=0.9))
12
"""

from __future__ import annotations

import math

import numpy as np

from granxr.errors import ContactModelError

__all__ = ["steps_for_accuracy"]

# Steps per contact N (per *reported* contact time: the elastic Hertz time for Hertz, LIGGGHTS'
# spring-dashpot time for Hooke) that keep the restitution error over the contact-onset phase
# (granxr.simulation.contact.phases: RMS or worst phase) at or below each of _ACCURACIES, for
# each input restitution of _STEPS_RESTITUTIONS (rows), at every larger N measured. Made by
# benchmarks/build_steps_table.py (its docstring says how: collide over the 248-node phase
# quadrature on a ladder of N, uniform with spacing 0.02 below 30 steps, where the error is a
# sawtooth in N with teeth about one step apart, then geometric with ratio 1.06; errors
# against the exact restitution; limitForce off). "euler" gives the same collision outcome
# as the LIGGGHTS scheme.
_STEPS_RESTITUTIONS = (0.06, 0.1, 0.2, 0.3, 0.5, 0.7, 0.9, 0.97, 1.0)
_ACCURACIES = (1e-2, 10**-2.5, 1e-3, 10**-3.5, 1e-4)
_STEPS_TABLE: dict[tuple[str, str, str], tuple[tuple[float, ...], ...]] = {
    ("hooke", "liggghts", "rms"): (
        (46.4, 140.4, 450.3, 1530.6, 4630.9),
        (46.4, 140.4, 477.3, 1530.6, 4630.9),
        (43.8, 132.5, 477.3, 1444.0, 4121.5),
        (41.3, 132.5, 400.7, 1362.2, 4121.5),
        (34.7, 111.2, 299.5, 1212.4, 3264.6),
        (24.9, 74.0, 237.2, 806.3, 1932.3),
        (10.8, 29.7, 83.1, 299.5, 906.0),
        (8.7, 15.7, 34.7, 83.1, 299.5),
        (7.8, 14.7, 26.6, 43.8, 74.0),
    ),
    ("hooke", "liggghts", "worst"): (
        (62.1, 167.2, 677.0, 2048.3, 6197.2),
        (74.0, 237.2, 806.3, 1932.3, 8293.2),
        (78.4, 237.2, 906.0, 1932.3, 9318.2),
        (74.0, 237.2, 906.0, 1932.3, 8293.2),
        (62.1, 167.2, 638.7, 2439.5, 6197.2),
        (43.8, 177.3, 505.9, 1444.0, 4368.8),
        (19.2, 55.3, 177.3, 505.9, 1530.6),
        (12.7, 25.5, 58.6, 177.3, 536.3),
        (10.7, 19.6, 29.8, 62.1, 74.0),
    ),
    ("hooke", "predicted", "rms"): (
        (16.3, 49.2, 148.9, 450.3, 1719.8),
        (22.5, 62.1, 187.9, 677.0, 2048.3),
        (29.7, 99.0, 317.4, 906.0, 3079.8),
        (29.8, 99.0, 356.7, 1018.0, 3668.1),
        (29.8, 99.0, 356.7, 1018.0, 3460.5),
        (25.5, 62.1, 187.9, 760.7, 2585.9),
        (11.7, 29.7, 83.1, 299.5, 906.0),
        (8.7, 15.7, 29.8, 83.1, 299.5),
        (7.8, 14.7, 26.6, 43.8, 74.0),
    ),
    ("hooke", "predicted", "worst"): (
        (32.8, 105.0, 251.5, 960.3, 2905.5),
        (41.3, 132.5, 400.7, 1362.2, 4121.5),
        (55.3, 157.8, 536.3, 1932.3, 4908.7),
        (65.9, 223.8, 717.6, 1932.3, 6963.1),
        (65.9, 177.3, 568.4, 1932.3, 5515.5),
        (41.3, 132.5, 400.7, 1530.6, 4121.5),
        (20.3, 55.3, 157.8, 536.3, 1530.6),
        (12.7, 26.4, 58.6, 157.8, 536.3),
        (10.7, 19.6, 29.8, 62.1, 74.0),
    ),
    ("hooke", "rk4", "rms"): (
        (7.8, 28.4, 83.1, 266.5, 906.0),
        (11.8, 39.0, 117.9, 424.8, 1285.1),
        (17.8, 58.6, 177.3, 568.4, 1823.0),
        (19.8, 58.6, 187.9, 568.4, 2048.3),
        (18.8, 58.6, 187.9, 568.4, 1823.0),
        (13.8, 43.8, 117.9, 450.3, 1285.1),
        (6.4, 17.3, 52.2, 167.2, 505.9),
        (4.9, 9.8, 20.7, 52.2, 167.2),
        (4.9, 8.8, 15.8, 28.4, 49.2),
    ),
    ("hooke", "rk4", "worst"): (
        (22.0, 55.3, 157.8, 536.3, 1932.3),
        (30.0, 78.4, 223.8, 717.6, 2905.5),
        (41.3, 111.2, 400.7, 1143.8, 3888.2),
        (41.3, 132.5, 400.7, 1362.2, 3888.2),
        (41.3, 132.5, 400.7, 1143.8, 3888.2),
        (30.9, 105.0, 251.5, 960.3, 2905.5),
        (12.2, 32.8, 111.2, 400.7, 1143.8),
        (7.9, 16.9, 41.3, 111.2, 400.7),
        (7.4, 12.8, 23.4, 43.8, 74.0),
    ),
    ("hertz", "liggghts", "rms"): (
        (22.0, 69.8, 223.8, 717.6, 2301.4),
        (24.3, 78.4, 237.2, 760.7, 2439.5),
        (23.3, 69.8, 237.2, 717.6, 2301.4),
        (20.3, 62.1, 187.9, 602.5, 1823.0),
        (14.8, 41.3, 125.0, 378.1, 1079.0),
        (10.6, 28.7, 74.0, 199.2, 568.4),
        (6.0, 12.8, 29.7, 78.4, 167.2),
        (5.1, 8.9, 15.8, 34.7, 83.1),
        (5.1, 8.1, 13.9, 21.9, 34.7),
    ),
    ("hertz", "liggghts", "worst"): (
        (25.3, 78.4, 251.5, 760.7, 2301.4),
        (29.5, 88.1, 282.5, 806.3, 2439.5),
        (30.9, 88.1, 266.5, 854.7, 2439.5),
        (30.9, 83.1, 223.8, 717.6, 2048.3),
        (23.6, 58.6, 187.9, 505.9, 1530.6),
        (18.5, 41.3, 93.4, 282.5, 806.3),
        (10.1, 24.9, 49.2, 105.0, 282.5),
        (7.0, 12.0, 26.0, 46.4, 140.4),
        (6.1, 10.0, 15.9, 24.9, 39.0),
    ),
    ("hertz", "predicted", "rms"): (
        (7.9, 15.2, 30.9, 69.8, 187.9),
        (10.0, 20.0, 43.8, 111.2, 282.5),
        (13.5, 28.2, 65.9, 157.8, 336.5),
        (15.5, 30.9, 83.1, 187.9, 450.3),
        (15.4, 34.7, 83.1, 211.1, 505.9),
        (13.3, 28.6, 69.8, 125.0, 424.8),
        (7.8, 15.7, 29.7, 78.4, 167.2),
        (5.1, 9.0, 16.9, 36.8, 83.1),
        (5.1, 8.1, 13.9, 21.9, 34.7),
    ),
    ("hertz", "predicted", "worst"): (
        (9.8, 20.6, 58.6, 148.9, 317.4),
        (13.2, 29.9, 58.6, 157.8, 568.4),
        (18.7, 36.8, 111.2, 317.4, 760.7),
        (21.2, 58.6, 125.0, 356.7, 806.3),
        (21.5, 55.3, 125.0, 378.1, 1018.0),
        (17.9, 43.8, 93.4, 317.4, 638.7),
        (10.4, 21.3, 49.2, 148.9, 336.5),
        (7.0, 12.7, 22.7, 49.2, 105.0),
        (6.1, 10.0, 15.9, 24.9, 39.0),
    ),
    ("hertz", "rk4", "rms"): (
        (3.1, 7.1, 17.2, 43.8, 105.0),
        (3.5, 9.4, 24.4, 58.6, 157.8),
        (5.4, 14.6, 36.8, 88.1, 199.2),
        (6.7, 17.5, 43.8, 117.9, 282.5),
        (7.3, 19.1, 49.2, 125.0, 299.5),
        (5.7, 15.3, 30.9, 93.4, 223.8),
        (4.1, 7.8, 18.7, 43.8, 99.0),
        (4.1, 6.0, 9.9, 19.9, 43.8),
        (4.2, 6.0, 9.0, 14.0, 22.9),
    ),
    ("hertz", "rk4", "worst"): (
        (6.6, 17.2, 36.8, 93.4, 266.5),
        (9.4, 24.0, 49.2, 148.9, 400.7),
        (14.0, 32.8, 62.1, 211.1, 400.7),
        (16.8, 32.8, 65.9, 211.1, 477.3),
        (17.5, 36.8, 88.1, 187.9, 505.9),
        (13.5, 29.8, 52.2, 140.4, 424.8),
        (6.0, 16.9, 29.7, 65.9, 199.2),
        (5.0, 7.9, 17.0, 39.0, 74.0),
        (5.0, 7.0, 11.0, 17.9, 27.9),
    ),
}
_INTEGRATOR_ALIASES = {
    "liggghts": "liggghts",
    "verlet": "liggghts",
    "euler": "liggghts",
    "predicted": "predicted",
    "rk4": "rk4",
}
# the error is not monotone in N between the measured ladder points (a few %): 10 % more steps
_MARGIN = 1.1
_MIN_STEPS = 5.0  # below 5 steps per contact energy gain (e > 1) is common whatever the accuracy


def steps_for_accuracy(
    accuracy: float,
    *,
    model: str = "hertz",
    integrator: str = "liggghts",
    restitution: float = 0.5,
    error: str = "rms",
) -> float:
    """Steps per contact needed for a restitution error of ``accuracy`` at ``restitution``.

    From the measured table (``_STEPS_TABLE``, built over the contact-onset phase by
    ``benchmarks/build_steps_table.py``): interpolated log-log in the accuracy between the
    measured 1e-2 ... 1e-4 (beyond them extrapolated with the end slope), and in the
    restitution the larger of the two neighbouring measured rows (0.06, 0.1, 0.2, 0.3, 0.5,
    0.7, 0.9, 0.97, 1; below 0.06 the 0.06 row), since the steps needed do not vary
    monotonically with e (most near e = 0.1-0.3 for LIGGGHTS' scheme); then 10 % more, as
    the error is not monotone in N between the measured points. N counts steps per
    elastic Hertz contact time (Hertz) or per LIGGGHTS spring-dashpot contact time (Hooke),
    the contact times :func:`recommend_timestep` reports.

    Parameters
    ----------
    accuracy : float
        Target absolute error of the coefficient of restitution.
    model : {"hertz", "hooke"}
    integrator : {"liggghts", "euler", "predicted", "rk4"}
    restitution : float, default 0.5
        Input coefficient of restitution, 0.05 < e <= 1 (LIGGGHTS' range).
    error : {"rms", "worst"}, default "rms"
        Bound the RMS error over the contact-onset phase, or the error of the worst phase.

    Returns
    -------
    float
        Steps per contact (at least 5).

    Examples
    --------
    >>> round(steps_for_accuracy(1e-3, model="hertz"))
    137
    >>> round(steps_for_accuracy(1e-3, model="hertz", restitution=0.1))
    261
    >>> round(steps_for_accuracy(1e-3, model="hertz", error="worst"))
    207
    """
    key = (_normal_kind(model), _integrator_kind(integrator), _error_kind(error))
    if not (isinstance(accuracy, int | float | np.floating) and accuracy > 0):
        raise ContactModelError(f"accuracy must be a number > 0, got {accuracy!r}")
    if not (0.05 < restitution <= 1):  # LIGGGHTS' own limit, in its words
        raise ContactModelError(
            f"restitution: 0.05 < coefficientRestitution <= 1 required, got {restitution!r}"
        )
    k = int(np.searchsorted(_STEPS_RESTITUTIONS, restitution))  # rows k-1, k bracket e
    rows = {max(k - 1, 0), min(k, len(_STEPS_RESTITUTIONS) - 1)}
    if k < len(_STEPS_RESTITUTIONS) and _STEPS_RESTITUTIONS[k] == restitution:
        rows = {k}
    return max(_steps_in_row(_STEPS_TABLE[key][r], accuracy) for r in rows)


def _steps_in_row(row, accuracy):
    """One restitution's steps at ``accuracy``: log-log interpolation over _ACCURACIES."""
    logs_a = np.log10(_ACCURACIES)[::-1]  # increasing
    logs_n = np.log10(row)[::-1]
    la = math.log10(accuracy)
    if la < logs_a[0]:
        slope = (logs_n[1] - logs_n[0]) / (logs_a[1] - logs_a[0])
        ln = logs_n[0] + slope * (la - logs_a[0])
    elif la > logs_a[-1]:
        slope = (logs_n[-1] - logs_n[-2]) / (logs_a[-1] - logs_a[-2])
        ln = logs_n[-1] + slope * (la - logs_a[-1])
    else:
        ln = float(np.interp(la, logs_a, logs_n))
    return max(_MIN_STEPS, _MARGIN * 10.0**ln)


def _normal_kind(model: str) -> str:
    name = str(model).lower()
    if name in ("hertz", "hertzmindlin", "hertz_mindlin", "thorntonning", "thornton_ning", "jkr"):
        return "hertz"
    if name in ("hooke", "springdashpot", "spring_dashpot", "lsd"):
        return "hooke"
    raise ContactModelError(f"unknown model {model!r}; valid: 'hertz', 'hooke'")


def _error_kind(error: str) -> str:
    if error not in ("rms", "worst"):
        raise ContactModelError(f"unknown error {error!r}; valid: 'rms', 'worst'")
    return error


def _integrator_kind(integrator: str) -> str:
    try:
        return _INTEGRATOR_ALIASES[str(integrator).lower()]
    except KeyError:
        raise ContactModelError(
            f"unknown integrator {integrator!r}; valid: {sorted(_INTEGRATOR_ALIASES)}"
        ) from None
