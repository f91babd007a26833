"""Sweeps and ingest: wall time of 4 LIGGGHTS runs serial vs 2 workers vs -partition 2x1,
and ingest throughput and peak memory for runs of 100+ frames.

* sweep: the same 4 runs (restitution 0.3 .. 0.9 of a small poured packing) with
  ``workers=1`` (serial), ``workers=2`` (two local processes) and ``partition=True,
  workers=2`` (LIGGGHTS' own multi-run mode, two jobs of ``-partition 2x1``), each in
  a fresh root; parallel efficiency = T_serial / (2 T).
* ingest: one run with 101 and one with 301 particle frames (plus contacts and log)
  ingested by ``granxr ingest`` in a subprocess (peak RSS from ``getrusage``), against
  the load-everything way (``open_system(...)`` loaded, then ``to_netcdf``), also in a
  subprocess. Memory that does not grow with the number of frames is the point.

Usage::

    python benchmarks/bench_sweep.py [--repeat 3] [--update-readme]
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
import _harness  # noqa: E402  (the benchmarks' shared timing and README helpers)

HERE = Path(__file__).parent
README = HERE / "README.md"
RESTITUTION = "species[0].material.restitution"


def sweep_scene(count: int = 150, steps: int = 30000):
    from granxr.simulation.scene import Output, Stage, example_scene

    scene = example_scene(stages=(Stage("insert", steps, outputs=(Output("particles", 5000),),
                                        name="fill"),))  # fmt: skip
    return scene.replace_path("insertion.count", count)


def ingest_scene(frames: int, count: int = 1500):
    from granxr.simulation.scene import Box, Output, Stage, Wall, example_scene

    every = 100
    scene = example_scene(
        domain=Box((-0.02, -0.02, 0.0), (0.02, 0.02, 0.04)),
        walls=(Wall("plane", "z", position=0.0),
               *(Wall("plane", a, position=p) for a in "xy" for p in (-0.02, 0.02))),
        stages=(Stage("insert", every * (frames - 1), name="fill",
                      outputs=(Output("particles", every), Output("contacts", every * 10))),),
    )  # fmt: skip
    scene = scene.replace_path(
        "insertion.region", Box((-0.018, -0.018, 0.002), (0.018, 0.018, 0.038))
    )
    return scene.replace_path("insertion.count", count)


MODES = {
    "serial": {"workers": 1},
    "workers=2": {"workers": 2},
    "-partition 2x1": {"workers": 2, "partition": True},
}


def time_sweeps(repeat: int) -> dict[str, float]:
    """Median wall time per mode; the modes alternate within each repeat so that the load
    from other jobs on the machine spreads over all of them."""
    from granxr.simulation import sweep

    values = [0.3, 0.5, 0.7, 0.9]
    times: dict[str, list[float]] = {mode: [] for mode in MODES}
    for _ in range(repeat):
        for mode, kwargs in MODES.items():
            with tempfile.TemporaryDirectory() as root:
                start = time.perf_counter()
                tree = sweep(sweep_scene(), {RESTITUTION: values}, root=root, progress=False,
                             **kwargs)  # fmt: skip
                times[mode].append(time.perf_counter() - start)
                assert list(tree.ds.status.values) == ["ok"] * 4, tree.ds.error.values
    return {mode: statistics.median(t) for mode, t in times.items()}


def peak_rss_mb(code: str) -> tuple[float, float, float]:
    """Run ``code`` in a fresh Python twice; return (wall s, peak RSS MB, peak heap MB).

    The first run gives wall time and RSS (which also counts pages of memory-mapped
    inputs); the second, under tracemalloc (which numpy reports to, and which slows
    Python down), the peak of the memory the program itself allocated.
    """

    def once(trace: bool) -> list[str]:
        script = (
            "import resource, sys, time, tracemalloc\n"
            + ("tracemalloc.start()\n" if trace else "")
            + f"t = time.perf_counter()\n{code}\n"
            "print(time.perf_counter() - t, resource.getrusage(resource.RUSAGE_SELF).ru_maxrss"
            " / 1024, tracemalloc.get_traced_memory()[1] / 2**20)"
        )
        out = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True,
                             check=True)  # fmt: skip
        return out.stdout.split()[-3:]

    wall, rss, _ = once(False)
    heap = once(True)[2]
    return float(wall), float(rss), float(heap)


def bench_ingest(frames: int, work: Path, repeat: int) -> list[tuple]:
    from granxr.simulation import run

    run_dir = work / f"run{frames}"
    result = run(ingest_scene(frames), run_dir, progress=False)
    size = sum(p.stat().st_size for p in result.files) / 1e6
    rows = []
    paths = [str(p) for p in result.outputs["particles"]]
    particles_only = (
        "from granxr.simulation.ingestion import ingest\n"
        f"ingest({{'particles': {paths!r}}}, {str(work / 'p.nc')!r},"
        " overwrite=True, progress=False)"
    )
    particles_loaded = (
        "import granxr\n"
        f"ds = granxr.open_trajectory({paths!r}).load()\n"
        f"ds.to_netcdf({str(work / 'q.nc')!r})"
    )
    whole = (
        "from granxr.simulation.ingestion import ingest\n"
        f"ingest({str(run_dir)!r}, {str(work / 'a.nc')!r}, overwrite=True, progress=False)"
    )
    whole_loaded = (
        "import granxr\n"
        "from granxr.simulation.ingestion import run_sources\n"
        f"s = run_sources({str(run_dir)!r})\n"
        "tree = granxr.open_system(particles=[str(p) for p in s['particles']],"
        " contacts=[str(p) for p in s['contacts']], log=str(s['log']), deck=str(s['deck']),"
        " progress=False).load()\n"
        f"tree.to_netcdf({str(work / 'b.nc')!r})"
    )
    particle_mb = sum(os.path.getsize(p) for p in paths) / 1e6
    baseline = peak_rss_mb("import granxr.simulation.ingestion, granxr.io.trajectory, netCDF4")[1]
    cases = (
        ("particles: granxr ingest (streamed)", particles_only, particle_mb),
        ("particles: open_trajectory().load().to_netcdf", particles_loaded, particle_mb),
        ("whole run: granxr ingest (streamed)", whole, size),
        ("whole run: open_system().load().to_netcdf", whole_loaded, size),
    )
    peak_rss_mb(particles_only)  # warm the index sidecar and numba's cache once
    for label, code, mb in cases:
        runs = [peak_rss_mb(code) for _ in range(repeat)]
        wall = statistics.median(r[0] for r in runs)
        rss = statistics.median(r[1] for r in runs)
        heap = statistics.median(r[2] for r in runs)
        rows.append((frames, mb, label, wall, mb / wall, rss, rss - baseline, heap))
    return rows


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--update-readme", action="store_true")
    args = parser.parse_args(argv)

    lines = ["| sweep of 4 runs | wall s (median) | speed-up | parallel efficiency |",
             "|---|---|---|---|"]  # fmt: skip
    times = time_sweeps(args.repeat)
    serial = times["serial"]
    for mode, t in times.items():
        workers = MODES[mode]["workers"]
        lines.append(f"| {mode} | {t:.2f} | {serial / t:.2f} | {serial / t / workers:.0%} |")
    header = ("| frames | MB of output | how | wall s | MB/s | peak RSS MB "
              "| RSS above import MB | peak heap MB |")  # fmt: skip
    lines += ["", header, "|---|---|---|---|---|---|---|---|"]
    with tempfile.TemporaryDirectory() as tmp:
        for frames in (101, 301):
            for row in bench_ingest(frames, Path(tmp), args.repeat):
                f, size, label, wall, mbs, rss, above, heap = row
                lines.append(f"| {f} | {size:.1f} | {label} | {wall:.2f} | {mbs:.0f} | "
                             f"{rss:.0f} | {above:.0f} | {heap:.0f} |")  # fmt: skip
    table = "\n".join(lines)
    print(table)
    if args.update_readme:
        _update_readme(table, args.repeat)
    return 0


def _update_readme(table: str, repeat: int) -> None:
    header = "## Simulation"
    note = (
        f"{header}\n\nMedians of {repeat} repeats, measured while other jobs ran on the machine "
        f"(2 cores, {os.cpu_count()} logical CPUs, LIGGGHTS 3.8, Python "
        f"{sys.version.split()[0]}). Sweep: 4 runs of 150 grains x 30,000 steps. Ingest: "
        "1,500 grains, particles every 100 steps, contacts every 1,000; RSS of a fresh "
        "subprocess with the index sidecar and numba's cache warm; wall time includes importing "
        "granxr. RSS counts the pages of memory-mapped inputs too, so the heap peak "
        "(tracemalloc, numpy included, in a separate run) is the memory that matters; RSS above "
        "import subtracts "
        "the import of granxr + netCDF4. Contacts are parsed eagerly by `open_contacts`, so the "
        "whole-run rows include that reader's memory.\n\n"
        "```\npython benchmarks/bench_sweep.py --repeat 3 --update-readme\n```\n\n"
        f"{table}\n"
    )
    _harness.update_readme(header, note)


if __name__ == "__main__":
    sys.exit(main())
