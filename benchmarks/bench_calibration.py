"""Calibration: runs needed by calibrate (GP surrogate, sequential importance resampling) to
reach an accuracy, against a full grid sweep reaching the same accuracy.

The forward model is the closed form of :mod:`granxr.simulation.calibration_synthetic`
(angle of repose ``38 (1 - exp(-mu / 0.25))`` degrees, noise 0.8 degree per run), the target
the angle at friction 0.4 (sigma 0.5 degree), the prior friction in (0.05, 1.0), 3 seeds per
parameter set. "Runs needed" is the number of runs after which the estimate stays within
``--tol`` of 0.4 for every later iteration, up to the budget (whether the last credible
interval holds 0.4 is shown beside it). The grid sweep runs ``n`` evenly spaced frictions x
3 seeds and inverts the linear interpolation of the mean angles; its runs needed is the
smallest ``3 n`` from which every
larger grid (up to 40 points) is within ``--tol``. Medians over ``--replicates`` noise
realisations. Wall time is granxr's own time per calibration (fitting and choosing, no
LIGGGHTS: the forward model is free), the figure that adds to the runs' time.

Usage::

    python benchmarks/bench_calibration.py [--replicates 5] [--tol 0.03] [--update-readme]
"""

from __future__ import annotations

import argparse
import math
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import _harness  # noqa: E402  (the benchmarks' shared timing and README helpers)

from granxr.simulation.calibration import calibrate  # noqa: E402
from granxr.simulation.calibration_synthetic import (  # noqa: E402
    repose_angle,
    synthetic_model,
    synthetic_sweep,
)
from granxr.simulation.scene import example_scene  # noqa: E402

FRICTION = "species[0].material.friction"
TRUTH, LOW, HIGH, SEEDS = 0.4, 0.05, 1.0, (1, 2, 3)


def _stays_within(runs, ok) -> float:
    """The first number of runs after which ``ok`` holds to the end (NaN if never)."""
    for i in range(len(ok)):
        if all(ok[i:]):
            return float(runs[i])
    return math.inf


def calibration_runs(method: str, replicate: int, budget: int, tol: float):
    model = synthetic_model()

    def noisy(values, seed):  # one noise realisation per replicate
        return model(values, (seed, replicate))

    target = {"angle": (float(repose_angle(TRUTH)), 0.5)}
    with tempfile.TemporaryDirectory() as root:
        t0 = time.perf_counter()
        fit = calibrate(example_scene(), {FRICTION: (LOW, HIGH)}, target, None, seeds=SEEDS,
                        budget=budget, batch=2, method=method, random_state=replicate,
                        root=root, run_sweep=synthetic_sweep(noisy), progress=False)  # fmt: skip
        wall = time.perf_counter() - t0
    p = fit.sel(parameter="friction")
    ok = [abs(e - TRUTH) <= tol for e in p.estimate.values]
    covered = bool(p.lower[-1] <= TRUTH <= p.upper[-1])
    return _stays_within(fit.runs.values, ok), wall, covered


def grid_runs(replicate: int, tol: float, max_points: int = 40) -> float:
    model = synthetic_model()
    target = float(repose_angle(TRUTH))
    fine = np.linspace(LOW, HIGH, 20001)
    ok = []
    sizes = list(range(3, max_points + 1))
    for n in sizes:
        grid = np.linspace(LOW, HIGH, n)
        means = [np.mean([model({FRICTION: float(g)}, (s, replicate))["angle"] for s in SEEDS])
                 for g in grid]  # fmt: skip
        curve = np.interp(fine, grid, means)
        estimate = fine[np.argmin(np.abs(curve - target))]
        ok.append(abs(estimate - TRUTH) <= tol)
    return _stays_within([len(SEEDS) * n for n in sizes], ok)


def _label(n: float, limit: int) -> str:
    return f"{n:.0f}" if math.isfinite(n) else f"> {limit}"


def _shown(values) -> str:
    return ", ".join(f"{n:.0f}" if math.isfinite(n) else "-" for n in values)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--replicates", type=int, default=5)
    parser.add_argument("--tol", type=float, default=0.03)
    parser.add_argument("--budget", type=int, default=90)
    parser.add_argument("--update-readme", action="store_true")
    args = parser.parse_args(argv)

    grid = [grid_runs(r, args.tol) for r in range(args.replicates)]
    grid_median = statistics.median(grid)
    lines = ["| method | runs needed (median) | per replicate | grid runs / method runs "
             "| granxr s per calibration | final interval holds 0.4 |",
             "|---|---|---|---|---|---|"]  # fmt: skip
    for method in ("gp", "smc"):
        results = [calibration_runs(method, r, args.budget, args.tol)
                   for r in range(args.replicates)]  # fmt: skip
        needed = [r[0] for r in results]
        median = statistics.median(needed)
        ratio = f"{grid_median / median:.1f}" if math.isfinite(median) else "-"
        wall = statistics.median(r[1] for r in results)
        covered = sum(r[2] for r in results)
        lines.append(
            f"| calibrate method={method!r} | {_label(median, args.budget)} | "
            f"{_shown(needed)} | {ratio} | {wall:.1f} | {covered}/{len(results)} |"
        )
    lines.append(
        f"| full grid sweep (3 seeds per point) | {_label(grid_median, 120)} | "
        f"{_shown(grid)} | 1.0 | - | - |"
    )
    table = "\n".join(lines)
    print(table)
    if args.update_readme:
        header = "## Calibration"
        note = (
            f"{header}\n\nSynthetic forward model (no LIGGGHTS), tolerance {args.tol} in "
            f"friction, {args.replicates} noise realisations, budget {args.budget} runs, "
            f"measured while other jobs ran on the machine (2 cores, {os.cpu_count()} logical "
            f"CPUs, Python {sys.version.split()[0]}). '-' = not reached within the budget "
            "(or the 40-point grid). The ratio is grid runs over calibration runs (medians). "
            "Real LIGGGHTS heaps: the section 'Calibration on a real LIGGGHTS heap' "
            "(benchmarks/bench_calibration_real.py).\n\n"
            f"```\npython benchmarks/bench_calibration.py --replicates {args.replicates} "
            f"--tol {args.tol} --budget {args.budget} --update-readme\n```\n\n{table}\n"
        )
        _harness.update_readme(header, note)
    return 0


if __name__ == "__main__":
    sys.exit(main())
