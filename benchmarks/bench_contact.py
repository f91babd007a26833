"""Contact mechanics: work-precision of the integrators, kernel cost per sub-model, throughput.

* Work-precision: error of the restitution e, contact time t_c and maximum overlap
  delta_max against force evaluations per contact and wall time, RMS and max over random
  contact-onset phases, per integrator and model, with the adaptive event-located reference
  (``solve_ivp`` DOP853) as a curve over its tolerance ladder. PNGs go to ``docs/_static``.
* Steps-to-accuracy: steps per contact needed for an RMS COR error of 1e-2 / 1e-3 / 1e-4.
* Kernel cost per contact on 1e6 contacts: normal only, + tangential history, + rolling, +
  cohesion, and the all-features kernel with the unused coefficients set to zero (what a
  kernel that does not skip unused physics pays).
* Batch throughput of ``collide`` (collisions per second, one core).
* PyGran's ``SpringDashpot`` / ``HertzMindlin`` / ``ThorntonNing``: run in the benchmark
  environment when ``pygran_sim`` imports (or with ``--pygran-python`` pointing to a Python
  that has it); the table says what ran.

Run::

    python benchmarks/bench_contact.py --phases 200 --update-readme
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import textwrap
import time
import warnings
from pathlib import Path

import numpy as np
import xarray as xr

sys.path.insert(0, str(Path(__file__).resolve().parent))
import _harness  # noqa: E402  (the benchmarks' shared timing and README helpers)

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
N_LADDER = [
    3,
    5,
    7,
    10,
    14,
    20,
    28,
    40,
    56,
    80,
    113,
    160,
    226,
    320,
    452,
    640,
    905,
    1280,
    1810,
    2560,
    3620,
    5120,
]
INTEGRATORS = ["liggghts", "predicted", "rk4"]
RTOLS = [1e-3, 1e-4, 1e-5, 1e-6, 1e-7, 1e-8, 1e-9, 1e-10, 1e-11, 1e-12]


def cases():
    from granxr.simulation.contact import Hertz, Hooke

    return {
        "Hooke e=0.5": Hooke(restitution=0.5, **BASE),
        "Hertz e=0.5": Hertz(restitution=0.5, **BASE),
        "Hertz e=0.5 limitForce": Hertz(restitution=0.5, limit_force=True, **BASE),
        "Hooke e=0.06": Hooke(restitution=0.06, **BASE),
    }


def work_precision(phases: int, seed: int = 0):
    from granxr.simulation.contact import collide

    rng = np.random.default_rng(seed)
    phase = xr.DataArray(rng.random(phases), dims="phase")
    rows = []
    for name, model in cases().items():
        ref = collide(model, 1.0, integrator="adaptive")
        truth = {k: float(ref[k]) for k in ("restitution", "contact_time", "max_overlap")}
        for integ in INTEGRATORS:
            for n in N_LADDER:
                if integ == "rk4" and n < 5:
                    continue
                t0 = time.perf_counter()
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore")
                    out = collide(
                        model,
                        1.0,
                        steps_per_contact=n,
                        phase=phase,
                        integrator=integ,
                        progress=False,
                    )
                wall = (time.perf_counter() - t0) / phases
                row = {
                    "case": name,
                    "integrator": integ,
                    "N": n,
                    "wall_s": wall,
                    "evals": float(out.force_evaluations.mean()),
                }
                for key, ref_value in truth.items():
                    err = (out[key].values - ref_value) / (
                        1.0 if key == "restitution" else ref_value
                    )
                    err = np.where(np.isfinite(err), err, 1.0)
                    row[f"{key}_rms"] = float(np.sqrt(np.mean(err**2)))
                    row[f"{key}_max"] = float(np.max(np.abs(err)))
                    row[f"{key}_bias"] = float(np.mean(err))
                rows.append(row)
        for rtol in RTOLS:
            from granxr.simulation.contact.integrators import adaptive_normal_collision

            kernel = model.kernel()
            t0 = time.perf_counter()
            res = adaptive_normal_collision(kernel, 1.0, rtol=rtol, atol_scale=rtol * 1e-2)
            wall = time.perf_counter() - t0
            row = {
                "case": name,
                "integrator": "adaptive",
                "N": rtol,
                "wall_s": wall,
                "evals": float(res["nfev"]),
            }
            for key, ref_value in truth.items():
                err = (res[key] - ref_value) / (1.0 if key == "restitution" else ref_value)
                for stat in ("rms", "max", "bias"):
                    row[f"{key}_{stat}"] = abs(float(err)) if stat != "bias" else float(err)
            rows.append(row)
    return rows


def steps_to_accuracy(rows, targets=(1e-2, 1e-3, 1e-4)):
    """Smallest N (log-interpolated) whose RMS COR error stays below each target."""
    table = {}
    for case in dict.fromkeys(r["case"] for r in rows):
        for integ in INTEGRATORS:
            pts = sorted(
                (r["N"], r["restitution_rms"])
                for r in rows
                if r["case"] == case and r["integrator"] == integ
            )
            ns = np.array([p[0] for p in pts], float)
            errs = np.array([p[1] for p in pts], float)
            out = []
            for target in targets:
                ok = np.flatnonzero(errs <= target)
                # the first N from which on the error stays below the target
                good = [i for i in ok if np.all(errs[i:] <= target)]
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


def observed_orders(rows):
    orders = {}
    for case in dict.fromkeys(r["case"] for r in rows):
        for integ in INTEGRATORS:
            pts = [
                (r["N"], r["restitution_rms"])
                for r in rows
                if r["case"] == case and r["integrator"] == integ and 20 <= r["N"] <= 1280
            ]
            if len(pts) > 2:
                n, e = np.array(pts).T
                orders[(case, integ)] = -np.polyfit(np.log(n), np.log(e), 1)[0]
    return orders


def plot(rows, folder: Path):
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
        fig, axes = plt.subplots(3, len(names), figsize=(4.2 * len(names), 10), squeeze=False)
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
                    x = [r[xkey] for r in sel]
                    ax.loglog(
                        x,
                        [max(r[f"{key}_rms"], 1e-16) for r in sel],
                        "-o",
                        ms=3,
                        color=colours[integ],
                        label=f"{integ} RMS",
                    )
                    if integ != "adaptive":
                        ax.loglog(
                            x,
                            [max(r[f"{key}_max"], 1e-16) for r in sel],
                            ":",
                            color=colours[integ],
                            label=f"{integ} max",
                        )
                ax.grid(True, which="both", alpha=0.3)
                if row_i == 0:
                    ax.set_title(case)
                if row_i == 2:
                    ax.set_xlabel(xlabel)
                if col == 0:
                    ax.set_ylabel(label)
        axes[0, 0].legend(fontsize=7)
        fig.suptitle(
            "Work-precision, two-sphere collision (E=1e8 Pa, R=1 mm, v=1 m/s); "
            "RMS and max over random contact-onset phases"
        )
        fig.tight_layout()
        path = folder / fname
        tmp = path.with_suffix(".tmp.png")
        fig.savefig(tmp, dpi=90)
        os.replace(tmp, path)
        plt.close(fig)
        paths.append(path)
    return paths


def kernel_costs(n: int, repeat: int):
    """ns per contact for each sub-model combination on n random contacts."""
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
        ("Hooke normal", Hooke(tangential=None, **mat)),
        ("Hertz normal", Hertz(tangential=None, **mat)),
        ("Hertz + limitForce", Hertz(tangential=None, limit_force=True, **mat)),
        ("Hertz + tangential history", Hertz(**mat)),
        ("Hertz + tangential + rolling (epsd)", Hertz(rolling="epsd", **mat)),
        (
            "Hertz + tangential + rolling + cohesion (sjkr)",
            Hertz(rolling="epsd", cohesion="sjkr", **mat),
        ),
    ]
    rows = []
    for name, model in combos:
        k = model.kernel()
        hist = k.new_history(n)
        k(delta, normal, v, wi, wj, hist, 1e-6)  # warm-up
        times = []
        for _ in range(repeat):
            t0 = time.perf_counter()
            k(delta, normal, v, wi, wj, hist, 1e-6)
            times.append(time.perf_counter() - t0)
        rows.append((name, 1e9 * min(times) / n, "+".join(k.features)))
    for name, model in combos:
        if model.tangential != "history" or model.rolling or model.cohesion:
            continue
        k = model.kernel(backend="numba")
        hist = k.new_history(n)
        k(delta, normal, v, wi, wj, hist, 1e-6)  # compile and warm up
        times = []
        for _ in range(repeat):
            t0 = time.perf_counter()
            k(delta, normal, v, wi, wj, hist, 1e-6)
            times.append(time.perf_counter() - t0)
        rows.append((f"{name}, numba fused loop", 1e9 * min(times) / n, "+".join(k.features)))
    # a kernel that does not skip: everything on, unused coefficients zero (mu_r = 0, k = 0)
    full = Hertz(
        rolling="epsd",
        cohesion="sjkr",
        **{**mat, "rolling_friction": 0.0, "cohesion_energy_density": 0.0},
    ).kernel()
    hist = full.new_history(n)
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        full(delta, normal, v, wi, wj, hist, 1e-6)
        times.append(time.perf_counter() - t0)
    rows.append(
        (
            "all features on, unused ones zeroed (no skipping), for a tangential-only scene",
            1e9 * min(times) / n,
            "+".join(full.features),
        )
    )
    return rows


def throughput(batch: int, repeat: int):
    from granxr.simulation.contact import Hertz, Hooke, collide

    rows = []
    v0 = xr.DataArray(np.linspace(0.5, 2.0, batch), dims="v0")
    phase = xr.DataArray(np.random.default_rng(2).random(batch), dims="v0")
    setups = [
        ("Hertz head-on, N=20, liggghts", Hertz(restitution=0.5, **BASE), {}),
        ("Hooke head-on, N=20, liggghts", Hooke(restitution=0.5, **BASE), {}),
        ("Hertz head-on, N=20, rk4", Hertz(restitution=0.5, **BASE), {"integrator": "rk4"}),
        (
            "Hertz oblique 30° + tangential history, N=20",
            Hertz(**{**BASE, "tangential": "history"}),
            {"angle": 0.5236},
        ),
        (
            "Hertz oblique 30° + tangential history, N=20, numba fused kernel",
            Hertz(**{**BASE, "tangential": "history"}),
            {"angle": 0.5236, "backend": "numba"},
        ),
    ]
    for name, model, kw in setups:
        collide(model, v0[:100], phase=phase[:100], steps_per_contact=20, progress=False, **kw)
        times = []
        for _ in range(repeat):
            t0 = time.perf_counter()
            collide(model, v0, phase=phase, steps_per_contact=20, progress=False, **kw)
            times.append(time.perf_counter() - t0)
        rows.append((name, batch / min(times)))
    return rows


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


def granxr_reference_rows():
    """granxr's wall-contact outcomes for PyGran's set-up (m* = m, R* = R, LIGGGHTS laws)."""
    from granxr.simulation.contact import Hertz, Hooke, ThorntonNing, collide

    rows = {}
    for name, model in (
        ("SpringDashpot", Hooke(restitution=0.5, **BASE)),
        ("HertzMindlin", Hertz(restitution=0.5, **BASE)),
        ("ThorntonNing", ThorntonNing(yield_stress=2e6, **BASE)),
    ):
        t0 = time.perf_counter()
        out = collide(model, 1.0, wall=True, integrator="adaptive")
        t_ad = time.perf_counter() - t0
        collide(model, 1.0, wall=True, steps_per_contact=100)
        t0 = time.perf_counter()
        vv = collide(model, 1.0, wall=True, steps_per_contact=100)
        rows[name] = (
            float(out.restitution),
            float(out.contact_time),
            t_ad,
            float(vv.restitution),
            time.perf_counter() - t0,
        )
    return rows


def render(args, rows, steps, orders, kernels, thr, pyg, grx, pngs):
    lines = [
        SECTION,
        "",
        f"Two-sphere collisions (E = 1e8 Pa, ν = 0.3, R = 1 mm, ρ = 2500, v = 1 m/s), "
        f"{args.phases} random contact-onset phases per point; measured while other jobs ran "
        f"on the machine (2 cores, Python {platform.python_version()}, numpy {np.__version__}); "
        "times are minima of repeats.",
        "",
        "```",
        "python benchmarks/bench_contact.py " + " ".join(sys.argv[1:]),
        "```",
        "",
        "Work-precision diagrams: " + ", ".join(f"`docs/_static/{p.name}`" for p in pngs) + ".",
        "",
        "**Steps per contact for an RMS COR error of 1e-2 / 1e-3 / 1e-4** "
        "(observed order of the RMS COR error for N = 20…1280 in brackets; "
        "rk4 costs 4 force evaluations per step):",
        "",
        "| case | liggghts (velocity Verlet) | predicted velocity | rk4 |",
        "|---|---|---|---|",
    ]
    for case in dict.fromkeys(r["case"] for r in rows):
        cells = []
        for integ in INTEGRATORS:
            o = orders.get((case, integ))
            cells.append(" / ".join(steps[(case, integ)]) + (f" ({o:.2f})" if o else ""))
        lines.append(f"| {case} | " + " | ".join(cells) + " |")
    lines += ["", "Adaptive reference (DOP853, events), Hertz e = 0.5: "]
    ad = [r for r in rows if r["case"] == "Hertz e=0.5" and r["integrator"] == "adaptive"]
    lines += ["", "| rtol | nfev | COR error | wall [ms] |", "|---|---|---|---|"]
    for r in ad:
        lines.append(
            f"| {r['N']:.0e} | {int(r['evals'])} | {r['restitution_rms']:.1e} | "
            f"{1e3 * r['wall_s']:.1f} |"
        )
    base = next(t for name, t, _ in kernels if name == "Hertz + tangential history")
    lines += [
        "",
        f"**Kernel cost per contact** ({args.contacts:.0e} random contacts, numpy):",
        "",
        "| kernel | features | ns/contact | ratio to Hertz + tangential |",
        "|---|---|---|---|",
    ]
    for name, t, feats in kernels:
        lines.append(f"| {name} | {feats} | {t:.1f} | {t / base:.2f} |")
    lines += [
        "",
        f"**Batch throughput** of `collide` ({args.batch:.0e} collisions in one call, one core):",
        "",
        "| set-up | collisions/s |",
        "|---|---|",
    ]
    for name, rate in thr:
        lines.append(f"| {name} | {rate:,.0f} |")
    lines += [
        "",
        "**PyGran** (sphere-wall, e = 0.5, v = 1 m/s; closed forms: Hooke t_c "
        "from the LSD solution, e = 0.5 for Hertz with LIGGGHTS damping):",
        "",
        "| model | PyGran e | PyGran t_c [s] | PyGran s/collision | granxr adaptive e | "
        "granxr t_c [s] | granxr adaptive s | granxr N=100 e | granxr N=100 s |",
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
            f"{g[2]:.3f} | {g[3]:.5f} | {g[4]:.4f} |"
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


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--phases", type=int, default=200)
    parser.add_argument("--contacts", type=int, default=1_000_000)
    parser.add_argument("--batch", type=int, default=100_000)
    parser.add_argument("--repeat", type=int, default=5)
    parser.add_argument("--pygran-python", default=os.environ.get("GRANXR_PYGRAN_PYTHON"))
    parser.add_argument("--update-readme", action="store_true")
    parser.add_argument("--json", type=Path, help="also write the raw rows here")
    args = parser.parse_args(argv)
    rows = work_precision(args.phases)
    steps = steps_to_accuracy(rows)
    orders = observed_orders(rows)
    pngs = plot(rows, STATIC)
    kernels = kernel_costs(args.contacts, args.repeat)
    thr = throughput(args.batch, max(2, args.repeat // 2))
    pyg = pygran(args.pygran_python)
    grx = granxr_reference_rows()
    table = render(args, rows, steps, orders, kernels, thr, pyg, grx, pngs)
    sys.stdout.write(table)
    if args.json:
        args.json.write_text(json.dumps(rows, indent=1))
    if args.update_readme:
        update_readme(table)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
