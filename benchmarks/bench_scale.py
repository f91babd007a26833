"""Scale: a multi-GB dump opens in constant memory, converts to NetCDF in memory independent
of its size, and a dask computation over all frames completes on a 2-worker LocalCluster;
the contact search stays O(N) in time and memory from 10k to 1M particles.

Each measured step runs in its own child process; its wall time and peak resident memory
(``ru_maxrss`` from ``os.wait4``) are reported. The dump is generated quickly (fixed-width
rows built with numpy, row order shuffled per frame as LIGGGHTS writes it) under
``benchmarks/_data/`` and deleted afterwards (``--keep`` keeps it). The small and the large
file have the same particles; the large one is the small one with more frames appended, so
the figures compare the same work at two file sizes.

Usage::

    python benchmarks/bench_scale.py                      # 1M particles, 10 then 60 frames
    python benchmarks/bench_scale.py --particles 100000 --frames 6 --small-frames 2  # quick
    python benchmarks/bench_scale.py --skip-dump           # contact scaling only

Prints a markdown report (append it to ``benchmarks/README.md`` under ``## Scale``).
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).parent
BOX = 0.1  # m, cube
COLUMNS = "id type x y z vx vy vz radius"

# ------------------------------------------------------------------------------ generation


def _digits(values: np.ndarray, n: int) -> np.ndarray:
    """(N, n) ASCII digits of the integers ``values`` (zero-padded)."""
    out = np.empty((len(values), n), np.uint8)
    v = values.astype(np.int64)
    for k in range(n - 1, -1, -1):
        out[:, k] = 48 + v % 10
        v //= 10
    return out


def _fixed(values: np.ndarray, scale: float, prefix: bytes, n: int) -> np.ndarray:
    """``prefix`` + n digits of ``values / scale`` (0 <= values < scale)."""
    frac = np.clip(values / scale, 0, 1 - 1e-12)
    body = _digits(np.floor(frac * 10**n), n)
    head = np.frombuffer(prefix, np.uint8)
    return np.hstack([np.broadcast_to(head, (len(values), len(head))), body])


def _signed(values: np.ndarray) -> np.ndarray:
    """Fixed width 9: ``0.1234567`` or ``-0.123456`` (|values| < 1)."""
    pos = _fixed(np.abs(values), 1.0, b"0.", 7)
    neg = np.hstack([_fixed(np.abs(values), 1.0, b"-0.", 6)])
    return np.where((values < 0)[:, None], neg, pos)


def frame_rows(n: int, seed: int = 0) -> np.ndarray:
    """(N, row length) uint8: one text row per particle, fixed width, ends with ' \\n'."""
    rng = np.random.default_rng(seed)
    space = np.full((n, 1), 32, np.uint8)
    parts = [_digits(np.arange(1, n + 1), 7), space,
             (49 + rng.integers(0, 2, n)).astype(np.uint8)[:, None], space]  # fmt: skip
    for _ in range(3):
        parts += [_fixed(rng.uniform(0, BOX, n), 1.0, b"0.0", 7), space]  # [0, 0.1) m
    for _ in range(3):
        parts += [_signed(rng.uniform(-0.5, 0.5, n)), space]
    parts += [_fixed(rng.uniform(2.5e-4, 5e-4, n), 1e-3, b"0.000", 4), space,
              np.full((n, 1), 10, np.uint8)]  # fmt: skip
    return np.ascontiguousarray(np.hstack(parts))


def header(step: int, n: int) -> bytes:
    return (
        f"ITEM: TIMESTEP\n{step}\nITEM: NUMBER OF ATOMS\n{n}\n"
        f"ITEM: BOX BOUNDS ff ff ff\n0 {BOX}\n0 {BOX}\n0 {BOX}\n"
        f"ITEM: ATOMS {COLUMNS} \n"
    ).encode()


def write_frames(path: Path, rows: np.ndarray, first: int, count: int, mode: str) -> float:
    """Append ``count`` frames (rows shuffled per frame); returns seconds."""
    start = time.perf_counter()
    n = len(rows)
    with open(path, mode) as fh:
        for k in range(first, first + count):
            order = np.random.default_rng(k).permutation(n)
            fh.write(header(1000 * k, n))
            fh.write(rows[order].tobytes())
    return time.perf_counter() - start


# ------------------------------------------------------------------------------ measuring


def measure(code: str, *args: str) -> dict:
    """Run ``code`` in a fresh Python; wall time, peak RSS (MiB) and its last stdout line."""
    start = time.perf_counter()
    proc = subprocess.Popen(
        [sys.executable, "-c", code, *map(str, args)], stdout=subprocess.PIPE, text=True
    )
    out = proc.stdout.read()
    _, status, usage = os.wait4(proc.pid, 0)
    proc.returncode = os.waitstatus_to_exitcode(status)
    wall = time.perf_counter() - start
    if proc.returncode != 0:
        raise RuntimeError(f"child failed ({proc.returncode}): {code[:200]}")
    lines = [line for line in out.splitlines() if line.strip()]
    extra = json.loads(lines[-1]) if lines and lines[-1].startswith("{") else {}
    return {"wall_s": wall, "peak_mib": usage.ru_maxrss / 1024, **extra}


IMPORT = """
import json
import granxr, xarray, numpy
print(json.dumps({}))
"""

OPEN = """
import json, sys, time, warnings
import granxr
t = time.perf_counter()
ds = granxr.open_trajectory(sys.argv[1], refresh_index=sys.argv[2] == "1")
print(json.dumps({"step_s": time.perf_counter() - t, "frames": ds.sizes["frame"],
                  "particles": ds.sizes["particle"]}))
"""

CONVERT = """
import json, sys, time
from granxr.cli import main
t = time.perf_counter()
assert main(["convert", sys.argv[1], sys.argv[2], "-q"]) == 0
print(json.dumps({"step_s": time.perf_counter() - t}))
"""

DASK = """
import json, resource, sys, time, warnings
warnings.simplefilter("ignore")
from distributed import Client, LocalCluster
import granxr
if __name__ == "__main__":
    with LocalCluster(n_workers=2, threads_per_worker=1, dashboard_address=None,
                      memory_limit="6GiB") as cluster, Client(cluster) as client:
        t = time.perf_counter()
        ds = granxr.open_trajectory(sys.argv[1], chunks={"frame": 1}, columns=["vx", "vy", "vz"])
        ke = (0.5 * (ds.vx**2 + ds.vy**2 + ds.vz**2)).mean("particle").compute()
        took = time.perf_counter() - t
        rss = client.run(lambda: resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024)
        print(json.dumps({"step_s": took, "frames": int(ke.sizes["frame"]),
                          "worker_peak_mib": max(rss.values()),
                          "ke_mean": float(ke.mean())}))
"""

CONTACTS = """
import json, sys, time
import numpy as np
from granxr.analysis.neighbors import find_pairs
from granxr.analysis.geometry import SimulationBox
n = int(sys.argv[1])
# same volume fraction (~0.3) at every N: the box grows with N
r = 5e-4
side = (n * 4 / 3 * np.pi * r**3 / 0.3) ** (1 / 3)
rng = np.random.default_rng(0)
pts = rng.uniform(0, side, (n, 3))
radii = np.full(n, r)
box = SimulationBox(np.zeros(3), np.diag([side] * 3), (False, False, False))
def rss(field):
    with open("/proc/self/status") as fh:
        return next(int(line.split()[1]) for line in fh if line.startswith(field)) / 1024
find_pairs(pts, box, 2 * r, radii=radii)  # numba load/compile and first-touch outside the figures
with open("/proc/self/clear_refs", "w") as fh:
    fh.write("5")  # reset the peak-RSS mark (VmHWM)
base = rss("VmRSS:")
times = []
for _ in range(3 if n < 10**6 else 1):
    t = time.perf_counter()
    i, j, d = find_pairs(pts, box, 2 * r, radii=radii)
    times.append(time.perf_counter() - t)
peak = rss("VmHWM:")
print(json.dumps({"step_s": float(np.median(times)), "pairs": int(len(i)),
                  "extra_mib": peak - base, "input_mib": pts.nbytes / 2**20}))
"""


def dump_section(args) -> list[str]:
    data = Path(args.data)
    data.mkdir(parents=True, exist_ok=True)
    n = args.particles
    rows = frame_rows(n)
    frame_bytes = len(header(0, n)) + rows.nbytes
    need = frame_bytes * args.frames * 1.8 + 2**30  # dump + NetCDF + slack
    free = shutil.disk_usage(data).free
    if need > free:
        raise SystemExit(f"need {need / 2**30:.1f} GiB in {data}, {free / 2**30:.1f} free")
    path = data / "scale.dump"
    nc = data / "scale.nc"
    results = {}
    baseline = measure(IMPORT)
    try:
        gen = write_frames(path, rows, 0, args.small_frames, "wb")
        sizes = {args.small_frames: path.stat().st_size}
        gen_total = [gen]
        for frames in (args.small_frames, args.frames):
            if frames != args.small_frames:
                gen_total.append(
                    write_frames(path, rows, args.small_frames, frames - args.small_frames, "ab")
                )
                sizes[frames] = path.stat().st_size
            r = {}
            r["index"] = measure(OPEN, path, "1")
            r["reopen"] = measure(OPEN, path, "0")
            r["convert"] = measure(CONVERT, path, nc)
            r["nc_gb"] = nc.stat().st_size / 1e9
            nc.unlink()
            r["dask"] = measure(DASK, path)
            results[frames] = r
            print(f"done {frames} frames: {json.dumps(r)}", file=sys.stderr, flush=True)
    finally:
        if not args.keep:
            for p in data.glob("*scale*"):
                p.unlink()
    gb = {k: v / 1e9 for k, v in sizes.items()}
    lines = [
        f"Dump: {n:,} particles, columns `{COLUMNS}`, "
        f"{args.small_frames} and {args.frames} frames "
        f"({gb[args.small_frames]:.2f} GB and {gb[args.frames]:.2f} GB; generated in "
        f"{sum(gen_total):.0f} s). Each step in a fresh process; peak = `ru_maxrss`.",
        "",
        "| step | frames | file GB | wall s | step s | peak RSS MiB | notes |",
        "|---|---|---|---|---|---|---|",
        f"| `import granxr, xarray` (baseline) | | | {baseline['wall_s']:.1f} | | "
        f"{baseline['peak_mib']:.0f} | |",
    ]
    for frames, r in results.items():
        lines += [
            f"| open (index built, no sidecar) | {frames} | {gb[frames]:.2f} | "
            f"{r['index']['wall_s']:.1f} | {r['index']['step_s']:.1f} | "
            f"{r['index']['peak_mib']:.0f} | {r['index']['particles']:,} particles |",
            f"| open again (sidecar) | {frames} | {gb[frames]:.2f} | {r['reopen']['wall_s']:.1f} | "
            f"{r['reopen']['step_s']:.2f} | {r['reopen']['peak_mib']:.0f} | |",
            f"| `granxr convert` to NetCDF | {frames} | {gb[frames]:.2f} | "
            f"{r['convert']['wall_s']:.1f} | {r['convert']['step_s']:.1f} | "
            f"{r['convert']['peak_mib']:.0f} | NetCDF {r['nc_gb']:.2f} GB |",
            f"| dask KE per frame, LocalCluster 2x1 | {frames} | {gb[frames]:.2f} | "
            f"{r['dask']['wall_s']:.1f} | {r['dask']['step_s']:.1f} | "
            f"{r['dask']['peak_mib']:.0f} (worker {r['dask']['worker_peak_mib']:.0f}) | "
            f"{r['dask']['frames']} frames computed |",
        ]
    return lines


def contacts_section(sizes) -> list[str]:
    lines = [
        "Contact search (`granxr.analysis.neighbors.find_pairs`, touching spheres, r = 0.5 mm, "
        "volume fraction 0.3, free boundaries; median of 3, one run at 1M):",
        "",
        "| N | pairs | time s | us per particle | peak RSS above input MiB | bytes per particle |",
        "|---|---|---|---|---|---|",
    ]
    for n in sizes:
        r = measure(CONTACTS, n)
        lines.append(
            f"| {n:,} | {r['pairs']:,} | {r['step_s']:.3f} | {1e6 * r['step_s'] / n:.2f} | "
            f"{r['extra_mib']:.0f} | {r['extra_mib'] * 2**20 / n:.0f} |"
        )
        print(lines[-1], file=sys.stderr, flush=True)
    return lines


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--particles", type=int, default=1_000_000)
    parser.add_argument("--frames", type=int, default=60)
    parser.add_argument("--small-frames", type=int, default=10)
    parser.add_argument("--data", default=str(HERE / "_data"))
    parser.add_argument("--keep", action="store_true", help="keep the generated files")
    parser.add_argument("--skip-dump", action="store_true", help="contact scaling only")
    parser.add_argument("--contact-sizes", default="10000,100000,1000000")
    args = parser.parse_args()
    out = [f"Measured {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())} on "
           f"{os.cpu_count()} cores while other jobs ran (one run).", ""]  # fmt: skip
    if not args.skip_dump:
        out += dump_section(args) + [""]
    out += contacts_section([int(s) for s in args.contact_sizes.split(",")])
    print("\n".join(out))


if __name__ == "__main__":
    main()
