"""Calibration on real LIGGGHTS heaps: runs calibrate (GP) needs against a full grid sweep
reaching the same accuracy, and its wall time on 2 workers against 1.

The scene is :func:`granxr.simulation.calibration_scenes.heap_scene` (180 glass grains, the
validation test's heap, about 1 s of one core per run). The target is the mean angle of
repose of ``--target-seeds`` heaps poured at friction 0.4 (seeds 101, 102, ...), with the
standard error of that mean as its sigma; the prior is friction in (0.05, 1.0).

- ``calibrate`` (``method="gp"``, 3 seeds per set, 4 initial sets, 2 per iteration) runs up to
  ``--budget`` runs, once per replicate (replicate ``r`` uses seeds ``3r+1..3r+3`` and
  ``random_state=r``). Its runs needed for a tolerance is the number of runs after which the
  estimate stays within the tolerance of 0.4 for every later iteration (``-``: not reached
  within the budget).
- The grid sweep runs the finest grid (``--grid`` evenly spaced frictions x the same 3 seeds)
  once per replicate; every coarser grid that is a subset of it (every k-th point) is
  evaluated from those runs. A grid's estimate inverts the linear interpolation of its seed
  mean angles (the friction where it comes closest to the target). Its runs needed is the
  smallest ``3 n`` from which every larger subgrid, up to the finest, is within tolerance.
- Wall time: replicate 0's calibration runs with ``workers=2`` (local processes, 2 LIGGGHTS
  runs at a time) and again from scratch with ``workers=1``; the load average of the machine
  is recorded beside each.

CPU: about (target seeds + replicates x (budget + 3 x grid) + budget) runs of about 1-1.5 s;
the defaults (6 + 4 x (48 + 75) + 48 = 546 runs) take about 12-15 CPU minutes.

Usage::

    nice -n 5 python benchmarks/bench_calibration_real.py [--replicates 4] [--budget 48] \
        [--grid 25] [--tol 0.05 0.1 0.15] [--root DIR] [--update-readme]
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


def make_target(root: Path, n_seeds: int) -> tuple[float, float, np.ndarray]:
    seeds = [101 + k for k in range(n_seeds)]
    tree = sweep(heap_scene(), {FRICTION: [TRUTH] * n_seeds, "seed": seeds}, mode="zip",
                 root=root / "target", analyze=observables.analyzer(ANGLE), workers=2,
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


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--replicates", type=int, default=4)
    parser.add_argument("--budget", type=int, default=48)
    parser.add_argument("--grid", type=int, default=25, help="points of the finest grid")
    parser.add_argument("--target-seeds", type=int, default=6)
    parser.add_argument("--tol", type=float, nargs="+", default=[0.05, 0.1, 0.15])
    parser.add_argument("--root", type=Path, default=None,
                        help="keep the runs here (default: a temporary directory)")  # fmt: skip
    parser.add_argument("--update-readme", action="store_true")
    args = parser.parse_args(argv)
    if shutil.which("liggghts") is None:
        parser.error("needs the liggghts executable on PATH")

    tmp = None
    if args.root is None:
        tmp = tempfile.TemporaryDirectory(prefix="granxr-bench-cal-")
        root = Path(tmp.name)
    else:
        root = args.root.absolute()
    start_load, t_start = _load(), time.perf_counter()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # grains lost over the open top are reported per run
        mean, sigma, target_angles = make_target(root, args.target_seeds)
        target = (mean, sigma)
        fits, grids, walls = [], [], {}
        for r in range(args.replicates):
            for w in (2, 1) if r == 0 else (2,):
                folder = root / (f"gp-{r}" if w == 2 else f"gp-{r}-1worker")
                if r == 0:  # the timed calibrations start from scratch
                    shutil.rmtree(folder, ignore_errors=True)
                fit, wall, l0, l1 = run_calibration(folder, target, r, args.budget, w)
                if w == 2:
                    fits.append(fit)
                else:
                    same = np.allclose(fit.estimate.values, fits[0].estimate.values)
                walls[w] = (wall, l0, l1, int(fit.runs[-1]))
            grid, angles = run_grid(root / f"grid-{r}", r, args.grid)
            grids.append(angles)
    cpu = _cpu_minutes()
    total_wall = time.perf_counter() - t_start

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
        "estimate within tol of 0.4": lambda post: np.abs(post[:, 0] - TRUTH),
        "estimate and 95 % bounds within tol of the reference posterior": (
            lambda post: np.abs(post - reference).max(axis=1)
        ),
    }
    lines = ["| accuracy | tol | GP runs needed (median) | GP per replicate "
             "| grid runs needed (median) | grid per replicate | grid / GP |",
             "|---|---|---|---|---|---|---|"]  # fmt: skip
    for label, error in criteria.items():
        for tol in args.tol:
            gp = [_stays_within(h[0], error(h[1]) <= tol) for h in histories]
            gr = [_stays_within(h[2], error(h[3]) <= tol) for h in histories]
            mg, mr = statistics.median(gp), statistics.median(gr)
            ratio = f"{mr / mg:.1f}" if math.isfinite(mg) and math.isfinite(mr) else "-"
            lines.append(f"| {label} | {tol} | {_label(mg)} | {', '.join(map(_label, gp))} | "
                         f"{_label(mr)} | {', '.join(map(_label, gr))} | {ratio} |")  # fmt: skip
    table = "\n".join(lines)

    fin = ["| replicate | GP after its budget: estimate [95 % interval] "
           f"| finest grid ({len(grid)} points x 3 seeds) |", "|---|---|---|"]  # fmt: skip
    for r, h in enumerate(histories):
        g, q = h[1][-1], h[3][-1]
        fin.append(f"| {r} (seeds {', '.join(map(str, _seeds(r)))}) | {g[0]:.2f} "
                   f"[{g[1]:.2f}, {g[2]:.2f}] | {q[0]:.2f} [{q[1]:.2f}, {q[2]:.2f}] |")  # fmt: skip
    fin.append(f"| reference (all {3 * len(fits)} seeds pooled) | - | {reference[0]:.2f} "
               f"[{reference[1]:.2f}, {reference[2]:.2f}] |")  # fmt: skip
    finals = "\n".join(fin)

    w2, w1 = walls[2], walls[1]
    timing = (
        "| calibration of replicate 0 | LIGGGHTS runs | wall time, s | load average before "
        "(1/5/15 min) | after |\n|---|---|---|---|---|\n"
        f"| workers=1 | {w1[3]} | {w1[0]:.0f} | {w1[1]} | {w1[2]} |\n"
        f"| workers=2 | {w2[3]} | {w2[0]:.0f} | {w2[1]} | {w2[2]} |\n\n"
        f"Speed-up on 2 workers: **{w1[0] / w2[0]:.2f}x** (same estimates with 1 and 2 "
        f"workers: {'yes' if same else 'no'})."
    )
    summary = (
        f"Target: angle {mean:.2f} deg, sigma {sigma:.2f} (mean and standard error of "
        f"{args.target_seeds} heaps at friction 0.4: "
        f"{', '.join(f'{a:.1f}' for a in target_angles)}). {args.replicates} replicates, GP "
        f"budget {args.budget} runs, finest grid {args.grid} points x 3 seeds. Whole "
        f"benchmark: {total_wall / 60:.1f} min wall, {cpu:.1f} CPU min (this process and its "
        f"LIGGGHTS children), load average {start_load} at the start, {_load()} at the end."
    )
    out = f"{summary}\n\n{table}\n\n{finals}\n\n{timing}\n"
    print(out)
    if args.update_readme:
        header = "## Calibration on a real LIGGGHTS heap"
        tols = " ".join(map(str, args.tol))
        cmd = (f"nice -n 5 python benchmarks/bench_calibration_real.py --replicates "
               f"{args.replicates} --budget {args.budget} --grid {args.grid} --target-seeds "
               f"{args.target_seeds} --tol {tols} --update-readme")  # fmt: skip
        note = (
            f"{header}\n\n`heap_scene()` (180 glass grains, the validation test's heap), "
            "friction calibrated with `calibrate(method='gp')` from (0.05, 1.0) to the angle "
            "of repose made at friction 0.4 with other seeds, against a full grid sweep "
            "whose coarser grids are subsets of the finest (see the script's docstring for "
            "the definitions). Runs needed = runs after which the estimate stays within the "
            "tolerance of 0.4; '-' = not reached (within the budget, or the finest grid). "
            f"Measured on a shared machine (2 cores, {os.cpu_count()} logical CPUs, "
            f"Python {sys.version.split()[0]}): wall times are noisy, compare them within "
            f"the run and beside the load average.\n\n```\n{cmd}\n```\n\n{out}"
        )
        _harness.update_readme(header, note)
    if tmp is not None:
        tmp.cleanup()
    return 0


if __name__ == "__main__":
    sys.exit(main())
