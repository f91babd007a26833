"""Build ``granxr.simulation.timestep_table._STEPS_TABLE``: steps per contact against restitution.

For each normal law (Hooke, Hertz), integrator (LIGGGHTS' velocity Verlet, predicted
velocity, RK4) and input restitution e on a grid, the restitution error of ``collide`` is
measured over the contact-onset phase with the library's quadrature
(``granxr.simulation.contact.phases``, 248 nodes), as the RMS over the phase and as the
worst phase, on a ladder of steps per contact N: uniform with spacing 0.02 from 3 to 30,
then geometric with ratio 1.06 (the points 3 * 1.06**k above 30) up to where both errors
are below 0.7e-4 or N = 2e5. For each target accuracy the table keeps the smallest ladder N
from which on every larger ladder N meets it.

The error is a sawtooth in N with a period of about one step (its teeth peak just below
whole numbers of steps per contact, where the contact ends at a step boundary, and drop
right after), so at low N a geometric ladder steps over teeth: with ratio 1.06 Hertz at
e = 0.9 was advised 8.1 steps for a worst-phase error of 1e-2 while N = 9.9 still has
1.06e-2. The uniform part puts 50 points in each period.

N counts steps per *reported* contact time, the one ``recommend_timestep`` divides: the
elastic Hertz time for Hertz (collide's damped time / the damping factor), the LIGGGHTS
spring-dashpot time for Hooke. The error is against the exact restitution (e itself: Tsuji
damping for Hertz, the linear spring-dashpot for Hooke; limitForce off).

Run (the whole table: about 5 minutes of wall time on a shared two-core machine)::

    python benchmarks/build_steps_table.py --write

``--write`` replaces ``_STEPS_TABLE`` in ``granxr/simulation/timestep_table.py`` (without it
the table is printed). A subset is rebuilt with ``--model``, ``--integrator`` and
``--restitution`` (the other rows are kept from the current table), and ``--below M``
measures the ladder only up to M steps (>= 30) and rebuilds only the entries that can
change: an entry above the last measured ladder point (+ 0.1) comes from a ladder point
above it, which the finer low-N ladder does not touch, so it is kept. The entries below 30
steps after the low-N refinement (all rows; it gave the same table as a whole rebuild)::

    python benchmarks/build_steps_table.py --below 40 --write
"""

from __future__ import annotations

import argparse
import math
import re
import sys
import warnings
from pathlib import Path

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
FINE_STEP, FINE_BELOW = 0.02, 30.0  # the uniform part of the ladder, below 30 steps
MODELS = {"hooke": Hooke, "hertz": Hertz}
TABLE_MODULE = Path(__file__).resolve().parents[1] / "granxr" / "simulation" / "timestep_table.py"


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


def fine_ladder():
    """The uniform low-N part of the ladder: N_MIN, N_MIN + FINE_STEP, ... below FINE_BELOW."""
    count = int(math.ceil((FINE_BELOW - N_MIN) / FINE_STEP - 1e-9))
    return N_MIN + FINE_STEP * np.arange(count)


def coarse_start():
    """The first geometric ladder point 3 * 1.06**k at or above FINE_BELOW."""
    k = math.ceil(math.log(FINE_BELOW / N_MIN) / math.log(RATIO) - 1e-12)
    return N_MIN * RATIO**k


def curve(model_cls, integrator, e, n_max=N_MAX):
    """(N ladder, rms, worst) up to where both errors are below 0.7 of the finest accuracy
    (or up to ``n_max``)."""
    ns = list(fine_ladder())
    r, w = errors(model_cls, integrator, e, ns)
    rms, worst = list(r), list(w)
    n = coarse_start()
    while n <= n_max:
        ladder = n * RATIO ** np.arange(GROUP)
        ladder = ladder[ladder <= n_max]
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


def rebuild(key, e, old, below=None):
    """The rows (steps per accuracy, RMS and worst) of ``key`` = (model, integrator) at ``e``.

    ``old`` maps kind -> the row of the current table; with ``below`` only the ladder up to
    ``below`` is measured and the entries above its last point (+ 0.1) are kept from ``old``.
    """
    model, integrator = key
    ns, rms, worst = curve(MODELS[model], integrator, e, N_MAX if below is None else below)
    rows = {}
    for kind, err in (("rms", rms), ("worst", worst)):
        row = []
        for j, a in enumerate(ACCURACIES):
            if below is not None and old[kind][j] > ns[-1] + 0.1:
                row.append(old[kind][j])  # from a ladder point above the measured ones
                continue
            n = needed(ns, err, a)
            if not math.isfinite(n):
                raise RuntimeError(
                    f"{model} {integrator} e={e} {kind} accuracy {a:g}: the error at the last "
                    f"measured N = {ns[-1]:.4g} is {err[-1]:.3g}, above the accuracy, while "
                    f"the current table has {old[kind][j]} (<= that N): measure further "
                    "(larger --below, or none)"
                )
            row.append(up(n))
        rows[kind] = tuple(row)
    return rows


def table_text(table):
    lines = ["_STEPS_TABLE: dict[tuple[str, str, str], tuple[tuple[float, ...], ...]] = {"]
    for key, rows in table.items():
        lines.append("    (" + ", ".join(f'"{k}"' for k in key) + "): (")
        lines += [f"        {row!r}," for row in rows]
        lines.append("    ),")
    lines.append("}")
    return "\n".join(lines) + "\n"


def write_table(text, module=TABLE_MODULE):
    """Replace the ``_STEPS_TABLE = {...}`` block of ``module`` by ``text``."""
    source = module.read_text()
    pattern = re.compile(r"^_STEPS_TABLE: dict\[.*?^\}\n", re.MULTILINE | re.DOTALL)
    if len(pattern.findall(source)) != 1:
        raise RuntimeError(f"no single _STEPS_TABLE block in {module}")
    module.write_text(pattern.sub(lambda _: text, source))


def main(argv=None):
    from granxr.simulation.timestep_table import _ACCURACIES, _STEPS_RESTITUTIONS, _STEPS_TABLE

    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--model", nargs="+", choices=sorted(MODELS), default=list(MODELS))
    parser.add_argument("--integrator", nargs="+", choices=INTEGRATORS, default=INTEGRATORS)
    parser.add_argument("--restitution", nargs="+", type=float, default=RESTITUTIONS)
    parser.add_argument("--below", type=float, help="measure only up to this N (>= 30)")
    parser.add_argument("--write", action="store_true", help="update timestep_table.py")
    args = parser.parse_args(argv)
    if tuple(_STEPS_RESTITUTIONS) != RESTITUTIONS or tuple(_ACCURACIES) != ACCURACIES:
        parser.error("the current table has another restitution or accuracy grid: rebuild all")
    unknown = [e for e in args.restitution if e not in RESTITUTIONS]
    if unknown:
        parser.error(f"--restitution {unknown}: the table's grid is {RESTITUTIONS}")
    if args.below is not None and not args.below >= coarse_start():
        parser.error(f"--below must be at least {coarse_start():.4g} (the ladder's first "
                     f"geometric point above {FINE_BELOW:g})")  # fmt: skip
    table = {key: list(rows) for key, rows in _STEPS_TABLE.items()}
    for model in args.model:
        for integrator in args.integrator:
            for e in args.restitution:
                i = RESTITUTIONS.index(e)
                old = {kind: table[(model, integrator, kind)][i] for kind in ("rms", "worst")}
                new = rebuild((model, integrator), e, old, args.below)
                for kind, row in new.items():
                    table[(model, integrator, kind)][i] = row
                print(model, integrator, e, old, "->", new, file=sys.stderr, flush=True)
    text = table_text({key: tuple(rows) for key, rows in table.items()})
    if args.write:
        write_table(text)
    else:
        print(text, end="")


if __name__ == "__main__":
    main()
