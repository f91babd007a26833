"""Build ``granxr.simulation.timestep_table._STEPS_TABLE``: steps per contact against restitution.

For each normal law (Hooke, Hertz), integrator (LIGGGHTS' velocity Verlet, predicted
velocity, RK4) and input restitution e on a grid, the restitution error of ``collide`` is
measured over the contact-onset phase with the library's quadrature
(``granxr.simulation.contact.phases``, 248 nodes), as the RMS over the phase and as the
worst phase, on a geometric ladder of steps per contact N (ratio 1.06, from 3 up to where
both errors are below 0.7e-4 or N = 2e5). For each target accuracy the table keeps the
smallest ladder N from which on every larger ladder N meets it.

N counts steps per *reported* contact time, the one ``recommend_timestep`` divides: the
elastic Hertz time for Hertz (collide's damped time / the damping factor), the LIGGGHTS
spring-dashpot time for Hooke. The error is against the exact restitution (e itself: Tsuji
damping for Hertz, the linear spring-dashpot for Hooke; limitForce off).

Run (about 30 minutes on one core)::

    python benchmarks/build_steps_table.py > /tmp/steps_table.py

and paste the printed dict into ``granxr/simulation/timestep_table.py``.
"""

from __future__ import annotations

import math
import sys
import warnings

import numpy as np
import xarray as xr

from granxr.simulation.contact import Hertz, Hooke, collide
from granxr.simulation.contact import _physics as phys
from granxr.simulation.contact.phases import onset_phases, phase_errors

RESTITUTIONS = (0.06, 0.1, 0.2, 0.3, 0.5, 0.7, 0.9, 0.97, 1.0)
ACCURACIES = (1e-2, 10**-2.5, 1e-3, 10**-3.5, 1e-4)
INTEGRATORS = ("liggghts", "predicted", "rk4")
BASE = dict(
    radius=1e-3,
    youngs_modulus=1e8,
    poisson_ratio=0.3,
    density=2500.0,
    characteristic_velocity=1.0,
    tangential=None,
)
RATIO, N_MIN, N_MAX, GROUP = 1.06, 3.0, 2e5, 8


def errors(model_cls, integrator, e, ladder):
    """RMS and worst restitution errors over the phase for each N of ``ladder``."""
    phase, weight = onset_phases()
    model = model_cls(restitution=e, **BASE)
    factor = float(phys.hertz_damped_time_factor(phys.log_beta(e))) if model.name == "hertz" else 1
    n = xr.DataArray(np.asarray(ladder) * factor, dims="N")  # collide's N (damped time)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # few-step runs are flagged; that is what we measure
        out = collide(
            model, 1.0, steps_per_contact=n, phase=phase, integrator=integrator, progress=False
        )
    err = phase_errors(out.restitution, e, weight)
    return err["rms"].values, err["worst"].values


def curve(model_cls, integrator, e):
    """(N ladder, rms, worst) up to where both errors are below 0.7 of the finest accuracy."""
    ns, rms, worst = [], [], []
    n = N_MIN
    while n <= N_MAX:
        ladder = n * RATIO ** np.arange(GROUP)
        r, w = errors(model_cls, integrator, e, ladder)
        ns += list(ladder)
        rms += list(r)
        worst += list(w)
        if max(r[-1], w[-1]) < 0.7 * ACCURACIES[-1]:
            break
        n = ladder[-1] * RATIO
    return np.array(ns), np.array(rms), np.array(worst)


def needed(ns, err, accuracy):
    """Smallest ladder N from which on every ladder N has err <= accuracy (inf if none)."""
    bad = np.flatnonzero(err > accuracy)
    if bad.size == 0:
        return float(ns[0])
    if bad[-1] + 1 >= ns.size:
        return float("inf")
    return float(ns[bad[-1] + 1])


def up(n):
    """Round up to 0.1 step (never below the measured N)."""
    return math.ceil(n * 10 - 1e-9) / 10


def main():
    table = {}
    for model_cls in (Hooke, Hertz):
        for integrator in INTEGRATORS:
            rows = {"rms": [], "worst": []}
            for e in RESTITUTIONS:
                ns, rms, worst = curve(model_cls, integrator, e)
                rows["rms"].append(tuple(up(needed(ns, rms, a)) for a in ACCURACIES))
                rows["worst"].append(tuple(up(needed(ns, worst, a)) for a in ACCURACIES))
                print(
                    model_cls.name,
                    integrator,
                    e,
                    rows["rms"][-1],
                    rows["worst"][-1],
                    file=sys.stderr,
                    flush=True,
                )
            for kind, values in rows.items():
                table[(model_cls.name, integrator, kind)] = tuple(values)
    print("_STEPS_TABLE = {")
    for key, rows in table.items():
        print(f"    {key!r}: (")
        for row in rows:
            print(f"        {row!r},")
        print("    ),")
    print("}")


if __name__ == "__main__":
    main()
