"""Structure and imaging benchmark: RDF against freud and PyGran, slice images against PyGran.

Run (peers are optional; a peer that is missing or fails is reported in the table)::

    python benchmarks/bench_analysis_structure.py --repeat 5 [--update-readme]

RDF: one frame of an ideal gas (uniform random points) in a periodic unit cube,
100 bins up to the distance holding ~50 neighbours. granxr: ``rdf`` (cell
list, minimum image); freud: ``freud.density.RDF`` (same box, periodic);
PyGran 1.4: ``Particles.computeRDF`` (no periodicity: interior reference
particles, O(N_ref * N) numpy). Accuracy column: mean |g - 1| over the upper
80 % of r (an ideal gas has g = 1).

Slices: plane section z = 0.5 of random spheres (radius R) in a unit cube,
R/10 pixels. granxr: ``slice_image`` (scanline fill); PyGran 1.4:
``imaging.slice`` (per-pixel Python loops; PIL image written to a temporary
file). PyGran 1.4's ``slice`` raises ``ValueError`` out of the box
(``Particles.translate(("x", v))`` against its own 3-tuple signature); the
benchmark adds a one-line shim that forwards that call to the documented
form, and says so in the table.

Work–precision: non-overlapping spheres (random sequential addition), plane
sections at three heights; area-fraction error against the exact value
(sum of pi rho^2) as a function of pixels per radius, with run time.

Timings are medians of ``--repeat`` runs after one warm-up run (numba JIT
and imports excluded), measured while other jobs ran on the machine.
"""

from __future__ import annotations

import argparse
import platform
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import xarray as xr

from granxr.analysis.imaging import slice_image, solid_fraction_exact
from granxr.analysis.structure import rdf

sys.path.insert(0, str(Path(__file__).resolve().parent))
import _harness  # noqa: E402  (the benchmarks' shared timing and README helpers)

HERE = Path(__file__).parent


def timed(func, repeat):
    func()  # warm-up (JIT, imports, caches)
    times = []
    out = None
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = func()
        times.append(time.perf_counter() - t0)
    return statistics.median(times), out


def frame(points, radius, boundary):
    dims = ("frame", "particle")
    n = len(points)
    return xr.Dataset(
        {a: (dims, points[None, :, k]) for k, a in enumerate("xyz")}
        | {
            "radius": (dims, np.broadcast_to(radius, (1, n)).copy()),
            "box_lo": (("frame", "spatial"), [[0.0, 0.0, 0.0]]),
            "box_hi": (("frame", "spatial"), [[1.0, 1.0, 1.0]]),
        },
        coords={"particle": np.arange(1, n + 1), "frame": [0]},
        attrs={"boundary": boundary},
    )


def pygran_particles(points, radius):
    from pygran_analysis.core import Particles

    n = len(points)
    data = {
        "x": points[:, 0].copy(),
        "y": points[:, 1].copy(),
        "z": points[:, 2].copy(),
        "radius": np.broadcast_to(radius, n).astype(float).copy(),
        "id": np.arange(1, n + 1),
        "type": np.ones(n),
    }
    return Particles(data=data, units="si")


def shim_pygran_translate():
    from pygran_analysis.core import Particles

    original = Particles.translate
    if getattr(original, "_granxr_shim", False):
        return

    def translate(self, value, attr=("x", "y", "z")):
        if len(value) == 2 and isinstance(value[0], str):  # imaging.slice's call form
            return original(self, (value[1],), attr=(value[0],))
        return original(self, value, attr)

    translate._granxr_shim = True
    Particles.translate = translate


def ideal_gas_error(g, r, r_max):
    use = r > 0.2 * r_max
    return float(np.mean(np.abs(np.asarray(g)[use] - 1.0)))


def bench_rdf(sizes, repeat, pygran_max):
    rows = []
    for n in sizes:
        rows += _bench_rdf_one(n, repeat, pygran_max)
    return rows


def _bench_rdf_one(n, repeat, pygran_max):
    rows = []
    rng = np.random.default_rng(n)
    pts = rng.random((n, 3))
    r_max = (50 * 3 / (4 * np.pi * n)) ** (1 / 3)
    ds = frame(pts, 0.0, "pp pp pp")
    t, g = timed(lambda ds=ds, r_max=r_max: rdf(ds, r_max=r_max, bins=100).values[0], repeat)
    centres = 0.5 * (np.linspace(0, r_max, 101)[1:] + np.linspace(0, r_max, 101)[:-1])
    rows.append(("granxr", n, t, ideal_gas_error(g, centres, r_max), ""))
    base = t
    try:
        import freud

        box = freud.box.Box.cube(1.0)
        centred = (pts - 0.5).astype(np.float32)
        calc = freud.density.RDF(bins=100, r_max=r_max)

        def run_freud(calc=calc, box=box, centred=centred):
            calc.compute(system=(box, centred), reset=True)
            return np.array(calc.rdf)

        t, g = timed(run_freud, repeat)
        rows.append(
            (
                f"freud {freud.__version__}",
                n,
                t,
                ideal_gas_error(g, np.array(calc.bin_centers), r_max),
                "",
            )
        )
    except Exception as exc:  # noqa: BLE001 - a failing peer is reported, not fatal
        rows.append(("freud", n, np.nan, np.nan, f"fails: {type(exc).__name__}: {exc}"))
    if n <= pygran_max:
        try:
            import contextlib
            import io

            particles = pygran_particles(pts, 0.0)

            def run_pygran(particles=particles, r_max=r_max):
                with contextlib.redirect_stdout(io.StringIO()):  # it prints
                    return particles.computeRDF(rMax=r_max, npts=100, center=False)

            t, (g, radii, _) = timed(run_pygran, max(1, repeat // 2))
            rows.append(
                (
                    "PyGran 1.4 computeRDF",
                    n,
                    t,
                    ideal_gas_error(g, radii, r_max),
                    "non-periodic, interior references",
                )
            )
        except Exception as exc:  # noqa: BLE001
            rows.append(("PyGran 1.4", n, np.nan, np.nan, f"fails: {type(exc).__name__}: {exc}"))
    else:
        rows.append(
            (
                "PyGran 1.4 computeRDF",
                n,
                np.nan,
                np.nan,
                f"not run (O(N^2) numpy; > {pygran_max} particles)",
            )
        )
    return [(*row, base) for row in rows]


def bench_slices(cases, repeat):
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for n, radius in cases:
            rng = np.random.default_rng(n)
            pts = rng.random((n, 3))
            h = radius / 10
            ds = frame(pts, radius, "ff ff ff")
            t, img = timed(
                lambda ds=ds, h=h: slice_image(ds.isel(frame=0), 0.5, 0.5, resolution=h).values,
                repeat,
            )
            base = t
            ours = float(img.mean())
            rows.append(("granxr slice_image", n, img.shape[0], t, ours, "", base))
            try:
                from PIL import Image
                from pygran_analysis import imaging

                shim_pygran_translate()
                particles = pygran_particles(pts, radius)
                size = img.shape[0]
                out = str(Path(tmp) / "pygran.png")

                def run_pygran(particles=particles, h=h, size=size, out=out):
                    imaging.slice(particles, 0.5, 0.5, "z", resol=h, size=(size, size), output=out)
                    return np.array(Image.open(out))

                t, pic = timed(run_pygran, max(1, repeat // 2))
                theirs = float((np.asarray(pic)[..., 0] > 0).mean())
                rows.append(
                    (
                        "PyGran 1.4 imaging.slice (shim)",
                        n,
                        size,
                        t,
                        theirs,
                        "needs the translate shim",
                        base,
                    )
                )
            except Exception as exc:  # noqa: BLE001
                rows.append(
                    (
                        "PyGran 1.4 imaging.slice",
                        n,
                        img.shape[0],
                        np.nan,
                        np.nan,
                        f"fails: {type(exc).__name__}: {exc}",
                        base,
                    )
                )
    return rows


def random_packing(n, radius, seed=0):
    rng = np.random.default_rng(seed)
    pts = np.empty((0, 3))
    while len(pts) < n:
        p = rng.uniform(radius, 1 - radius, 3)
        if not len(pts) or np.min(np.sum((pts - p) ** 2, axis=1)) >= (2 * radius) ** 2:
            pts = np.vstack([pts, p])
    return pts


def work_precision(repeat):
    radius = 0.04
    pts = random_packing(800, radius)
    ds = frame(pts, radius, "ff ff ff").isel(frame=0)
    planes = (0.3, 0.5, 0.7)
    exact = [solid_fraction_exact(ds, z, z, extent=[(0, 1), (0, 1)]) for z in planes]
    rows = []
    for per_radius in (2, 4, 8, 16, 32, 64):
        h = radius / per_radius
        errors, times = [], []
        for z, ex in zip(planes, exact, strict=True):
            t, img = timed(lambda z=z, h=h: slice_image(ds, z, z, resolution=h).values, repeat)
            errors.append(abs(float(img.mean()) - ex) / ex)
            times.append(t)
        rows.append(
            (
                per_radius,
                h,
                int(round(1 / h)),
                max(errors),
                float(np.mean(errors)),
                float(np.median(times)),
            )
        )
    return rows, exact


def markdown(rdf_rows, slice_rows, wp_rows, exact, command):
    out = [
        f"Measured while other jobs ran on the machine (2 cores, Python "
        f"{platform.python_version()}, numpy {np.__version__}); medians after a warm-up run.",
        "",
        "```",
        command,
        "```",
        "",
        "**RDF** (one frame, ideal gas in a periodic unit cube, 100 bins, ~50 neighbours "
        "within r_max). Speed-up = peer time / granxr time.",
        "",
        "| N | code | ms | speed-up of granxr | mean abs(g - 1) | note |",
        "|---|---|---|---|---|---|",
    ]
    for code, n, t, err, note, base in rdf_rows:
        ms = "" if np.isnan(t) else f"{t * 1e3:.1f}"
        ratio = "" if np.isnan(t) else f"{t / base:.1f}x"
        e = "" if np.isnan(err) else f"{err:.3f}"
        out.append(f"| {n} | {code} | {ms} | {ratio} | {e} | {note} |")
    out += [
        "",
        "**Slice images** (plane z = 0.5 of random spheres of radius R in a unit cube, "
        "pixel R/10).",
        "",
        "| N | code | pixels | ms | speed-up of granxr | solid fraction | note |",
        "|---|---|---|---|---|---|---|",
    ]
    for code, n, px, t, frac, note, base in slice_rows:
        ms = "" if np.isnan(t) else f"{t * 1e3:.1f}"
        ratio = "" if np.isnan(t) else f"{t / base:.0f}x"
        f = "" if np.isnan(frac) else f"{frac:.4f}"
        out.append(f"| {n} | {code} | {px}x{px} | {ms} | {ratio} | {f} | {note} |")
    out += [
        "",
        "**Work–precision of slice_image** (800 non-overlapping spheres, R = 0.04, "
        "plane sections at z = 0.3, 0.5, 0.7 of a unit cube; exact solid area fractions "
        + ", ".join(f"{e:.4f}" for e in exact)
        + ").",
        "",
        "| pixels per radius | pixel size | image side (px) | max rel. error | "
        "mean rel. error | ms per image |",
        "|---|---|---|---|---|---|",
    ]
    for per, h, side, emax, emean, t in wp_rows:
        out.append(f"| {per} | {h:.4g} | {side} | {emax:.2e} | {emean:.2e} | {t * 1e3:.1f} |")
    return "\n".join(out) + "\n"


def update_readme(text):
    heading = "## Structure and imaging"
    _harness.update_readme(heading, f"{heading}\n\n{text}")


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=5)
    parser.add_argument("--rdf-sizes", type=int, nargs="+", default=[10_000, 100_000])
    parser.add_argument(
        "--pygran-max", type=int, default=20_000, help="largest N for PyGran's O(N^2) RDF"
    )
    parser.add_argument("--update-readme", action="store_true")
    args = parser.parse_args(argv)
    command = "python benchmarks/bench_analysis_structure.py " + " ".join(
        a for a in (argv if argv is not None else sys.argv[1:])
    )
    rdf_rows = bench_rdf(args.rdf_sizes, args.repeat, args.pygran_max)
    slice_rows = bench_slices([(20_000, 0.01), (200_000, 0.005)], args.repeat)
    wp_rows, exact = work_precision(args.repeat)
    text = markdown(rdf_rows, slice_rows, wp_rows, exact, command.strip())
    sys.stdout.write(text)
    if args.update_readme:
        update_readme(text)


if __name__ == "__main__":
    main()
