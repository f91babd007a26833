"""Contact mechanics: work-precision of the integrators, kernel cost per sub-model, throughput.

* Work-precision: error of the restitution e, contact time t_c and maximum overlap delta_max
  against force evaluations per contact and wall time per collision, per integrator and
  model. Errors are integrated over the contact-onset phase with a deterministic quadrature
  (``_phases.py``: Gauss-Legendre panels graded toward phase 0, 1/2 and 1, where the narrow
  error bands are), as the RMS over the phase and the worst phase. References are closed forms
  where they exist (elastic Hertz; the linear spring-dashpot; e = e_in for Hertz with LIGGGHTS
  damping; the Schwager-Poschel force-zero e with limitForce), else the adaptive event-located
  solve at rtol 1e-13 with its error estimate (the change from rtol 1e-12), drawn on the plot.
  The adaptive solve (``solve_ivp`` DOP853) is a curve over its tolerance ladder. PNGs go to
  ``docs/_static``.
* Steps-to-accuracy: steps per contact for an RMS and a worst-phase COR error of
  1e-2 / 1e-3 / 1e-4, and the observed orders.
* Kernel cost per contact on 1e6 contacts: normal only, + tangential history, + rolling, +
  cohesion, and the all-features kernel with the unused coefficients set to zero (what a
  kernel that does not skip unused physics pays).
* Time per collision of ``collide`` at batch sizes 1, 1000 and 1e5 (median and min-max of
  repeats, fixed-step and adaptive timed the same way), and whole fresh processes for batch 1.
* PyGran's ``SpringDashpot`` / ``HertzMindlin`` / ``ThorntonNing``: run in the benchmark
  environment when ``pygran_sim`` imports (or with ``--pygran-python`` pointing to a Python
  that has it); the table says what ran.

Run::

    python benchmarks/bench_contact.py --repeat 3 --update-readme
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import textwrap
import warnings
from pathlib import Path

import numpy as np
import xarray as xr

sys.path.insert(0, str(Path(__file__).resolve().parent))
import _harness  # noqa: E402  (the benchmarks' shared timing and README helpers)
import _phases  # noqa: E402  (the deterministic quadrature over the contact-onset phase)

HERE = Path(__file__).parent
README = HERE / "README.md"
STATIC = HERE.parent / "docs" / "_static"
SECTION = "## Contact mechanics"
BASE = dict(
    radius=1e-3,
    youngs_modulus=1e8,
    poisson_ratio=0.3,
    density=2500.0,
    characteristic_velocity=1.0,
    tangential=None,
)
N_LADDER = [3, 5, 7, 10, 14, 20, 28, 40, 56, 80, 113, 160, 226, 320, 452, 640, 905, 1280]
N_LADDER += [1810, 2560, 3620, 5120]
N_BATCH1 = [20, 80, 320, 1280]  # fixed-step points also timed one collision per call
ORDER_FITS = ((20, 320), (320, 1280))  # N ranges of the fitted orders
INTEGRATORS = ["liggghts", "predicted", "rk4"]
RTOLS = [1e-3, 1e-4, 1e-5, 1e-6, 1e-7, 1e-8, 1e-9, 1e-10, 1e-11, 1e-12]
REF_RTOL = 1e-13  # adaptive reference where no closed form exists; error estimate vs 1e-12
KEYS = ("restitution", "contact_time", "max_overlap")
PHASE_RULE = dict(panels=16, ratio=1.25, smallest=1e-6, nodes=2)
TIMING_PHASE = 0.37  # onset phase of the one-collision timings
FLAGS = ("energy_gain", "stuck", "large_overlap", "pass_through", "few_steps", "undershoot")


def cases():
    from granxr.simulation.contact import Hertz, Hooke

    return {
        "Hertz e=1 (elastic)": Hertz(restitution=1.0, **BASE),
        "Hooke e=0.5": Hooke(restitution=0.5, **BASE),
        "Hertz e=0.5": Hertz(restitution=0.5, **BASE),
        "Hertz e=0.5 limitForce": Hertz(restitution=0.5, limit_force=True, **BASE),
        "Hooke e=0.06": Hooke(restitution=0.06, **BASE),
    }


def _adaptive(model, rtol):
    from granxr.simulation.contact.integrators import adaptive_normal_collision

    # the kernel is built inside, as collide(integrator="adaptive") does for every collision
    return adaptive_normal_collision(model.kernel(), 1.0, rtol=rtol, atol_scale=rtol * 1e-2)


def references(model):
    """``{key: (value, source, error estimate)}``: closed forms where they exist.

    Restitution errors are absolute, t_c and delta_max errors relative; a closed form's
    estimate is 0 (round-off), the adaptive reference's is its change from rtol 1e-12.
    """
    from granxr.simulation.contact import _physics as phys

    fine, coarse = _adaptive(model, REF_RTOL), _adaptive(model, 1e-12)
    refs = {}
    for key in KEYS:
        scale = 1.0 if key == "restitution" else abs(fine[key])
        est = abs(fine[key] - coarse[key]) / scale
        refs[key] = (float(fine[key]), f"adaptive rtol {REF_RTOL:.0e}", est)
    c = model.constants()
    e_in = float(c["restitution"])
    if model.name == "hooke":
        lsd = phys.lsd_outcomes(c["k_n"], c["gamma_n"], c["m_eff"], 1.0)
        if model.limit_force:
            refs["restitution"] = (float(lsd["force_zero_restitution"]), "Schwager-Pöschel", 0.0)
        else:
            for key in KEYS:
                refs[key] = (float(lsd[key]), "linear spring-dashpot", 0.0)
    elif model.name == "hertz" and e_in == 1.0:
        d_max = phys.hertz_max_overlap(c["E_eff"], c["R_eff"], c["m_eff"], 1.0)
        refs["restitution"] = (1.0, "elastic Hertz", 0.0)
        refs["max_overlap"] = (float(d_max), "elastic Hertz", 0.0)
        t_c = phys.hertz_contact_time(c["E_eff"], c["R_eff"], c["m_eff"], 1.0)
        refs["contact_time"] = (float(t_c), "elastic Hertz", 0.0)
    elif model.name == "hertz" and model.limit_force:
        # the phase-plane map of the Tsuji damping gives the linear model's force-zero e
        lsd = phys.lsd_outcomes(1.0, phys.hooke_damping(1.0, 1.0, e_in), 1.0)
        refs["restitution"] = (float(lsd["force_zero_restitution"]), "Schwager-Pöschel", 0.0)
    elif model.name == "hertz":
        refs["restitution"] = (e_in, "e = e_in (Tsuji damping)", 0.0)
    return refs


def _errors(values, ref, key):
    err = (np.asarray(values, float) - ref) / (1.0 if key == "restitution" else ref)
    return np.where(np.isfinite(err), err, np.nan)


def work_precision(repeat: int, n_ladder=N_LADDER, fractions: int = 4):
    """Errors per (case, integrator, N): over the onset phase and N's fractional part.

    A point N is the set of steps per contact N + u, u = (j + 1/2) / ``fractions``: at an
    integer N (contact time an integer number of steps) the onset and end errors of the
    predicted and RK4 schemes on Hooke cancel, which no real contact relies on.
    ``fractions=0`` measures the integer N alone.
    """
    from granxr.simulation.contact import collide
    from granxr.simulation.contact.phases import phase_quadrature

    nodes, weights = phase_quadrature(**PHASE_RULE)  # the library's rule, graded by 1.25
    phase = xr.DataArray(nodes, dims="phase")
    offsets = (np.arange(fractions) + 0.5) / fractions if fractions else np.zeros(1)
    phase_weights = weights
    weights = np.broadcast_to(weights / offsets.size, (offsets.size, nodes.size))
    size = weights.size
    rows, refs_all = [], {}
    for name, model in cases().items():
        refs = references(model)
        refs_all[name] = refs
        for integ in INTEGRATORS:
            for n in n_ladder:
                if integ == "rk4" and n < 5:
                    continue

                def run(n=n, integ=integ, model=model, phase=phase):
                    with warnings.catch_warnings():
                        warnings.simplefilter("ignore")  # flags are counted in the rows
                        return collide(
                            model,
                            1.0,
                            steps_per_contact=xr.DataArray(n + offsets, dims="frac"),
                            phase=phase,
                            integrator=integ,
                            progress=False,
                            record=False,
                        )

                out = run()  # also the warm-up of the timed calls
                batch = _harness.time_repeats(run, repeat, warmup=0)
                row = {
                    "case": name,
                    "integrator": integ,
                    "N": n,
                    "wall_s": batch.median / size,
                    "wall_lo": batch.low / size,
                    "wall_hi": batch.high / size,
                    "evals": float(
                        (weights * out.force_evaluations.transpose("frac", "phase").values).sum()
                    ),
                    **{f"flag_{f}": int(out[f].sum()) for f in FLAGS if f in out},
                }
                if n in N_BATCH1:

                    def one(n=n, integ=integ, model=model):
                        with warnings.catch_warnings():
                            warnings.simplefilter("ignore")
                            return collide(
                                model,
                                1.0,
                                steps_per_contact=n,
                                phase=TIMING_PHASE,
                                integrator=integ,
                                progress=False,
                                record=False,
                            )

                    t1 = _harness.time_repeats(one, repeat, warmup=1)
                    row.update(wall1_s=t1.median, wall1_lo=t1.low, wall1_hi=t1.high)
                for key, (ref, _, _) in refs.items():
                    err = _errors(out[key].transpose("frac", "phase").values, ref, key)
                    row[f"{key}_nonfinite"] = int(np.isnan(err).sum())
                    err = np.where(np.isnan(err), 1.0, err)  # a missing outcome counts as 100 %
                    row[f"{key}_rms"] = float(np.sqrt((weights * err**2).sum()))
                    row[f"{key}_max"] = float(np.max(np.abs(err)))
                    row[f"{key}_bias"] = float((weights * err).sum())
                rows.append(row)
        for rtol in RTOLS:
            res = _adaptive(model, rtol)
            t = _harness.time_repeats(lambda m=model, r=rtol: _adaptive(m, r), repeat, warmup=1)
            row = {
                "case": name,
                "integrator": "adaptive",
                "N": rtol,
                "wall_s": t.median,
                "wall_lo": t.low,
                "wall_hi": t.high,
                "evals": float(res["nfev"]),
            }
            for key, (ref, _, _) in refs.items():
                err = float(_errors(res[key], ref, key))
                row.update({f"{key}_rms": abs(err), f"{key}_max": abs(err), f"{key}_bias": err})
            rows.append(row)
    return rows, refs_all, (nodes, phase_weights)


def steps_to_accuracy(rows, stat="rms", targets=(1e-2, 1e-3, 1e-4)):
    """Smallest N (log-interpolated) from which the COR error ``stat`` stays below each target."""
    table = {}
    for case in dict.fromkeys(r["case"] for r in rows):
        for integ in INTEGRATORS:
            pts = sorted(
                (r["N"], r[f"restitution_{stat}"])
                for r in rows
                if r["case"] == case and r["integrator"] == integ
            )
            ns = np.array([p[0] for p in pts], float)
            errs = np.array([p[1] for p in pts], float)
            out = []
            for target in targets:
                good = [i for i in range(len(errs)) if np.all(errs[i:] <= target)]
                if not good:
                    out.append(f">{int(ns[-1])}")
                    continue
                i = good[0]
                if i == 0:
                    out.append(f"≤{int(ns[0])}")
                    continue
                # interpolate log N against log err between the bracketing points
                x0, x1 = np.log(ns[i - 1]), np.log(ns[i])
                y0, y1 = np.log(errs[i - 1]), np.log(errs[i])
                n = (
                    np.exp(x0 + (np.log(target) - y0) * (x1 - x0) / (y1 - y0))
                    if y1 != y0
                    else ns[i]
                )
                out.append(str(round(float(n))))
            table[(case, integ)] = out
    return table


def observed_orders(rows, stat="rms", key="restitution", lo=20, hi=1280):
    """Fitted order -d log(error) / d log N of ``key``'s ``stat`` over N in [lo, hi]."""
    orders = {}
    for case in dict.fromkeys(r["case"] for r in rows):
        for integ in INTEGRATORS:
            pts = [
                (r["N"], r[f"{key}_{stat}"])
                for r in rows
                if r["case"] == case and r["integrator"] == integ and lo <= r["N"] <= hi
            ]
            if len(pts) > 2:
                n, e = np.array(pts).T
                orders[(case, integ)] = -np.polyfit(np.log(n), np.log(e), 1)[0]
    return orders


FLOOR = 1e-17  # errors of exactly zero are drawn here


def plot(rows, refs, folder: Path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    folder.mkdir(parents=True, exist_ok=True)
    colours = {"liggghts": "C0", "predicted": "C1", "rk4": "C2", "adaptive": "k"}
    paths = []
    for xkey, xlabel, fname in (
        ("evals", "force evaluations per contact", "contact-wp-evals.png"),
        ("wall_s", "wall time per collision [s]", "contact-wp-time.png"),
    ):
        names = list(dict.fromkeys(r["case"] for r in rows))
        fig, axes = plt.subplots(3, len(names), figsize=(4.0 * len(names), 10.5), squeeze=False)
        for col, case in enumerate(names):
            for row_i, (key, label) in enumerate(
                (
                    ("restitution", "|error of e|"),
                    ("contact_time", "rel. error of t_c"),
                    ("max_overlap", "rel. error of δ_max"),
                )
            ):
                ax = axes[row_i, col]
                for integ in [*INTEGRATORS, "adaptive"]:
                    sel = [r for r in rows if r["case"] == case and r["integrator"] == integ]
                    x = np.array([r[xkey] for r in sel])
                    rms = [max(r[f"{key}_rms"], FLOOR) for r in sel]
                    what = "|error|" if integ == "adaptive" else "RMS"
                    label_ = f"{integ} {what}"
                    if xkey == "wall_s":
                        xerr = [x - [r["wall_lo"] for r in sel], [r["wall_hi"] for r in sel] - x]
                        ax.errorbar(
                            x,
                            rms,
                            xerr=xerr,
                            fmt="-o",
                            ms=3,
                            lw=1,
                            elinewidth=0.6,
                            color=colours[integ],
                            label=label_,
                        )
                        one = [r for r in sel if "wall1_s" in r]
                        if one:
                            ax.loglog(
                                [r["wall1_s"] for r in one],
                                [max(r[f"{key}_rms"], FLOOR) for r in one],
                                "--x",
                                ms=5,
                                lw=0.8,
                                color=colours[integ],
                                label=f"{integ} RMS, batch 1",
                            )
                    else:
                        ax.loglog(x, rms, "-o", ms=3, color=colours[integ], label=label_)
                    if integ != "adaptive":
                        ax.loglog(
                            x,
                            [max(r[f"{key}_max"], FLOOR) for r in sel],
                            ":",
                            color=colours[integ],
                            label=f"{integ} worst phase",
                        )
                ax.set_xscale("log")
                ax.set_yscale("log")
                _, source, est = refs[case][key]
                if source.startswith("adaptive"):
                    ax.axhline(est, color="0.5", ls="--", lw=0.8)
                    text = f"ref: {source}\nits error ≈ {est:.0e} (dashed)"
                else:
                    text = f"ref: {source} (closed form)"
                ax.text(
                    0.03,
                    0.03,
                    text,
                    transform=ax.transAxes,
                    fontsize=7,
                    va="bottom",
                    bbox=dict(facecolor="white", edgecolor="0.8", alpha=0.8),
                )
                ax.grid(True, which="both", alpha=0.3)
                if row_i == 0:
                    ax.set_title(case)
                if row_i == 2:
                    ax.set_xlabel(xlabel)
                if col == 0:
                    ax.set_ylabel(label)
        handles, labels = axes[0, 0].get_legend_handles_labels()
        fig.legend(handles, labels, loc="lower center", ncol=6, fontsize=7)
        title = (
            "Work-precision, two-sphere collision (E=1e8 Pa, R=1 mm, v=1 m/s); "
            "RMS over the onset phase (quadrature) and worst phase"
        )
        if xkey == "wall_s":
            title += (
                "\nfixed-step: per collision in a batch of all quadrature phases (x: "
                "batch 1); adaptive: one solve; median, bars min-max; shared 2-core "
                "machine, noisy"
            )
        fig.suptitle(title + f"; zero errors drawn at {FLOOR:.0e}", fontsize=10)
        fig.tight_layout(rect=(0, 0.05, 1, 1))
        path = folder / fname
        tmp = path.with_suffix(".tmp.png")
        fig.savefig(tmp, dpi=80)
        os.replace(tmp, path)
        plt.close(fig)
        paths.append(path)
    return paths


def kernel_costs(n: int, repeat: int):
    """ns per contact (median, min-max) for each sub-model combination on n random contacts."""
    from granxr.simulation.contact import Hertz, Hooke

    rng = np.random.default_rng(1)
    normal = rng.normal(size=(n, 3))
    normal /= np.linalg.norm(normal, axis=1)[:, None]
    v = rng.normal(0, 0.5, (n, 3))
    wi, wj = rng.normal(0, 50, (n, 3)), rng.normal(0, 50, (n, 3))
    delta = rng.uniform(1e-7, 2e-5, n)
    mat = dict(
        radius=1e-3,
        youngs_modulus=1e8,
        restitution=0.5,
        friction=0.5,
        rolling_friction=0.1,
        rolling_damping=0.3,
        cohesion_energy_density=1e5,
    )
    combos = [
        ("Hooke normal", Hooke(tangential=None, **mat), "numpy"),
        ("Hertz normal", Hertz(tangential=None, **mat), "numpy"),
        ("Hertz + limitForce", Hertz(tangential=None, limit_force=True, **mat), "numpy"),
        ("Hertz + tangential history", Hertz(**mat), "numpy"),
        ("Hertz + tangential + rolling (epsd)", Hertz(rolling="epsd", **mat), "numpy"),
        (
            "Hertz + tangential + rolling + cohesion (sjkr)",
            Hertz(rolling="epsd", cohesion="sjkr", **mat),
            "numpy",
        ),
        ("Hertz + tangential history, numba fused loop", Hertz(**mat), "numba"),
        (
            # a kernel that does not skip: everything on, unused coefficients zero
            "all features on, unused ones zeroed (no skipping), for a tangential-only scene",
            Hertz(
                rolling="epsd",
                cohesion="sjkr",
                **{**mat, "rolling_friction": 0.0, "cohesion_energy_density": 0.0},
            ),
            "numpy",
        ),
    ]
    rows = []
    for name, model, backend in combos:
        k = model.kernel(backend=backend)
        hist = k.new_history(n)
        t = _harness.time_repeats(
            lambda k=k, hist=hist: k(delta, normal, v, wi, wj, hist, 1e-6), repeat, warmup=1
        )
        rows.append((name, t, "+".join(k.features)))
    return rows


def timing_setups():
    """(name, model class, model keywords, collide keywords) of the per-collision timings."""
    hertz = dict(BASE, restitution=0.5)
    oblique = dict(BASE, restitution=0.5, tangential="history")
    n20 = {"steps_per_contact": 20, "progress": False, "record": False}
    return [
        ("Hooke head-on, N=20, liggghts", "Hooke", hertz, n20),
        ("Hertz head-on, N=20, liggghts", "Hertz", hertz, n20),
        ("Hertz head-on, N=20, predicted", "Hertz", hertz, {**n20, "integrator": "predicted"}),
        ("Hertz head-on, N=20, rk4", "Hertz", hertz, {**n20, "integrator": "rk4"}),
        (
            "Hertz oblique 30° + tangential history, N=20",
            "Hertz",
            oblique,
            {**n20, "angle": 0.5236},
        ),
        (
            "Hertz oblique 30° + tangential history, N=20, numba fused kernel",
            "Hertz",
            oblique,
            {**n20, "angle": 0.5236, "backend": "numba"},
        ),
        ("Hertz head-on, adaptive (rtol 1e-12)", "Hertz", hertz, {"integrator": "adaptive"}),
    ]


def collision_timings(batches, repeat: int, adaptive_max: int, fresh_repeat: int):
    """Per-collision timings of ``collide``: warm at each batch size, fresh process at batch 1.

    Every set-up is timed the same way: ``_harness.time_repeats`` (one untimed warm-up call,
    then ``repeat`` calls; median and min-max) of one ``collide`` call over the batch, divided
    by the batch size. The adaptive solve is a loop of one solve per collision, so batches
    above ``adaptive_max`` are run at ``adaptive_max`` (the cell says so).
    """
    import granxr.simulation.contact as contact

    rows = []
    for name, law, model_kw, kw in timing_setups():
        model = getattr(contact, law)(**model_kw)
        cells, by_size = {}, {}
        for b in batches:
            size = min(b, adaptive_max) if kw.get("integrator") == "adaptive" else b
            if size in by_size:  # an adaptive batch capped to a size already timed
                cells[b] = (size, by_size[size])
                continue
            if size == 1:
                v0, phase = 1.0, TIMING_PHASE
            else:
                v0 = xr.DataArray(np.linspace(0.5, 2.0, size), dims="c")
                phase = xr.DataArray((np.arange(size) + 0.5) / size, dims="c")
            if kw.get("integrator") == "adaptive":
                phase = 0.0  # the adaptive solve starts at first touch (no phase)

            def call(model=model, v0=v0, phase=phase, kw=kw):
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore")
                    return contact.collide(model, v0, phase=phase, **kw)

            t = _harness.time_repeats(call, repeat, warmup=1)
            by_size[size] = _harness.spread([x / size for x in (t.median, t.low, t.high)])
            cells[b] = (size, by_size[size])
        phase_kw = "" if kw.get("integrator") == "adaptive" else f", phase={TIMING_PHASE}"
        code = (
            "import granxr.simulation.contact as c\n"
            f"c.collide(c.{law}(**{model_kw!r}), 1.0{phase_kw}, **{kw!r})\n"
        )
        fresh = _harness.time_fresh_process(code, fresh_repeat, warmup=1)
        rows.append((name, cells, fresh))
    base = _harness.time_fresh_process("import granxr.simulation.contact", fresh_repeat, warmup=1)
    return rows, base


_PYGRAN_PROBE = textwrap.dedent("""
    import json, time, traceback
    out = {}
    try:
        import pygran_sim
        out["version"] = getattr(pygran_sim, "__version__", "?")
        from pygran_sim.engine.simple.input_simple import SpringDashpot, HertzMindlin, ThorntonNing
    except Exception as exc:
        print(json.dumps({"error": f"{type(exc).__name__}: {exc}"})); raise SystemExit
    mat = {"youngsModulus": 1e8, "poissonsRatio": 0.3, "coefficientRestitution": 0.5,
           "characteristicVelocity": 1.0, "density": 2500.0, "radius": 1e-3,
           "yieldPress": 2e6, "coefficientFriction": 0.5}
    for name, cls in (("SpringDashpot", SpringDashpot), ("HertzMindlin", HertzMindlin),
                      ("ThorntonNing", ThorntonNing)):
        try:
            m = cls(material=dict(mat), limitForce=False)
            t0 = time.perf_counter()
            t, d, f = m.displacement()
            out[name] = {"e": abs(float(d[-1][1]) / float(d[0][1])), "tc": float(t[-1]),
                         "s": time.perf_counter() - t0}
        except Exception as exc:
            out[name] = {"error": f"{type(exc).__name__}: {exc}"}
    print(json.dumps(out))
""")


def pygran(python: str | None):
    exe = python or sys.executable
    try:
        proc = subprocess.run(
            [exe, "-c", _PYGRAN_PROBE], capture_output=True, text=True, timeout=600
        )
        return json.loads(proc.stdout.strip().splitlines()[-1])
    except Exception as exc:  # no interpreter, a crash or no JSON: report it as such
        return {"error": f"{type(exc).__name__}: {exc}"}


def granxr_reference_rows(repeat: int):
    """granxr's wall-contact outcomes for PyGran's set-up (m* = m, R* = R, LIGGGHTS laws)."""
    from granxr.simulation.contact import Hertz, Hooke, ThorntonNing, collide

    rows = {}
    for name, model in (
        ("SpringDashpot", Hooke(restitution=0.5, **BASE)),
        ("HertzMindlin", Hertz(restitution=0.5, **BASE)),
        ("ThorntonNing", ThorntonNing(yield_stress=2e6, **BASE)),
    ):

        def adaptive(model=model):
            return collide(model, 1.0, wall=True, integrator="adaptive")

        def fixed(model=model):
            return collide(model, 1.0, wall=True, steps_per_contact=100, record=False)

        out, vv = adaptive(), fixed()
        t_ad = _harness.time_repeats(adaptive, repeat, warmup=0)
        t_vv = _harness.time_repeats(fixed, repeat, warmup=0)
        rows[name] = (
            float(out.restitution),
            float(out.contact_time),
            t_ad,
            float(vv.restitution),
            t_vv,
        )
    return rows


def _ms(t) -> str:
    """``median (min-max)`` of a Timing in milliseconds, for a table cell."""
    return f"{t.median * 1e3:,.0f} ({t.low * 1e3:,.0f}-{t.high * 1e3:,.0f})"


def _us(t) -> str:
    """``median (min-max)`` of a Timing in microseconds, for a table cell."""
    return f"{t.median * 1e6:,.1f} ({t.low * 1e6:,.1f}-{t.high * 1e6:,.1f})"


def _order_cell(case, integ, orders):
    parts = []
    for stat in ("rms", "max"):
        vals = [orders[(stat, fit)].get((case, integ)) for fit in ORDER_FITS]
        parts.append(" ".join(f"{v:.2f}" if v is not None else "–" for v in vals))
    return " / ".join(parts)


def render(args, rows, refs, rule, steps, orders, kernels, timings, pyg, grx, pngs, load):
    nodes, weights = rule
    ns = sorted({r["N"] for r in rows if r["integrator"] != "adaptive"})
    band = _phases.band_measure_error(nodes, weights, [n for n in ns if n >= 20])
    lines = [
        SECTION,
        "",
        "Two-sphere head-on collisions (E = 1e8 Pa, ν = 0.3, R = 1 mm, ρ = 2500 kg m⁻³, "
        "v = 1 m/s). Errors are integrated over the contact-onset phase with a deterministic "
        f"quadrature of {nodes.size} phases (`granxr.simulation.contact.phases."
        "phase_quadrature`: composite Gauss–Legendre, "
        f"{PHASE_RULE['nodes']} nodes per panel, {PHASE_RULE['panels']} uniform panels plus "
        f"panels graded geometrically by {PHASE_RULE['ratio']} down to "
        f"{PHASE_RULE['smallest']:.0e} toward phase 0, ½ and 1; it measures the narrow error "
        f"bands of width 0.17/N within {100 * band:.0f} % for N = 20…{int(ns[-1])}), and "
        "reported as the RMS over the phase and the worst phase. "
        + (
            f"Each point N also averages over the fractional part of the steps per contact: "
            f"N + u for u = (j + ½)/{args.fractions}, j < {args.fractions} (RMS and worst over "
            "both). At an integer N (the contact time an integer number of steps) the onset "
            "and end errors of the predicted and RK4 schemes on Hooke cancel; contacts in a "
            "simulation do not have integer N, and at N = 320 a fractional part of ¼ to ¾ "
            "makes their RMS error 15 to 25 times larger than at N = 320 itself."
            if args.fractions
            else "Integer N only (`--fractions 0`): optimistic for predicted and RK4 on Hooke."
        ),
        "",
        f"Measured on a shared 2-core machine while other engineers' jobs ran (load average "
        f"{load[0]:.1f} / {load[1]:.1f} / {load[2]:.1f} at the start; Python "
        f"{platform.python_version()}, numpy {np.__version__}), so every time is noisy: times "
        f"are medians of {args.repeat} warm repeats with their min–max, compare them within "
        "one table rather than across runs.",
        "",
        "```",
        "python benchmarks/bench_contact.py " + " ".join(sys.argv[1:]),
        "```",
        "",
        "Work-precision diagrams: " + ", ".join(f"`docs/_static/{p.name}`" for p in pngs) + " "
        "(the time diagram: fixed-step schemes per collision in one batch of all quadrature "
        "phases, and, crosses, one collision per call; the adaptive solve one collision per "
        "solve — it is a loop of solves, so batching does not change its time per collision).",
        "",
        "**References** (restitution errors absolute, t_c and δ_max relative). Closed forms "
        "where they exist; elsewhere the adaptive event-located solve at rtol "
        f"{REF_RTOL:.0e}, with its error estimated by its change from rtol 1e-12 (drawn "
        "dashed in the diagrams). The last column is the error of `collide(..., "
        'integrator="adaptive")` (rtol 1e-12) against the reference:',
        "",
        "| case | quantity | reference | value | its error estimate | adaptive rtol 1e-12 |",
        "|---|---|---|---|---|---|",
    ]
    for case, ref in refs.items():
        for key, (value, source, est) in ref.items():
            ad = next(
                r
                for r in rows
                if r["case"] == case and r["integrator"] == "adaptive" and r["N"] == 1e-12
            )
            est_cell = f"{est:.0e}" if est else "exact"
            lines.append(
                f"| {case} | {key} | {source} | {value:.10g} | {est_cell} | "
                f"{ad[f'{key}_bias']:.1e} |"
            )
    lines += [
        "",
        "Steps per contact for a COR error of 1e-2 / 1e-3 / 1e-4, as the **RMS over the phase** "
        "and (after the semicolon) as the **worst phase**; rk4 costs 4 force evaluations per "
        "step:",
        "",
        "| case | liggghts (velocity Verlet) | predicted velocity | rk4 |",
        "|---|---|---|---|",
    ]
    for case in dict.fromkeys(r["case"] for r in rows):
        cells = [
            " / ".join(steps["rms"][(case, i)]) + "; " + " / ".join(steps["max"][(case, i)])
            for i in INTEGRATORS
        ]
        lines.append(f"| {case} | " + " | ".join(cells) + " |")
    (a, b), (c, d) = ORDER_FITS
    lines += [
        "",
        "**Observed orders of the COR error**, RMS over the phase / worst phase, each fitted "
        f'over N = {a}…{b} and N = {c}…{d} ("–" where the error has reached round-off):',
        "",
        "| case | liggghts (velocity Verlet) | predicted velocity | rk4 |",
        "|---|---|---|---|",
    ]
    for case in dict.fromkeys(r["case"] for r in rows):
        cells = [_order_cell(case, i, orders) for i in INTEGRATORS]
        lines.append(f"| {case} | " + " | ".join(cells) + " |")
    lines += [
        "",
        "Where these errors come from: at an integer N the predicted scheme on Hooke errs "
        "by about −0.70/N only for contacts that start in the last ~0.17/N of a step "
        "(1 − phase ≲ 0.17/N), RK4 on Hooke by ±0.23/N within ~0.17/N of phase ½ (where its "
        "midpoint stages enter the contact); a band of width ∝ 1/N with an error ∝ 1/N "
        "makes the worst phase first order and the RMS order 1.5 (`--fractions 0`, and "
        "`tests/test_contact_numerics.py`, which uses N = 20, 40, …, 320). Away from integer "
        "N these errors no longer cancel at the end of the contact, and the table above "
        "gives the orders for that case. Random phase samples hit or miss the bands by luck "
        "(200 random phases gave 2.1 and 1.1 for these two at integer N), hence the "
        "quadrature. For Hertz every scheme loses order at the non-smooth onset (δ^{1/4} "
        "dashpot). In the diagrams, the worst-phase t_c of rk4 is half a step off for "
        "contacts that start within a sliver of a step boundary (1 − phase ≲ 1e-4 at "
        "N = 80, 1e-6 at N = 640, 1e-7 at N = 2560, measured at integer N); the "
        "quadrature's smallest panel (1e-6) stops resolving that sliver near N ≈ 2000.",
    ]
    flagged = []
    for flag in FLAGS:
        hits = [r for r in rows if r.get(f"flag_{flag}")]
        if not hits:
            continue
        where = ", ".join(
            f"{case} ≤ {max(r['N'] for r in hits if r['case'] == case)}"
            for case in dict.fromkeys(r["case"] for r in hits)
        )
        flagged.append(f"`{flag}` (largest N per case: {where})")
    nonfinite = sum(r.get(f"{k}_nonfinite", 0) for r in rows for k in KEYS)
    lines += [
        "",
        "Flags raised by `collide` over the phases: "
        + ("; ".join(flagged) if flagged else "none")
        + f". Outcomes that were not finite (counted as 100 % error): {nonfinite}.",
    ]
    elastic = [
        r for r in rows if r["case"].startswith("Hertz e=1") and r["integrator"] != "adaptive"
    ]
    if elastic and all(r.get("flag_energy_gain") for r in elastic):
        share = np.mean(
            [r["flag_energy_gain"] / (nodes.size * max(args.fractions, 1)) for r in elastic]
        )
        lines[-1] += (
            f" The elastic case gains energy at every N (on average {100 * share:.0f} % of the "
            "phases: without damping the error changes sign with the phase)."
        )
    lines += ["", "Adaptive solve (DOP853, events), Hertz e = 0.5, error against the reference:"]
    ad = [r for r in rows if r["case"] == "Hertz e=0.5" and r["integrator"] == "adaptive"]
    lines += [
        "",
        "| rtol | nfev | COR error | t_c error | δ_max error | ms per collision |",
        "|---|---|---|---|---|---|",
    ]
    for r in ad:
        lines.append(
            f"| {r['N']:.0e} | {int(r['evals'])} | {r['restitution_bias']:.1e} | "
            f"{r['contact_time_bias']:.1e} | {r['max_overlap_bias']:.1e} | "
            f"{1e3 * r['wall_s']:.1f} ({1e3 * r['wall_lo']:.1f}-{1e3 * r['wall_hi']:.1f}) |"
        )
    base = next(t for name, t, _ in kernels if name == "Hertz + tangential history")
    lines += [
        "",
        f"**Kernel cost per contact** ({args.contacts:.0e} random contacts; one call per repeat):",
        "",
        "| kernel | features | ns/contact, median (min-max) | ratio to Hertz + tangential |",
        "|---|---|---|---|",
    ]
    for name, t, feats in kernels:
        ns_ = f"{1e9 * t.median / args.contacts:.1f} ({1e9 * t.low / args.contacts:.1f}-"
        ns_ += f"{1e9 * t.high / args.contacts:.1f})"
        lines.append(f"| {name} | {feats} | {ns_} | {t.median / base.median:.2f} |")
    rows_t, base_proc = timings
    batches = list(rows_t[0][1])
    lines += [
        "",
        "**Time per collision** of `collide` [µs], median (min–max): one call over a batch of "
        "collisions (speeds 0.5–2 m/s, phases spread over [0, 1)), warm (after one untimed "
        "call), `record=False` for the fixed-step schemes (the default records time series "
        "for batches of at most 64, which costs more); *fresh process*: a whole "
        "`python -c` run of one collision (interpreter start, imports, first call, numba "
        f"compilation where used) — a process that only imports "
        f"`granxr.simulation.contact` takes {_ms(base_proc)} ms:",
        "",
        "| set-up | "
        + " | ".join(f"batch {b:,}" for b in batches)
        + " | batch 1, fresh process [ms] |",
        "|---|" + "---|" * (len(batches) + 1),
    ]
    for name, cells, fresh in rows_t:
        out = []
        for b in batches:
            size, t = cells[b]
            out.append(_us(t) + ("" if size == b else f" (at batch {size:,})"))
        lines.append(f"| {name} | " + " | ".join(out) + f" | {_ms(fresh)} |")
    lines += [
        "",
        f"The adaptive solve is one `solve_ivp` per collision, so batches above "
        f"{args.adaptive_max_batch:,} were run at {args.adaptive_max_batch:,} (a batch of 1e5 "
        "would take hours here); its time per collision does not depend on the batch.",
        "",
        "**PyGran** (sphere-wall, e = 0.5, v = 1 m/s; closed forms: Hooke t_c "
        "from the LSD solution, e = 0.5 for Hertz with LIGGGHTS damping):",
        "",
        "| model | PyGran e | PyGran t_c [s] | PyGran s/collision | granxr adaptive e | "
        "granxr t_c [s] | granxr adaptive ms | granxr N=100 e | granxr N=100 ms |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    version = pyg.get("version", "not importable")
    where = (
        "a separate benchmark environment (GRANXR_PYGRAN_PYTHON)"
        if args.pygran_python
        else "this environment"
    )
    for name in ("SpringDashpot", "HertzMindlin", "ThorntonNing"):
        g = grx[name]
        p = pyg.get(name, {"error": pyg.get("error", "not run")})
        if "error" in p:
            pc = f"fails: {p['error'][:70]}", "", ""
        else:
            pc = f"{p['e']:.5f}", f"{p['tc']:.4e}", f"{p['s']:.3f}"
        lines.append(
            f"| {name} | {pc[0]} | {pc[1]} | {pc[2]} | {g[0]:.6f} | {g[1]:.4e} | "
            f"{g[2].ms()} | {g[3]:.5f} | {g[4].ms()} |"
        )
    lines += [
        "",
        f"PyGran version probed in {where}: {version}. The registry offers only pygran-sim 1.1.0 "
        "(PyGranSim 1.0.2, the last release whose models ran, is not available here); "
        "the row says what happened.",
        "",
    ]
    return "\n".join(lines) + "\n"


def update_readme(table: str) -> None:
    _harness.update_readme(SECTION, table)


def _batches(text: str) -> list[int]:
    sizes = [int(float(x)) for x in text.split(",")]
    if not sizes or min(sizes) < 1:
        raise argparse.ArgumentTypeError(f"batch sizes must be positive integers, got {text!r}")
    return sizes


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=3, help="timed repeats per measurement")
    parser.add_argument("--contacts", type=int, default=1_000_000)
    parser.add_argument(
        "--batches", type=_batches, default=[1, 1000, 100_000], help="e.g. 1,1000,1e5"
    )
    parser.add_argument(
        "--adaptive-max-batch",
        type=int,
        default=100,
        help="largest batch of adaptive solves (one solve per collision)",
    )
    parser.add_argument("--max-n", type=int, default=1280, help="cap of the N ladder")
    parser.add_argument(
        "--fractions",
        type=int,
        default=4,
        help="fractional parts u of N averaged per point (N + (j + 1/2)/K); 0: integer N only",
    )
    parser.add_argument("--pygran-python", default=os.environ.get("GRANXR_PYGRAN_PYTHON"))
    parser.add_argument("--update-readme", action="store_true")
    parser.add_argument("--figures", type=Path, default=STATIC, help="folder of the PNGs")
    parser.add_argument("--json", type=Path, help="also write the raw rows here")
    args = parser.parse_args(argv)
    if args.repeat < 1 or args.adaptive_max_batch < 1:
        parser.error("--repeat and --adaptive-max-batch must be >= 1")
    load = os.getloadavg()
    ladder = [n for n in N_LADDER if n <= args.max_n]
    rows, refs, rule = work_precision(args.repeat, ladder, args.fractions)
    steps = {stat: steps_to_accuracy(rows, stat) for stat in ("rms", "max")}
    orders = {
        (stat, fit): observed_orders(rows, stat, lo=fit[0], hi=fit[1])
        for stat in ("rms", "max")
        for fit in ORDER_FITS
    }
    pngs = plot(rows, refs, args.figures)
    kernels = kernel_costs(args.contacts, args.repeat)
    timings = collision_timings(args.batches, args.repeat, args.adaptive_max_batch, args.repeat)
    pyg = pygran(args.pygran_python)
    grx = granxr_reference_rows(args.repeat)
    table = render(args, rows, refs, rule, steps, orders, kernels, timings, pyg, grx, pngs, load)
    sys.stdout.write(table)
    if args.json:
        args.json.write_text(json.dumps({"rows": rows, "references": refs}, indent=1))
    if args.update_readme:
        update_readme(table)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
