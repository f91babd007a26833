"""Contacts benchmark: granxr against scipy cKDTree, OVITO, freud and PyGran (same run, medians).

Dense packings are generated (jittered FCC lattice of polydisperse spheres, ~6
contacts per grain) and cached in ``benchmarks/_data/``. Every tool runs in its
own subprocess (pinned to one core with ``taskset`` for the one-core rows),
finds every pair with ``overlap = r_i + r_j - d > 0`` and returns them as
``i < j``; the sorted pair sets are compared by digest against granxr's.

Usage::

    python benchmarks/bench_analysis.py --sizes 10000 100000 1000000 --repeat 5 \\
        --dask-frames 50 --update-readme

Peers that are not importable (or fail) are reported as such in the table. Run
it from a Python environment that has them (``pip install ovito freud-analysis
pygran``); granxr itself must be importable.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import shutil
import statistics
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import _harness  # noqa: E402  (the benchmarks' shared timing and README helpers)

HERE = Path(__file__).resolve().parent
DATA = HERE / "_data"
README = HERE / "README.md"
HEADING = "## Neighbours"


NOTES = (
    "Notes: freud computes in float32, so a few pairs at exactly touching distance differ "
    "('+0 pairs' = same count, different set), and it has no pair queries in non-periodic "
    "boxes; PyGran's Neighbors has no periodic boundaries and loops over pairs in Python, "
    "so it runs only at the smaller sizes with walls. The dask rows compare one process "
    "with two worker processes on a machine whose two cores were shared with other jobs."
)

# ---------------------------------------------------------------- data ----


def packing(n_target: int, seed: int = 0):
    """Jittered FCC packing, polydisperse radii; positions wrapped into [0, L)^3."""
    k = max(2, round((n_target / 4) ** (1 / 3)))
    path = DATA / f"packing_fcc{k}_s{seed}.npz"
    if path.exists():
        with np.load(path) as f:
            return f["pos"], f["rad"], f["length"]
    a = 1.0  # lattice constant; nearest-neighbour distance a / sqrt(2)
    base = np.array([[0, 0, 0], [0.5, 0.5, 0], [0.5, 0, 0.5], [0, 0.5, 0.5]])
    cells = np.stack(np.meshgrid(*[np.arange(k)] * 3, indexing="ij"), -1).reshape(-1, 3)
    pos = (cells[:, None, :] + base[None]).reshape(-1, 3) * a
    rng = np.random.default_rng(seed)
    nn = a / np.sqrt(2)
    pos = pos + rng.normal(0, 0.03 * nn, pos.shape)
    length = np.full(3, k * a)
    pos = np.mod(pos, length)
    rad = rng.uniform(0.47, 0.53, len(pos)) * nn
    DATA.mkdir(exist_ok=True)
    np.savez(path, pos=pos, rad=rad, length=length)
    return pos, rad, length


def digest(i: np.ndarray, j: np.ndarray) -> str:
    i, j = np.minimum(i, j).astype(np.int64), np.maximum(i, j).astype(np.int64)
    order = np.lexsort([j, i])
    pairs = np.stack([i[order], j[order]], axis=1)
    return hashlib.sha1(np.ascontiguousarray(pairs).tobytes()).hexdigest()[:12]


def touching(i, j, d, rad):
    keep = (i != j) & (rad[i] + rad[j] - d > 0)
    i, j = i[keep], j[keep]
    return np.minimum(i, j), np.maximum(i, j)


# ---------------------------------------------------------------- tools ----


def run_granxr(pos, rad, length, periodic):
    from granxr.analysis.geometry import SimulationBox
    from granxr.analysis.neighbors import find_pairs

    box = SimulationBox.from_lohi([0, 0, 0], length, None, (periodic,) * 3)
    cutoff = 2 * rad.max()

    def go():  # the touching test r_i + r_j > d runs inside the search
        i, j, d = find_pairs(pos, box, cutoff, radii=rad)
        return i, j

    return go


def run_granxr_dataset(pos, rad, length, periodic):
    import xarray as xr

    import granxr  # noqa: F401

    n = len(pos)
    ds = xr.Dataset(
        {c: (("frame", "particle"), pos[None, :, k]) for k, c in enumerate("xyz")}
        | {
            "radius": (("frame", "particle"), rad[None]),
            "box_lo": (("frame", "spatial"), np.zeros((1, 3))),
            "box_hi": (("frame", "spatial"), length[None]),
        },
        coords={"particle": np.arange(n), "frame": [0]},
        attrs={"boundary": "pp pp pp" if periodic else "ff ff ff"},
    )

    def go():
        c = ds.gran.contacts(progress=False)
        return c.i.values, c.j.values

    return go


def run_ckdtree(pos, rad, length, periodic):
    from scipy.spatial import cKDTree

    cutoff = 2 * rad.max()

    def go():
        tree = cKDTree(pos, boxsize=length if periodic else None)
        pairs = tree.query_pairs(cutoff, output_type="ndarray")
        i, j = pairs[:, 0], pairs[:, 1]
        dr = pos[j] - pos[i]
        if periodic:
            dr -= np.round(dr / length) * length
        return touching(i, j, np.linalg.norm(dr, axis=1), rad)

    return go


def run_ovito(pos, rad, length, periodic):
    from ovito.data import CutoffNeighborFinder, DataCollection

    data = DataCollection()
    cell = data.create_cell(np.diag(length), pbc=(periodic,) * 3)
    assert cell is not None
    particles = data.create_particles(count=len(pos))
    particles.create_property("Position", data=pos)
    cutoff = 2 * rad.max()

    def go():
        finder = CutoffNeighborFinder(cutoff, data)
        idx, vec = finder.find_all()
        i, j = idx[:, 0], idx[:, 1]
        half = i < j  # find_all lists every pair twice
        i, j, vec = i[half], j[half], vec[half]
        return touching(i, j, np.linalg.norm(vec.astype(np.float64), axis=1), rad)

    return go


def run_freud(pos, rad, length, periodic):
    import freud

    box = freud.box.Box(*length)
    box.periodic = (periodic,) * 3
    centred = pos - length / 2
    cutoff = 2 * rad.max()

    def go():
        aq = freud.locality.AABBQuery(box, centred)
        nl = aq.query(centred, {"r_max": cutoff, "exclude_ii": True}).toNeighborList()
        i, j = nl.query_point_indices, nl.point_indices
        half = i < j
        return touching(
            i[half].astype(np.int64),
            j[half].astype(np.int64),
            nl.distances[half].astype(np.float64),
            rad,
        )

    return go


def run_pygran(pos, rad, length, periodic):
    if periodic:
        raise RuntimeError("PyGran Neighbors has no periodic boundaries")
    from types import SimpleNamespace

    from pygran_analysis.equilibrium import Neighbors

    particles = SimpleNamespace(x=pos[:, 0], y=pos[:, 1], z=pos[:, 2], radius=rad)

    def go():
        nb = Neighbors(particles)
        ov = nb._overlaps  # rows (overlap, i, j) of pairs with d <= r_i + r_j
        i = ov[:, 1].astype(np.int64)
        j = ov[:, 2].astype(np.int64)
        keep = ov[:, 0].astype(float) > 0
        return np.minimum(i, j)[keep], np.maximum(i, j)[keep]

    return go


TOOLS = {
    "granxr find_pairs": run_granxr,
    "granxr ds.gran.contacts()": run_granxr_dataset,
    "scipy cKDTree.query_pairs": run_ckdtree,
    "OVITO CutoffNeighborFinder": run_ovito,
    "freud AABBQuery": run_freud,
    "PyGran 1.4 Neighbors": run_pygran,
}


def worker(n: int, periodic: bool, repeat: int, threads: int, tools: list[str]) -> dict:
    """Time several tools in one process, round-robin, so load changes hit all alike."""
    if any(t.startswith("freud") for t in tools):
        try:
            import freud

            freud.parallel.set_num_threads(threads)
        except ImportError:
            pass
    pos, rad, length = packing(n)
    results, runners = {}, {}
    for tool in tools:
        try:
            go = TOOLS[tool](pos, rad, length, periodic)
            first = go()  # warm-up: JIT load, imports, caches
            runners[tool] = go
            results[tool] = {
                "pairs": int(len(first[0])),
                "digest": digest(*first),
                "n": len(pos),
                "times": [],
                "cpu": [],
            }
        except Exception as err:  # a peer that does not install or run: say so
            results[tool] = {"error": f"{type(err).__name__}: {err}"[:120]}
    for rnd in range(repeat):
        for tool, go in runners.items():
            if tool.startswith("PyGran") and rnd > 0:
                continue  # one run: it loops over pairs in Python
            t0, c0 = time.perf_counter(), time.process_time()
            go()
            results[tool]["times"].append(time.perf_counter() - t0)
            results[tool]["cpu"].append(time.process_time() - c0)
    for res in results.values():
        if "times" in res:
            res["median"] = statistics.median(res.pop("times"))
            res["cpu_median"] = statistics.median(res.pop("cpu"))
    return results


def spawn(n, periodic, repeat, threads, tools, timeout):
    env = dict(
        os.environ,
        NUMBA_NUM_THREADS=str(threads),
        OMP_NUM_THREADS=str(threads),
        OVITO_THREAD_COUNT=str(threads),
        OPENBLAS_NUM_THREADS="1",
    )
    cmd = [sys.executable, __file__, "--worker", json.dumps([n, periodic, repeat, threads, tools])]
    if threads == 1 and shutil.which("taskset"):
        cmd = ["taskset", "-c", "0", *cmd]
    try:
        out = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=timeout)
    except subprocess.TimeoutExpired:
        return {t: {"error": f"over {timeout} s"} for t in tools}
    if out.returncode != 0:
        last = (out.stderr.strip().splitlines() or ["?"])[-1]
        return {t: {"error": last[:120]} for t in tools}
    return json.loads(out.stdout.strip().splitlines()[-1])


# ----------------------------------------------------------------- dask ----


def frame_positions(n: int, k: int) -> np.ndarray:
    """Frame k of a lazily 'read' trajectory: the cached packing, jittered (runs in the task)."""
    base, _, length = packing(n)
    rng = np.random.default_rng(1000 + k)
    return np.mod(base + rng.normal(0, 0.005, base.shape), length)


def _warm_up() -> None:
    from granxr.analysis.neighbors import find_pairs

    find_pairs(np.random.default_rng(0).random((5000, 3)), None, 0.05, backend="numba")


def dask_run(n: int, frames: int) -> list[str]:
    """coordination() over many frames: one process vs dask.distributed, 2 workers."""
    import dask
    import dask.array as da
    import distributed
    import xarray as xr

    import granxr  # noqa: F401

    base, rad, length = packing(n)

    def lazy_ds(frames=frames):
        parts = [
            da.from_delayed(dask.delayed(frame_positions)(n, k), base.shape, float)
            for k in range(frames)
        ]
        pos = da.stack(parts).rechunk({0: 1, 1: -1, 2: -1})
        return xr.Dataset(
            {c: (("frame", "particle"), pos[:, :, k]) for k, c in enumerate("xyz")}
            | {
                "radius": (
                    ("frame", "particle"),
                    da.broadcast_to(rad, (frames, len(rad))).rechunk({0: 1}),
                )
            },
            coords={"frame": np.arange(frames), "particle": np.arange(len(rad))},
            attrs={"boundary": "pp pp pp"},
        ).assign(
            box_lo=(("frame", "spatial"), np.zeros((frames, 3))),
            box_hi=(("frame", "spatial"), np.tile(length, (frames, 1))),
        )

    # one thread per task everywhere: the speed-up is then the workers' own
    import numba

    numba.set_num_threads(1)
    os.environ["NUMBA_NUM_THREADS"] = "1"  # inherited by the worker processes
    rows = []
    with dask.config.set(scheduler="synchronous"):
        lazy_ds(2).gran.coordination().compute()  # warm-up
        t0 = time.perf_counter()
        serial = lazy_ds().gran.coordination().compute()
    t_serial = time.perf_counter() - t0
    rows.append(f"| synchronous scheduler, 1 process, 1 thread | {t_serial:.2f} | 1.00 |")
    with (
        distributed.LocalCluster(
            n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None
        ) as cluster,
        distributed.Client(cluster) as client,
    ):
        client.run(_warm_up)  # load the JIT-compiled kernels in every worker first
        lazy_ds(4).gran.coordination().compute()  # and warm the scheduler and workers
        t0 = time.perf_counter()
        par = lazy_ds().gran.coordination().compute()
        t_dist = time.perf_counter() - t0
    assert np.array_equal(serial.values, par.values)
    rows.append(
        f"| dask.distributed LocalCluster, 2 workers x 1 thread | {t_dist:.2f} | "
        f"{t_serial / t_dist:.2f} |"
    )
    return rows


# ----------------------------------------------------------------- main ----


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--sizes", type=int, nargs="+", default=[10_000, 100_000, 1_000_000])
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument(
        "--pygran-max",
        type=int,
        default=100_000,
        help="largest size PyGran runs at (it loops over pairs in Python)",
    )
    ap.add_argument("--dask-frames", type=int, default=50)
    ap.add_argument("--dask-particles", type=int, default=100_000)
    ap.add_argument("--timeout", type=int, default=900)
    ap.add_argument("--update-readme", action="store_true")
    ap.add_argument("--dask-only", action="store_true", help="only the dask run (no README)")
    ap.add_argument("--worker", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.worker:
        n, periodic, repeat, threads, tools = json.loads(args.worker)
        print(json.dumps(worker(n, periodic, repeat, threads, tools)))
        return

    if args.dask_only:
        print("\n".join(dask_run(args.dask_particles, args.dask_frames)))
        return

    lines = []
    plan, results = [], {}
    for n in args.sizes:
        for periodic in (False, True):
            one_core = [
                t
                for t in TOOLS
                if not (t.startswith("PyGran") and (n > args.pygran_max or periodic))
            ]
            two_core = ["granxr find_pairs", "OVITO CutoffNeighborFinder"]
            for threads, tools in ((1, one_core), (2, two_core)):
                got = spawn(n, periodic, args.repeat, threads, tools, args.timeout)
                for tool in tools:
                    plan.append((n, periodic, tool, threads))
                    results[(n, periodic, tool, threads)] = got[tool]
                    print(n, periodic, tool, threads, got[tool], file=sys.stderr, flush=True)

    lines.append(
        "| N | box | tool | cores | ms | CPU ms | pairs | same pairs "
        "| time / granxr (1 core) | CPU / granxr |"
    )
    lines.append("|---|---|---|---|---|---|---|---|---|---|")
    for n, periodic, tool, threads in plan:
        res = results[(n, periodic, tool, threads)]
        ref = results.get((n, periodic, "granxr find_pairs", 1), {})
        box = "periodic" if periodic else "walls"
        if "error" in res:
            lines.append(f"| {n} | {box} | {tool} | {threads} | fails: {res['error']} | | | | | |")
            continue
        same = (
            "yes"
            if res["digest"] == ref.get("digest")
            else f"**no** ({res['pairs'] - ref.get('pairs', 0):+d} pairs)"
        )
        ratio = res["median"] / ref["median"] if "median" in ref else float("nan")
        cpu_ratio = (
            res["cpu_median"] / ref["cpu_median"]
            if threads == 1 and "cpu_median" in ref
            else float("nan")
        )
        cpu = f"{res['cpu_median'] * 1e3:.1f}" if threads == 1 else "(2 threads)"
        lines.append(
            f"| {res['n']} | {box} | {tool} | {threads} | {res['median'] * 1e3:.1f} | "
            f"{cpu} | {res['pairs']} | {same} | {ratio:.2f} | "
            + (f"{cpu_ratio:.2f} |" if threads == 1 else " |")
        )

    scaling = [
        "",
        "Scaling (granxr find_pairs, one core, walls): time per particle",
        "",
        "| N | ms | ns / particle |",
        "|---|---|---|",
    ]
    for n in args.sizes:
        res = results.get((n, False, "granxr find_pairs", 1), {})
        if "median" in res:
            scaling.append(
                f"| {res['n']} | {res['median'] * 1e3:.1f} | {res['median'] / res['n'] * 1e9:.0f} |"
            )
    lines += scaling
    if args.dask_frames:
        lines += [
            "",
            f"coordination() over {args.dask_frames} frames of "
            f"{packing(args.dask_particles)[0].shape[0]} particles (periodic), frames "
            "generated lazily per task:",
            "",
            "| scheduler | s | speed-up |",
            "|---|---|---|",
        ]
        try:
            lines += dask_run(args.dask_particles, args.dask_frames)
        except Exception as err:  # report, do not hide
            lines.append(f"| dask run failed: {type(err).__name__}: {err} | | |")

    import platform

    versions = []
    for mod in ("numpy", "scipy", "numba", "ovito", "freud", "pygran"):
        try:
            m = __import__(mod)
            versions.append(f"{mod} {getattr(m, '__version__', getattr(m, 'version', '?'))}")
        except Exception:
            versions.append(f"{mod} not installed")
    command = (
        "python benchmarks/bench_analysis.py "
        + " ".join(a for a in sys.argv[1:] if a != "--update-readme")
        + " --update-readme"
    )
    section = "\n".join(
        [
            HEADING,
            "",
            "Contacts (every pair with overlap > 0) in one frame of a dense polydisperse packing "
            "(jittered FCC, ~6 contacts per grain); median of "
            f"{args.repeat} runs after a warm-up (PyGran: 1 run), the tools of a row group "
            "timed round-robin in one process; one-core rows pinned with `taskset -c 0`. "
            "Measured while other jobs ran on the machine (2 cores, Python "
            f"{platform.python_version()}; {', '.join(versions)}). 'same pairs' compares the "
            "sorted (i, j) set with granxr's; 'CPU ms' is the process CPU time of the one-core "
            "runs, less sensitive than wall time to the other jobs.",
            "",
            "```",
            command,
            "```",
            "",
            *lines,
            "",
            NOTES,
            "",
        ]
    )
    print(section)
    if args.update_readme:
        _harness.update_readme(HEADING, section)


if __name__ == "__main__":
    main()
