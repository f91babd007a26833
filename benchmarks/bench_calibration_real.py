"""Calibration on real LIGGGHTS heaps: runs calibrate (GP) needs against a full grid sweep
reaching the same accuracy, and its wall time on 2 workers against 1.

The scene is :func:`granxr.simulation.calibration_scenes.heap_scene` (180 glass grains, the
validation test's heap, about 1 s of one core per run). A target is the mean angle of repose
of ``--target-seeds`` heaps poured at a known friction (``--truths``: 0.4, and 0.2 where
the heap is more sensitive) with seeds 101, 102, ..., with the standard error of that mean
as its sigma; the prior is friction in (0.05, 1.0).

- ``calibrate`` (``method="gp"``, 3 seeds per set, 4 initial sets, 2 per iteration) runs up to
  ``--budget`` runs, once per replicate and target (replicate ``r`` uses seeds ``3r+1..3r+3``
  and ``random_state=r``).
- The grid sweep runs the finest grid (``--grid`` evenly spaced frictions x the same 3 seeds)
  once per replicate, shared by every target; every coarser grid that is a subset of it
  (every k-th point) is evaluated from those runs. A grid's posterior is the linear
  interpolation of its seed mean angles under the same Gaussian likelihood as calibrate's
  (variance sigma**2 + the pooled seed spread**2) on the uniform prior.
- Accuracy, two criteria: the estimate (posterior mean) within ``tol`` of the known friction;
  and the estimate and both 95 % bounds within ``tol`` of the reference posterior (the
  finest grid with every replicate's seeds pooled), which is what a calibration can reach
  when the heap cannot tell frictions apart. Runs needed = the runs after which the
  criterion holds for every later iteration (GP) or every larger subgrid (grid).
- Wall time: replicate 0's calibration of the first target runs with ``workers=2`` (local
  processes, 2 LIGGGHTS runs at a time) and again from scratch with ``workers=1``; the load
  average of the machine is recorded beside each.

CPU: replicates x 3 x grid + targets x (target seeds + replicates x budget) + budget runs
of about 0.5 s of CPU; the defaults (375 + 2 x 306 + 60 = 1047 runs) take about 8-10 CPU
minutes, well under the 30 the benchmark may take.

Usage::

    nice -n 5 python benchmarks/bench_calibration_real.py [--replicates 5] [--budget 60] \
        [--grid 25] [--truths 0.4 0.2] [--tol 0.05 0.1] [--root DIR] [--update-readme]
"""

from __future__ import annotations

import argparse
import math
import os
import resource
import shutil
import statistics
import sys
import tempfile
import time
import warnings
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import _harness  # noqa: E402  (the benchmarks' shared timing and README helpers)

from granxr.simulation import observables, sweep  # noqa: E402
from granxr.simulation.calibration import calibrate, weighted_quantile  # noqa: E402
from granxr.simulation.calibration_scenes import HEAP_CENTER, heap_scene  # noqa: E402

FRICTION = "species[0].material.friction"
TRUTH, LOW, HIGH = 0.4, 0.05, 1.0
ANGLE = {"angle": observables.angle_of_repose(center=HEAP_CENTER)}


def _seeds(replicate: int) -> tuple[int, ...]:
    return tuple(3 * replicate + k for k in (1, 2, 3))


def _stays_within(runs, ok) -> float:
    """The first number of runs after which ``ok`` holds to the end (inf if never)."""
    for i in range(len(ok)):
        if all(ok[i:]):
            return float(runs[i])
    return math.inf


def _cpu_minutes() -> float:
    own = resource.getrusage(resource.RUSAGE_SELF)
    kids = resource.getrusage(resource.RUSAGE_CHILDREN)
    return (own.ru_utime + own.ru_stime + kids.ru_utime + kids.ru_stime) / 60


def _load() -> str:
    return "/".join(f"{x:.1f}" for x in os.getloadavg())


def make_target(root: Path, n_seeds: int, truth: float) -> tuple[float, float, np.ndarray]:
    seeds = [101 + k for k in range(n_seeds)]
    tree = sweep(heap_scene(), {FRICTION: [truth] * n_seeds, "seed": seeds}, mode="zip",
                 root=root, analyze=observables.analyzer(ANGLE), workers=2,
                 progress=False)  # fmt: skip
    angles = tree["final"].angle.values
    if not (np.isin(tree.ds.status.values, ["ok", "cached"]).all() and np.isfinite(angles).all()):
        raise RuntimeError(f"target runs failed: {tree.ds.status.values}, {tree.ds.error.values}")
    return float(angles.mean()), float(angles.std(ddof=1) / math.sqrt(n_seeds)), angles


def run_calibration(root: Path, target, replicate: int, budget: int, workers: int):
    load0, t0 = _load(), time.perf_counter()
    fit = calibrate(heap_scene(), {FRICTION: (LOW, HIGH)}, {"angle": target}, ANGLE,
                    seeds=_seeds(replicate), budget=budget, batch=2, initial=4,
                    random_state=replicate, root=root, workers=workers,
                    progress=False)  # fmt: skip
    return fit, time.perf_counter() - t0, load0, _load()


def run_grid(root: Path, replicate: int, n: int):
    grid = np.round(np.linspace(LOW, HIGH, n), 6)
    seeds = _seeds(replicate)
    tree = sweep(heap_scene(), {FRICTION: [float(g) for g in grid for _ in seeds],
                                "seed": list(seeds) * n}, mode="zip", root=root,
                 analyze=observables.analyzer(ANGLE), workers=2, progress=False)  # fmt: skip
    ok = np.isin(tree.ds.status.values, ["ok", "cached"])
    angles = np.where(ok, tree["final"].angle.values, np.nan).reshape(n, len(seeds))
    return grid, angles


def grid_posterior(grid, angles, target, sigma):
    """The posterior from a grid: the linear interpolation of the seed mean angles, a
    Gaussian likelihood with variance ``sigma**2 + noise**2`` (noise: the spread across seeds,
    pooled over the points, as calibrate's model noise) on a uniform prior; returns its mean,
    2.5 % and 97.5 % quantiles."""
    means = np.nanmean(angles, axis=1)
    keep = np.isfinite(means)
    dev = angles[keep] - means[keep, None]
    dof = np.sum(np.isfinite(dev)) - keep.sum()
    noise2 = np.nansum(dev**2) / dof if dof > 0 else 0.0
    fine = np.linspace(LOW, HIGH, 4001)
    curve = np.interp(fine, grid[keep], means[keep])
    w = np.exp(-0.5 * (curve - target) ** 2 / (sigma**2 + noise2))
    w /= w.sum()
    lo, hi = weighted_quantile(fine, w, [0.025, 0.975])
    return np.array([float(fine @ w), lo, hi])


def subgrids(n: int) -> list[slice]:
    """Every k-th point of an ``n``-point grid, coarsest first (the grids that share its runs)."""
    return [slice(None, None, k) for k in range(n - 1, 0, -1) if (n - 1) % k == 0]


def _label(n: float) -> str:
    return f"{n:.0f}" if math.isfinite(n) else "-"


def evaluate(truth, target, fits, grid, grids, tols):
    """The runs-needed rows and the final-posterior rows of one target."""
    mean, sigma = target
    # the reference: the posterior of the finest grid with every replicate's seeds pooled
    reference = grid_posterior(grid, np.hstack(grids), mean, sigma)
    histories = []  # per replicate: (GP runs, GP posteriors, grid runs, grid posteriors)
    for f, angles in zip(fits, grids, strict=True):
        p = f.sel(parameter="friction")
        gp_post = np.stack([p.estimate.values, p.lower.values, p.upper.values], axis=1)
        sub = subgrids(len(grid))
        grid_post = np.array([grid_posterior(grid[s], angles[s], mean, sigma) for s in sub])
        grid_runs = [3 * len(grid[s]) for s in sub]
        histories.append((f.runs.values, gp_post, grid_runs, grid_post))
    criteria = {
        f"estimate within tol of {truth}": lambda post: np.abs(post[:, 0] - truth),
        "estimate and 95 % bounds within tol of the reference": (
            lambda post: np.abs(post - reference).max(axis=1)
        ),
    }
    rows = []
    for label, error in criteria.items():
        for tol in tols:
            gp = [_stays_within(h[0], error(h[1]) <= tol) for h in histories]
            gr = [_stays_within(h[2], error(h[3]) <= tol) for h in histories]
            mg, mr = statistics.median(gp), statistics.median(gr)
            ratio = f"{mr / mg:.1f}" if math.isfinite(mg) and math.isfinite(mr) else "-"
            rows.append(f"| {truth} | {label} | {tol} | {_label(mg)} | "
                        f"{', '.join(map(_label, gp))} | {_label(mr)} | "
                        f"{', '.join(map(_label, gr))} | {ratio} |")  # fmt: skip
    finals = []
    for r, h in enumerate(histories):
        g, q = h[1][-1], h[3][-1]
        finals.append(f"| {truth} | {r} | {g[0]:.2f} [{g[1]:.2f}, {g[2]:.2f}] | "
                      f"{q[0]:.2f} [{q[1]:.2f}, {q[2]:.2f}] |")  # fmt: skip
    finals.append(f"| {truth} | reference (all {3 * len(fits)} seeds pooled) | - | "
                  f"{reference[0]:.2f} [{reference[1]:.2f}, {reference[2]:.2f}] |")  # fmt: skip
    return rows, finals


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--replicates", type=int, default=5)
    parser.add_argument("--budget", type=int, default=60)
    parser.add_argument("--grid", type=int, default=25, help="points of the finest grid")
    parser.add_argument("--target-seeds", type=int, default=6)
    parser.add_argument(
        "--truths",
        type=float,
        nargs="+",
        default=[TRUTH, 0.2],
        help="frictions the targets are made with (the first is timed)",
    )
    parser.add_argument("--tol", type=float, nargs="+", default=[0.05, 0.1])
    parser.add_argument(
        "--root",
        type=Path,
        default=None,
        help="keep the runs here, and reuse them when run again (default: a "
        "temporary directory); the timed calibrations always rerun",
    )
    parser.add_argument("--update-readme", action="store_true")
    args = parser.parse_args(argv)  # fmt: skip
    if shutil.which("liggghts") is None:
        parser.error("needs the liggghts executable on PATH")

    tmp = None
    if args.root is None:
        tmp = tempfile.TemporaryDirectory(prefix="granxr-bench-cal-")
        root = Path(tmp.name)
    else:
        root = args.root.absolute()
    start_load, t_start = _load(), time.perf_counter()
    rows, finals, targets, walls = [], [], [], {}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # grains lost over the open top are reported per run
        grids = []
        for r in range(args.replicates):
            grid, angles = run_grid(root / f"grid-{r}", r, args.grid)
            grids.append(angles)
        for k, truth in enumerate(args.truths):
            tag = "" if k == 0 else f"-mu{truth}"
            mean, sigma, angles = make_target(root / f"target{tag}", args.target_seeds, truth)
            targets.append((truth, mean, sigma, angles))
            fits = []
            for r in range(args.replicates):
                timed = (2, 1) if k == 0 and r == 0 else (2,)
                for w in timed:
                    folder = root / (f"gp{tag}-{r}" if w == 2 else f"gp{tag}-{r}-1worker")
                    if len(timed) > 1:  # the timed calibrations start from scratch
                        shutil.rmtree(folder, ignore_errors=True)
                    fit, wall, l0, l1 = run_calibration(folder, (mean, sigma), r, args.budget, w)
                    if w == 2:
                        fits.append(fit)
                    else:
                        same = np.allclose(fit.estimate.values, fits[0].estimate.values)
                    if len(timed) > 1:
                        walls[w] = (wall, l0, l1, int(fit.runs[-1]))
            new_rows, new_finals = evaluate(truth, (mean, sigma), fits, grid, grids, args.tol)
            rows += new_rows
            finals += new_finals
    cpu = _cpu_minutes()
    total_wall = time.perf_counter() - t_start

    table = "\n".join(
        ["| target made at friction | accuracy | tol | GP runs needed (median) "
         "| GP per replicate | grid runs needed (median) | grid per replicate | grid / GP |",
         "|---|---|---|---|---|---|---|---|", *rows]
    )  # fmt: skip
    finals = "\n".join(
        ["| target made at friction | replicate | GP after its budget: estimate [95 % interval] "
         f"| finest grid ({len(grid)} points x 3 seeds) |", "|---|---|---|---|", *finals]
    )  # fmt: skip
    w2, w1 = walls[2], walls[1]
    timing = (
        f"| calibration of replicate 0 (target at {args.truths[0]}) | LIGGGHTS runs "
        "| wall time, s | load average before (1/5/15 min) | after |\n|---|---|---|---|---|\n"
        f"| workers=1 | {w1[3]} | {w1[0]:.0f} | {w1[1]} | {w1[2]} |\n"
        f"| workers=2 | {w2[3]} | {w2[0]:.0f} | {w2[1]} | {w2[2]} |\n\n"
        f"Speed-up on 2 workers: **{w1[0] / w2[0]:.2f}x** (same estimates with 1 and 2 "
        f"workers: {'yes' if same else 'no'})."
    )
    made = "; ".join(
        f"friction {t}: {m:.2f} deg, sigma {s:.2f} ({', '.join(f'{a:.1f}' for a in angles)})"
        for t, m, s, angles in targets
    )
    summary = (
        f"Targets (mean and standard error of {args.target_seeds} heaps, seeds 101 on): "
        f"{made}. {args.replicates} replicates (seeds 3r+1..3r+3), GP budget {args.budget} "
        f"runs, finest grid {args.grid} points x 3 seeds, shared by every target. This "
        f"invocation: {total_wall / 60:.1f} min wall, {cpu:.1f} CPU min (this process and its "
        f"LIGGGHTS children; runs reused from --root cost nothing), load average "
        f"{start_load} at the start, {_load()} at the end."
    )
    out = f"{summary}\n\n{table}\n\n{finals}\n\n{timing}\n"
    print(out)
    if args.update_readme:
        header = "## Calibration on a real LIGGGHTS heap"
        cmd = (f"nice -n 5 python benchmarks/bench_calibration_real.py --replicates "
               f"{args.replicates} --budget {args.budget} --grid {args.grid} --target-seeds "
               f"{args.target_seeds} --truths {' '.join(map(str, args.truths))} "
               f"--tol {' '.join(map(str, args.tol))} --update-readme")  # fmt: skip
        note = (
            f"{header}\n\n`heap_scene()` (180 glass grains, the validation test's heap), "
            "friction calibrated with `calibrate(method='gp')` from (0.05, 1.0) to the angle "
            "of repose made at a known friction with other seeds, against a full grid sweep "
            "whose coarser grids are subsets of the finest (definitions in the script's "
            "docstring). Runs needed = runs after which the criterion holds to the end; "
            "'-' = not reached (within the budget, or the finest grid). Measured on a shared "
            f"machine (2 cores, {os.cpu_count()} logical CPUs, Python "
            f"{sys.version.split()[0]}): wall times are noisy, compare them within the run "
            f"and beside the load average.\n\n```\n{cmd}\n```\n\n{out}"
        )
        _harness.update_readme(header, note)
    if tmp is not None:
        tmp.cleanup()
    return 0


if __name__ == "__main__":
    sys.exit(main())
