"""SLURM backend overhead: the same small sweep with ``backend="slurm"`` against local processes.

A one-node SLURM cluster (``tests/slurm_cluster.py``: munged + slurmctld + slurmd, 2 CPUs,
``sched_interval=1``) is started in a temporary folder for the benchmark and stopped after
it. The sweep: ``runs`` copies of ``example_scene`` (50 grains, 3000 steps, about 0.5 s of
LIGGGHTS each) over ``seed``, two at a time (``workers=2``) in a fresh root for every
repeat. Overhead per run = (T_slurm - T_local) / runs: submission, scheduling, the task's
Python start-up and the poll interval (1 s) together.

Usage::

    python benchmarks/bench_slurm.py [--runs 4] [--repeat 3] [--update-readme]
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "tests"))
import _harness  # noqa: E402  (the benchmarks' shared timing and README helpers)
import slurm_cluster  # noqa: E402  (the tests' one-node cluster)


def _time_sweep(backend: str, runs: int, folder: Path) -> float:
    from granxr.simulation import sweep
    from granxr.simulation.scene import example_scene

    root = Path(tempfile.mkdtemp(dir=folder))
    t0 = time.perf_counter()
    tree = sweep(example_scene(), {"seed": list(range(1, runs + 1))}, root=root,
                 backend=backend, workers=2, progress=False)  # fmt: skip
    elapsed = time.perf_counter() - t0
    bad = [str(s) for s in tree.ds.status.values if s != "ok"]
    if bad:
        raise RuntimeError(f"{backend} sweep had runs that were not ok: {bad}")
    return elapsed


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=4)
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--update-readme", action="store_true")
    args = parser.parse_args(argv)

    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        cluster = slurm_cluster.start_cluster(folder / "cluster")
        os.environ["SLURM_CONF"] = str(cluster.conf)
        try:
            times = {"local": [], "slurm": []}
            for _ in range(args.repeat):
                for backend in times:
                    times[backend].append(_time_sweep(backend, args.runs, folder))
        finally:
            cluster.stop()
    local, slurm = (_harness.spread(times[b]) for b in ("local", "slurm"))
    per_run = (slurm.median - local.median) / args.runs
    rows = [
        "| backend | sweep wall time, s (min-max) | per run, s |",
        "|---|---|---|",
        f"| local processes (workers=2) | {local.median:.2f} ({local.low:.2f}-{local.high:.2f}) "
        f"| {local.median / args.runs:.2f} |",
        f"| SLURM job array (%2) | {slurm.median:.2f} ({slurm.low:.2f}-{slurm.high:.2f}) "
        f"| {slurm.median / args.runs:.2f} |",
    ]
    section = (
        f"`python benchmarks/bench_slurm.py --runs {args.runs} --repeat {args.repeat}`: "
        f"{args.runs} runs of `example_scene` (50 grains, 3000 steps), 2 at a time, on a "
        "one-node SLURM cluster (2 CPUs, `sched_interval=1`) started for the benchmark; "
        f"medians of {args.repeat}.\n\n" + "\n".join(rows) + "\n\n"
        f"Overhead of the SLURM backend: **{per_run:.2f} s per run** (submission, scheduling, "
        "the task's Python start-up, the 1 s poll).\n"
    )
    print(section)
    if args.update_readme:
        _harness.update_readme("SLURM backend overhead", section)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
