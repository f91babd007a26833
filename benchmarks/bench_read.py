"""Reading LIGGGHTS text dumps: granxr against pandas' C parser, OVITO, PyGran and MDAnalysis.

Generates (once) a dump of 100,000 particles x 50 frames x 19 columns in LIGGGHTS'
own format (``%g``, unsorted rows, trailing spaces; about 700 MB) under
``benchmarks/_data`` and times, as medians of several repeats:

* full read (every column of every frame),
* one middle frame with the cached index, against the cost of parsing one frame,
* 4 of 19 columns,
* open cold (index built) and with the cached index (sidecar),
* peak memory of ``granxr convert`` (a subprocess),

and the same full read with each peer that is installed. Prints a markdown
table (also written to ``benchmarks/_data/bench_read.md``).

Usage::

    python benchmarks/bench_read.py            # full size (~700 MB, several minutes)
    python benchmarks/bench_read.py --small    # 10,000 x 10 frames, seconds
"""

from __future__ import annotations

import argparse
import io
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import _harness  # noqa: E402  (the benchmarks' shared timing and README helpers)

HERE = Path(__file__).parent
DATA = HERE / "_data"
COLUMNS = ("id type x y z ix iy iz vx vy vz fx fy fz omegax omegay omegaz radius mass").split()


def generate(path: Path, n: int, frames: int, seed: int = 0) -> None:
    """Write a LIGGGHTS-like dump (``%g``, unsorted rows whose order changes per frame)."""
    rng = np.random.default_rng(seed)
    tmp = path.with_suffix(".tmp")
    pos = rng.random((n, 3)) * 0.1
    rad = rng.uniform(5e-4, 1e-3, n)
    with open(tmp, "w") as fh:
        for k in range(frames):
            order = rng.permutation(n)
            vel = rng.normal(0, 0.1, (n, 3))
            pos = pos + vel * 1e-3
            cols = [
                (order + 1).astype(float),
                np.ones(n),
                *pos[order].T,
                *np.zeros((3, n)),
                *vel[order].T,
                *rng.normal(0, 1e-3, (3, n)),
                *rng.normal(0, 1, (3, n)),
                rad[order],
                2500 * 4 / 3 * np.pi * rad[order] ** 3,
            ]
            fh.write(
                f"ITEM: TIMESTEP\n{1000 * (k + 1)}\nITEM: NUMBER OF ATOMS\n{n}\n"
                "ITEM: BOX BOUNDS ff ff ff\n0 0.1\n0 0.1\n0 0.1\n"
                f"ITEM: ATOMS {' '.join(COLUMNS)} \n"
            )
            row = "%d %d " + "%g " * 3 + "%d %d %d " + "%g " * 11 + "\n"
            table = np.column_stack(cols)
            ints = table[:, [0, 1, 5, 6, 7]].astype(int).tolist()
            floats = table.tolist()
            fh.write(
                "".join(
                    row % (i[0], i[1], f[2], f[3], f[4], i[2], i[3], i[4], *f[8:])
                    for i, f in zip(ints, floats, strict=True)
                )
            )
    os.replace(tmp, path)


def median_time(fn, repeat: int) -> float:
    return _harness.median_time(fn, repeat)


def clear_granxr_caches() -> None:
    from granxr import _cache
    from granxr.io.dump import index

    _cache.FRAMES.clear()
    index._MEMORY.clear()


def granxr_cases(path: Path) -> dict:
    """The granxr measurements, as callables (each starts from cleared caches)."""
    import granxr
    from granxr.io.dump.index import index_file, read_piece

    def cold():
        clear_granxr_caches()
        granxr.open_trajectory(path, refresh_index=True)

    def cached():
        clear_granxr_caches()
        granxr.open_trajectory(path)

    def full():
        clear_granxr_caches()
        granxr.open_trajectory(path).load()

    def four():
        clear_granxr_caches()
        granxr.open_trajectory(path, columns=["x", "y", "z", "radius"]).load()

    cold()  # builds the sidecar and loads the numba kernel
    mid = index_file(path).n_frames // 2

    def middle():
        clear_granxr_caches()
        granxr.open_trajectory(path).isel(frame=mid).load()

    def one_frame_parse():
        read_piece(index_file(path), mid, list(dict.fromkeys(COLUMNS)))

    return {
        "full read": full,
        "4 of 19 columns": four,
        "one middle frame (cached index)": middle,
        "parse one frame (all columns)": one_frame_parse,
        "open, cold (index built)": cold,
        "open, cached index": cached,
    }


def pandas_full(path: Path) -> None:
    import pandas as pd

    from granxr.io.dump.index import index_file

    idx = index_file(path)
    with open(path, "rb") as fh:
        for k in range(idx.n_frames):
            fh.seek(int(idx.offsets[k]))
            data = fh.read(int(idx.ends[k] - idx.offsets[k]))
            pd.read_csv(io.BytesIO(data), sep=" ", header=None, usecols=range(19), engine="c")


def ovito_full(path: Path) -> None:
    from ovito.io import import_file

    pipeline = import_file(str(path), multiple_frames=True)
    for k in range(pipeline.source.num_frames):
        data = pipeline.compute(k)
        np.asarray(data.particles.positions)


def mdanalysis_full(path: Path) -> None:
    import MDAnalysis as mda

    u = mda.Universe(str(path), format="LAMMPSDUMP", dt=1.0)
    for ts in u.trajectory:
        np.asarray(ts.positions)


def pygran_full(path: Path) -> None:
    import contextlib

    from pygran import analysis

    with contextlib.redirect_stdout(io.StringIO()):  # PyGran prints while it reads
        system = analysis.System(Particles=str(path))
        for _ in system:
            np.asarray(system.Particles.x)


def peer_cases(path: Path) -> dict:
    """pandas always; OVITO, MDAnalysis and PyGran when they import (else a note)."""
    out: dict = {"pandas C parser": lambda: pandas_full(path)}
    for name, fn, module in (
        ("OVITO (import_file)", ovito_full, "ovito"),
        ("MDAnalysis (LAMMPSDUMP)", mdanalysis_full, "MDAnalysis"),
        ("PyGran 1.4 (analysis.System)", pygran_full, "pygran"),
    ):
        try:
            __import__(module)
        except Exception as exc:  # not installed or broken install
            out[name] = f"not available ({type(exc).__name__}: {str(exc)[:60]})"
            continue
        out[name] = lambda fn=fn: fn(path)
    return out


def run_rounds(cases: dict, repeat: int) -> dict:
    """Median time of each case; rounds interleave the cases so load changes hit all alike."""
    times: dict = {name: [] for name in cases}
    for _ in range(repeat):
        for name, fn in cases.items():
            if isinstance(fn, str) or isinstance(times[name], str):
                times[name] = fn if isinstance(fn, str) else times[name]
                continue
            t0 = time.perf_counter()
            try:
                fn()
            except Exception as exc:  # a peer that cannot read the file
                times[name] = f"failed ({type(exc).__name__}: {str(exc)[:80]})"
                continue
            times[name].append(time.perf_counter() - t0)
    return {k: (statistics.median(v) if isinstance(v, list) else v) for k, v in times.items()}


def convert_peak_memory(path: Path) -> tuple[float, float]:
    """Peak resident memory (MB) of ``granxr convert`` in a fresh process, and of its imports.

    Read from ``VmHWM`` in ``/proc/self/status``: ``ru_maxrss`` would report the
    parent's size, which survives fork and exec.
    """
    out = DATA / "bench_convert.nc"
    hwm = (
        "def hwm():\n"
        "    for line in open('/proc/self/status'):\n"
        "        if line.startswith('VmHWM'):\n"
        "            return int(line.split()[1]) / 1024\n"
    )
    code = hwm + (
        "import granxr.io.export.netcdf, granxr.io.dump._numba, netCDF4\n"
        "base = hwm()\n"
        "from granxr.cli import main\n"
        f"main(['convert', {str(path)!r}, {str(out)!r}, '--quiet'])\n"
        "print(base, hwm())\n"
    )
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    out.unlink(missing_ok=True)
    base, peak = (float(v) for v in res.stdout.split()[-2:])
    return peak, base


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--small", action="store_true", help="10,000 particles x 10 frames")
    parser.add_argument("--repeat", type=int, default=None, help="repeats per case (median)")
    args = parser.parse_args()
    n, frames = (10_000, 10) if args.small else (100_000, 50)
    repeat = args.repeat or (5 if args.small else 3)
    DATA.mkdir(exist_ok=True)
    path = DATA / f"bench_{n}x{frames}.dump"
    if not path.exists():
        t0 = time.perf_counter()
        generate(path, n, frames)
        print(f"generated {path.name} in {time.perf_counter() - t0:.0f} s", file=sys.stderr)
    size_mb = path.stat().st_size / 1e6
    frame_mb = n * 19 * 8 / 1e6

    ours_cases, peer_fns = granxr_cases(path), peer_cases(path)
    results = run_rounds({**ours_cases, **peer_fns}, repeat)
    ours = {k: results[k] for k in ours_cases}
    peers = {k: results[k] for k in peer_fns}
    peak, base = convert_peak_memory(path)

    ovito = peers.get("OVITO (import_file)")
    lines = [
        f"Dump: {n:,} particles x {frames} frames x 19 columns, {size_mb:.0f} MB "
        f"(`%g`, unsorted rows). Medians of {repeat} interleaved rounds; measured while other "
        "jobs ran (2 cores).",
        "",
        "| case | time (s) | MB/s | vs pandas full read | vs OVITO full read |",
        "|---|---:|---:|---:|---:|",
    ]
    pandas_t = peers["pandas C parser"]

    def row(name, t, mb=size_mb):
        if isinstance(t, str):
            return f"| {name} | {t} | | | |"
        vs_pd = f"{pandas_t / t:.2f}x" if isinstance(pandas_t, float) else ""
        vs_ov = f"{ovito / t:.2f}x" if isinstance(ovito, float) else "n/a"
        return f"| {name} | {t:.3f} | {mb / t:.0f} | {vs_pd} | {vs_ov} |"

    lines.append(row("granxr full read (`open_trajectory(p).load()`)", ours["full read"]))
    lines.append(row("granxr 4 of 19 columns", ours["4 of 19 columns"]))
    lines.append(
        row(
            "granxr one middle frame, cached index",
            ours["one middle frame (cached index)"],
            size_mb / frames,
        )
    )
    lines.append(
        row(
            "granxr parse one frame (all columns)",
            ours["parse one frame (all columns)"],
            size_mb / frames,
        )
    )
    lines.append(
        f"| granxr open, cold (index built) | {ours['open, cold (index built)']:.3f} | "
        f"{size_mb / ours['open, cold (index built)']:.0f} | | |"
    )
    lines.append(f"| granxr open, cached index | {ours['open, cached index']:.4f} | | | |")
    for name, t in peers.items():
        lines.append(row(f"{name} full read", t))
    lines.append(
        f"| `granxr convert` peak memory | {peak:.0f} MB | | imports alone (numpy, xarray, "
        f"netCDF4, numba kernel): {base:.0f} MB; one frame = {frame_mb:.0f} MB of float64 | |"
    )
    mid = ours["one middle frame (cached index)"] / ours["parse one frame (all columns)"]
    lines.append("")
    lines.append(
        f"Middle frame / one-frame parse: {mid:.2f} (target <= 1.2). "
        f"Convert peak: {peak:.0f} MB (target <= 3 frames + 200 MB = "
        f"{3 * frame_mb + 200:.0f} MB)."
    )
    table = "\n".join(lines)
    (DATA / "bench_read.md").write_text(table + "\n")
    print(table)


if __name__ == "__main__":
    main()
