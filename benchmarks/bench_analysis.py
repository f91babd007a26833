"""Contacts and per-frame analyses as a user meets them: granxr against OVITO, scipy, freud.

Part 1, contacts in one frame of a dense polydisperse packing (jittered FCC, ~6 contacts per
grain; ``--particles``, default 100,000), walls and periodic, on one core (``taskset -c 0``,
every thread pool at 1): granxr's bare pair search (``find_pairs``) and ``ds.gran.contacts()``
beside OVITO's ``CutoffNeighborFinder``, scipy's ``cKDTree.query_pairs`` and freud's
``AABBQuery`` (when installed). Each tool is timed

* warm, in one process per box after four warm-up calls (JIT load, imports, caches), the
  tools round-robin so load changes hit all alike; and
* as a whole fresh process (``python -c``: interpreter, imports, the packing loaded, one
  call), rounds interleaving the tools, beside a process that only loads the packing.

Every tool returns its touching pairs (``r_i + r_j - d > 0``) as ``i < j``; the sorted pair
set is compared with the numpy oracle (``find_pairs(..., backend="numpy")``) and the run
stops (AssertionError) if a granxr pair set differs.

Part 1b, the same two granxr calls on 1 and 2 threads (option ``parse_threads``), warm, in
one process that is neither pinned nor given the one-thread environment (as a user runs it),
with OVITO on its default threads in a process of its own; pair sets checked equal. Again in
a process where glibc keeps the memory it frees (``MALLOC_MMAP_THRESHOLD_`` and
``MALLOC_TRIM_THRESHOLD_``), with the page faults per call beside each row.

Part 2, ``coordination()`` over the frames of a large dump (bench_read.py's full size:
100,000 particles x 50 frames x 19 columns, ~800 MB, generated once in ``benchmarks/_data``)
opened with ``chunks={"frame": 1}``, so that every task parses its frame from the file on the
worker: one process (dask's synchronous scheduler) against ``dask.distributed.LocalCluster``
with 1 and 2 worker processes of one thread, started with dask's default worker environment
and without its ``MALLOC_TRIM_THRESHOLD_`` (checked in each worker's start environment), all
columns and the 4 it needs (``columns=``), rounds interleaved, results checked equal. The
machine's load average is printed with it.

Part 3, per-call time of the per-frame analyses a user calls most (``contacts()``,
``overlaps()``, ``coordination()``, ``kinetic_energy()``, ``granular_temperature()``,
``center_of_mass()``, ``radius_of_gyration()``, ``density_profile('z')``,
``packing_fraction()``, ``rdf()``, ``select()`` of a query string) on small real LIGGGHTS
frames kept with the tests (827 and 634 particles), warm, on one core, beside OVITO and
cKDTree searching the same frame's touching pairs (checked equal to granxr's).

Usage::

    nice -n 5 python benchmarks/bench_analysis.py --update-readme
    python benchmarks/bench_analysis.py --particles 10000 --rounds 2 --dask-frames 6  # quick
    python benchmarks/bench_analysis.py --no-contacts --dask-frames 0  # part 3 only
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import resource
import shutil
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import _harness  # noqa: E402  (the benchmarks' shared timing and README helpers)

HERE = Path(__file__).resolve().parent
DATA = HERE / "_data"
HEADING = "## Neighbours"
ONE_CORE_ENV = {
    "NUMBA_NUM_THREADS": "1",
    "OMP_NUM_THREADS": "1",
    "OPENBLAS_NUM_THREADS": "1",
    "MKL_NUM_THREADS": "1",
    "OVITO_THREAD_COUNT": "1",
}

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


def run_oracle(pos, rad, length, periodic):
    from granxr.analysis.geometry import SimulationBox
    from granxr.analysis.neighbors import find_pairs

    box = SimulationBox.from_lohi([0, 0, 0], length, None, (periodic,) * 3)

    def go():
        i, j, _ = find_pairs(pos, box, 2 * rad.max(), radii=rad, backend="numpy")
        return i, j

    return go


TOOLS = {
    "granxr find_pairs": run_granxr,
    "granxr ds.gran.contacts()": run_granxr_dataset,
    "OVITO CutoffNeighborFinder": run_ovito,
    "scipy cKDTree.query_pairs": run_ckdtree,
    "freud AABBQuery": run_freud,
}
GRANXR = ("granxr find_pairs", "granxr ds.gran.contacts()")
WARMUP = 4  # the first call loads the C pair search; the rest settle allocator and caches


def warm_worker(n: int, periodic: bool, rounds: int) -> dict:
    """Warm in-process timings of every tool, round-robin; digests of their pair sets."""
    pos, rad, length = packing(n)
    oracle = run_oracle(pos, rad, length, periodic)()
    out = {"oracle": digest(*oracle), "oracle_pairs": int(len(oracle[0])), "n": len(pos)}
    runners = {}
    for tool, make in TOOLS.items():
        try:
            go = make(pos, rad, length, periodic)
            for _ in range(WARMUP):
                found = go()
            runners[tool] = go
            out[tool] = {"digest": digest(*found), "pairs": int(len(found[0])), "times": []}
        except Exception as err:  # a peer that does not install or run: say so
            out[tool] = {"error": f"{type(err).__name__}: {err}"[:100]}
    for _ in range(rounds):
        for tool, go in runners.items():
            t0 = time.perf_counter()
            go()
            out[tool]["times"].append(time.perf_counter() - t0)
    return out


def pinned(cmd: list[str]) -> list[str]:
    return ["taskset", "-c", "0", *cmd] if shutil.which("taskset") else cmd


def spawn_warm(n: int, periodic: bool, rounds: int, timeout: int) -> dict:
    cmd = pinned([sys.executable, __file__, "--worker", json.dumps([n, periodic, rounds])])
    env = dict(os.environ, **ONE_CORE_ENV)
    out = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=timeout)
    if out.returncode != 0:
        raise RuntimeError(f"warm worker failed: {out.stderr.strip()[-2000:]}")
    return json.loads(out.stdout.strip().splitlines()[-1])


def fresh_code(n: int, periodic: bool, tool: str | None) -> str:
    """A whole process: pin to core 0, load the packing, call the tool once (None: no call)."""
    call = "" if tool is None else f"B.TOOLS[{tool!r}](pos, rad, length, {periodic!r})()\n"
    return (
        "import os, sys\n"
        "os.sched_setaffinity(0, {0})\n"
        f"sys.path.insert(0, {str(HERE)!r})\n"
        "import bench_analysis as B\n"
        f"pos, rad, length = B.packing({n})\n" + call
    )


def contacts_part(n: int, rounds: int, timeout: int) -> list[str]:
    """Part 1: the table rows (warm and fresh, walls and periodic)."""
    packing(n)  # generated once, before anything is timed
    load = [os.getloadavg()[0]]
    warm = {p: spawn_warm(n, p, rounds, timeout) for p in (False, True)}
    for periodic, res in warm.items():
        for tool in GRANXR:  # the benchmark's own check: granxr finds the oracle's pairs
            assert res[tool].get("digest") == res["oracle"], (periodic, tool, res[tool])
    saved = {k: os.environ.get(k) for k in ONE_CORE_ENV}
    os.environ.update(ONE_CORE_ENV)  # inherited by the fresh processes
    try:
        cases = [(p, t) for p in (False, True) for t in TOOLS if "error" not in warm[p][t]]
        codes = {(p, t): fresh_code(n, p, t) for p, t in cases}
        codes[(None, None)] = fresh_code(n, False, None)
        for code in codes.values():  # bytecode and page cache, not counted
            _harness.time_fresh_process(code, 1, warmup=0)
        fresh = {key: [] for key in codes}
        for _ in range(rounds):
            for key, code in codes.items():
                fresh[key].append(_harness.time_fresh_process(code, 1, warmup=0).median)
            load.append(os.getloadavg()[0])
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v
    base = _harness.spread(fresh[(None, None)])
    rows = [
        f"Contacts in one frame of {warm[False]['n']:,} particles, one core; load average "
        f"{min(load):.1f}-{max(load):.1f} during the run (2 cores, shared). A fresh process "
        f"that only imports numpy and loads the packing takes {base.median:.2f} s "
        f"({base.low:.2f}-{base.high:.2f}); 'fresh - that' is the tool's own first call "
        "with its imports.",
        "",
        "| box | tool | warm ms, median (min-max) | speed vs OVITO, warm | fresh process s "
        "(min-max) | fresh - that, s | pairs | same pairs as the numpy oracle |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for periodic in (False, True):
        res = warm[periodic]
        box = "periodic" if periodic else "walls"
        ovito = res["OVITO CutoffNeighborFinder"]
        t_ovito = _harness.spread(ovito["times"]).median if "times" in ovito else float("nan")
        for tool in TOOLS:
            r = res[tool]
            if "error" in r:
                rows.append(f"| {box} | {tool} | not run: {r['error']} | | | | | |")
                continue
            w = _harness.spread(r["times"])
            f = _harness.spread(fresh[(periodic, tool)])
            same = (
                "yes"
                if r["digest"] == res["oracle"]
                else (f"**no** ({r['pairs'] - res['oracle_pairs']:+d} pairs)")
            )
            rows.append(
                f"| {box} | {tool} | {w.ms()} | {t_ovito / w.median:.2f}x | "
                f"{f.median:.2f} ({f.low:.2f}-{f.high:.2f}) | {f.median - base.median:.2f} | "
                f"{r['pairs']} | {same} |"
            )
    return rows


# -------------------------------------------------------------- threads ----


def threads_worker(n: int, rounds: int, peer: bool) -> dict:
    """Warm, unpinned, the environment as a user has it: granxr on 1 and 2 threads, or OVITO.

    OVITO runs in a process of its own (``peer``): its worker threads keep spinning for a
    while after each call, which slowed the granxr calls after it by up to 20% when both ran
    in one process.
    """
    import granxr

    out = {}
    for periodic in (False, True):
        pos, rad, length = packing(n)
        if peer:
            name = "OVITO CutoffNeighborFinder"
            try:
                runs = {(name, 0): TOOLS[name](pos, rad, length, periodic)}
            except Exception as err:  # not installed: say so
                out[f"{periodic}|{name}|0"] = {"error": f"{type(err).__name__}: {err}"[:100]}
                continue
        else:
            runs = {
                (tool, threads): TOOLS[tool](pos, rad, length, periodic)
                for tool in GRANXR
                for threads in (1, 2)
            }
        times = {key: [] for key in runs}
        faults = {key: [] for key in runs}
        digests = {}
        for key, go in runs.items():
            with granxr.set_options(parse_threads=max(key[1], 1)):
                for _ in range(WARMUP):
                    found = go()
            digests[key] = digest(*found)
        for _ in range(rounds):
            for key, go in runs.items():
                with granxr.set_options(parse_threads=max(key[1], 1)):
                    f0 = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
                    t0 = time.perf_counter()
                    go()
                    times[key].append(time.perf_counter() - t0)
                    faults[key].append(resource.getrusage(resource.RUSAGE_SELF).ru_minflt - f0)
        for (tool, threads), t in times.items():
            out[f"{periodic}|{tool}|{threads}"] = {
                "times": t,
                "faults": faults[(tool, threads)],
                "digest": digests[(tool, threads)],
            }
    return out


# glibc keeps the memory a process frees (no block served from fresh mmap pages, no trim)
KEEP_MEMORY_ENV = {"MALLOC_MMAP_THRESHOLD_": str(2**30), "MALLOC_TRIM_THRESHOLD_": str(2**30)}


def threads_part(n: int, rounds: int, timeout: int) -> list[str]:
    """Part 1b: the same searches on 1 and 2 threads (warm, not pinned), OVITO beside them."""
    load = [os.getloadavg()[0]]
    res: dict[str, dict] = {"user": {}, "keep": {}}
    for peer, env in ((False, "user"), (False, "keep"), (True, "user")):
        cmd = [sys.executable, __file__, "--threads-worker", json.dumps([n, rounds, peer])]
        environ = dict(os.environ, **KEEP_MEMORY_ENV) if env == "keep" else None
        done = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, env=environ)
        if done.returncode != 0:
            raise RuntimeError(f"threads worker failed: {done.stderr.strip()[-2000:]}")
        res[env].update(json.loads(done.stdout.strip().splitlines()[-1]))
        load.append(os.getloadavg()[0])
    rows = [
        f"The same searches on 1 and 2 threads (option `parse_threads`), warm, in one process "
        "that is not pinned to a core and keeps the environment as a user has it (OpenBLAS "
        f"on its default threads); OVITO on its default threads in a process of its own; "
        f"{rounds} interleaved rounds; load average {min(load):.1f}-{max(load):.1f} (2 cores, "
        "shared). The rows 'glibc keeps freed memory' are the same calls in a process started "
        "with `MALLOC_MMAP_THRESHOLD_` and `MALLOC_TRIM_THRESHOLD_` at 1 GiB: on this virtual "
        "machine the first touch of a fresh page costs ~5 us, and with glibc's defaults the "
        "arrays a call returns come in fresh pages every call (page faults per call, median).",
        "",
        "| box | tool | 1 thread ms | 2 threads ms | speed-up | same pairs on 1 and 2 "
        "| page faults per call, 1 / 2 threads |",
        "|---|---|---|---|---|---|---|",
    ]
    ms = lambda t: f"{t.median * 1e3:.1f} ({t.low * 1e3:.1f}-{t.high * 1e3:.1f})"  # noqa: E731
    for periodic in (False, True):
        box = "periodic" if periodic else "walls"
        for env, label in (("user", ""), ("keep", ", glibc keeps freed memory")):
            for tool in GRANXR:
                one = res[env][f"{periodic}|{tool}|1"]
                two = res[env][f"{periodic}|{tool}|2"]
                a, b = _harness.spread(one["times"]), _harness.spread(two["times"])
                same = "yes" if one["digest"] == two["digest"] else "NO"
                pf = f"{np.median(one['faults']):.0f} / {np.median(two['faults']):.0f}"
                rows.append(
                    f"| {box} | {tool}{label} | {ms(a)} | {ms(b)} | {a.median / b.median:.2f} "
                    f"| {same} | {pf} |"
                )
        res_ovito = res["user"]
        ovito = res_ovito.get(f"{periodic}|OVITO CutoffNeighborFinder|0", {})
        if "times" in ovito:
            rows.append(
                f"| {box} | OVITO CutoffNeighborFinder (its default threads) | | "
                f"{ms(_harness.spread(ovito['times']))} | | | |"
            )
        elif ovito:
            rows.append(f"| {box} | OVITO CutoffNeighborFinder | not run: {ovito['error']} | ||||")
    return rows


# ----------------------------------------------------------------- dask ----

FOUR = ["x", "y", "z", "radius"]

NOTES = (
    "Notes: the pair search is the C kernel (`backend='auto'` when it is built), loaded "
    "with ctypes in a few milliseconds at a process's first search, so the fresh rows show "
    "imports plus one search, the warm rows the same kernel again. freud computes in float32 "
    "(a few pairs at exactly touching distance may differ) and has no pair queries in "
    "non-periodic boxes; PyGran is no longer timed here (its pair loop is in Python: seconds "
    "per 100k frame). In the dask rows each frame chunk is one task that reads the frame "
    "(parsed once for all the variables opened) and analyses it "
    "(`granxr.analysis._fused`), so a frame is parsed on one worker ('frames parsed' = 50). "
    "The 1-process row already parses a frame's rows and searches its pairs on 2 threads "
    "(`parse_threads`), so it uses both cores too."
)


def _warm_worker_kernels(path: str) -> None:
    """Load the parse and pair kernels in a worker (as a long-lived cluster has them)."""
    import granxr
    from granxr.analysis.neighbors import find_pairs

    find_pairs(np.random.default_rng(0).random((5000, 3)), None, 0.05, backend="c")
    granxr.open_trajectory(path)["x"].isel(frame=0).load()
    _clear_frames()


def _started_with(name: str) -> bool:
    """Whether this process started with environment variable ``name`` (what glibc read)."""
    with open("/proc/self/environ", "rb") as fh:
        return any(v.split(b"=", 1)[0] == name.encode() for v in fh.read().split(b"\0"))


def _clear_frames() -> None:
    from granxr import _cache

    _cache.FRAMES.clear()


def _frames_cached() -> int:
    from granxr import _cache

    return len(_cache.FRAMES)


def big_dump() -> Path:
    import bench_read

    n, frames, columns = bench_read.SIZES["full"]
    path = DATA / f"bench_{n}x{frames}.dump"
    if not path.exists():
        DATA.mkdir(exist_ok=True)
        bench_read.generate(path, n, frames, columns)
    return path


def dask_part(frames: int, rounds: int) -> list[str]:
    """Part 2: coordination() over dump frames, one process vs LocalCluster of 1 and 2 workers."""
    import dask
    import distributed

    import granxr

    path = big_dump()
    granxr.open_trajectory(path)  # the frame index on disk before anything is timed
    os.environ.update(ONE_CORE_ENV)  # one thread per task, inherited by the workers

    def analysis(columns, nframes=frames):
        ds = granxr.open_trajectory(path, chunks={"frame": 1}, columns=columns)
        return ds.isel(frame=slice(0, nframes)).gran.coordination()

    results, times, parsed = {}, {}, {}
    load = [os.getloadavg()[0]]
    trim_env = "MALLOC_TRIM_THRESHOLD_"
    names = {
        (1, True): "LocalCluster 1 worker",
        (2, True): "LocalCluster 2 workers",
        (1, False): "LocalCluster 1 worker, MALLOC_TRIM_THRESHOLD_ unset",
        (2, False): "LocalCluster 2 workers, MALLOC_TRIM_THRESHOLD_ unset",
    }
    configs = ["1 process (synchronous)", *names.values()]

    def start(k: int, trim: bool):
        """A cluster of ``k`` workers, with dask's default worker environment or without its
        MALLOC_TRIM_THRESHOLD_ (which also fixes glibc's mmap threshold: every large array
        then comes in fresh pages). The nanny writes the variable into this process's
        os.environ too, so it is removed again: children must not inherit it."""
        had = os.environ.pop(trim_env, None)
        key = "distributed.nanny.pre-spawn-environ." + trim_env
        try:
            with dask.config.set({} if trim else {key: None}):
                cluster = distributed.LocalCluster(
                    n_workers=k, threads_per_worker=1, processes=True, dashboard_address=None
                )
        finally:
            os.environ.pop(trim_env, None)
            if had is not None:
                os.environ[trim_env] = had
        client = distributed.Client(cluster, set_as_default=False)
        seen = set(client.run(_started_with, trim_env).values())  # as the row says
        assert seen == {trim}, (k, trim, seen)
        client.run(_warm_worker_kernels, str(path))
        analysis(FOUR, 2).compute(scheduler=client)
        return cluster, client

    with dask.config.set(scheduler="synchronous"):
        _warm_worker_kernels(str(path))
        analysis(FOUR, 2).compute()
    # one cluster alive at a time, started afresh each round: idle clusters beside the one
    # timed slowed it by ~20% (their schedulers and nannies share this process)
    for _ in range(rounds):
        for config in configs:
            cluster = client = None
            if not config.startswith("1 process"):
                cluster, client = start(*{v: k for k, v in names.items()}[config])
            try:
                for label, columns in (("all 19 columns", None), ("4 columns", FOUR)):
                    key = (label, config)
                    if client is None:
                        _clear_frames()
                        t0 = time.perf_counter()
                        with dask.config.set(scheduler="synchronous"):
                            z = analysis(columns).compute()
                        times.setdefault(key, []).append(time.perf_counter() - t0)
                        _clear_frames()
                    else:
                        client.run(_clear_frames)
                        t0 = time.perf_counter()
                        z = analysis(columns).compute(scheduler=client)
                        times.setdefault(key, []).append(time.perf_counter() - t0)
                        parsed[key] = sum(client.run(_frames_cached).values())
                        client.run(_clear_frames)
                    ref = results.setdefault(label, z.values)
                    assert np.array_equal(ref, z.values, equal_nan=True), key
                    load.append(os.getloadavg()[0])
            finally:
                if client is not None:
                    client.close()
                    cluster.close()
    rows = [
        f"coordination() over {frames} frames of a {path.stat().st_size / 1e6:.0f} MB dump "
        "(100,000 particles x 19 columns, `chunks={'frame': 1}`: each task parses its frame "
        f"from the file on its worker); {rounds} interleaved rounds, each cluster started "
        "afresh in each round and alone (warmed up first); load average "
        f"{min(load):.1f}-{max(load):.1f} during the run (2 cores, shared). 'frames parsed' "
        "counts the frames in the workers' caches after the run (one task per frame chunk "
        "reads and analyses it: each frame is parsed on one worker). The clusters' workers "
        "have dask's default environment (`distributed.nanny.pre-spawn-environ`: "
        "`MALLOC_TRIM_THRESHOLD_=65536`, one BLAS thread) or that environment without "
        "`MALLOC_TRIM_THRESHOLD_` (`dask.config.set({'distributed.nanny.pre-spawn-environ."
        "MALLOC_TRIM_THRESHOLD_': None})` before the cluster starts).",
        "",
        "| columns opened | scheduler | s, median (min-max) | speed-up vs 1 process | "
        "frames parsed |",
        "|---|---|---|---|---|",
    ]
    for label in ("all 19 columns", "4 columns"):
        one = _harness.spread(times[(label, "1 process (synchronous)")]).median
        for config in configs:
            t = _harness.spread(times[(label, config)])
            rows.append(
                f"| {label} | {config} | {t.median:.2f} ({t.low:.2f}-{t.high:.2f}) | "
                f"{one / t.median:.2f} | {parsed.get((label, config), frames)} |"
            )
    return rows


# ---------------------------------------------------------- small frames ----

REPO = HERE.parent
# small real LIGGGHTS frames kept with the tests: (file, frame)
SMALL_FRAMES = {
    "chute_wear frame 6 (ff ff ff)": ("tests/data/traj/chute_wear/dump.chute", 6),
    "periodic_bed frame 5 (pp pp fm)": ("tests/data/traj/periodic_bed/dump.periodic_bed", 5),
}
NEIGHBOUR_CALLS = ("contacts()", "overlaps()", "coordination()")
SMALL_CALLS = (
    *NEIGHBOUR_CALLS,
    "kinetic_energy()",
    "granular_temperature()",
    "center_of_mass()",
    "radius_of_gyration()",
    "density_profile('z')",
    "packing_fraction()",
    "rdf()",
    "select('z > median')",
)


def small_frame(path: str, k: int):
    """One frame of a small real dump, loaded (numpy-backed), and its touching pairs' inputs."""
    import granxr

    return granxr.open_trajectory(REPO / path).isel(frame=k).load()


def small_calls(frame, backend: str) -> dict:
    """Per-frame ``.gran`` analyses of a session (those the frame lacks inputs for: left out)."""
    from granxr.errors import MissingVariableError

    g = frame.gran
    query = f"z > {float(np.nanmedian(frame['z'].values))!r}"
    calls = {
        "contacts()": lambda: g.contacts(backend=backend, progress=False),
        "overlaps()": lambda: g.overlaps(backend=backend, progress=False),
        "coordination()": lambda: g.coordination(backend=backend),
        "kinetic_energy()": g.kinetic_energy,
        "granular_temperature()": g.granular_temperature,
        "center_of_mass()": g.center_of_mass,
        "radius_of_gyration()": g.radius_of_gyration,
        "density_profile('z')": lambda: g.density_profile("z"),
        "packing_fraction()": g.packing_fraction,
        "rdf()": g.rdf,
        "select('z > median')": lambda: g.select(query),
    }
    usable = {}
    for name, call in calls.items():
        try:
            call()
        except MissingVariableError:
            continue
        usable[name] = call
    return usable


def small_peers(frame) -> dict:
    """OVITO and cKDTree searching the same frame's touching pairs (particle ids, i < j)."""
    from granxr.analysis.geometry import periodic_flags

    keep = np.isfinite(frame["x"].values)
    pos = np.stack([frame[c].values[keep] for c in "xyz"], axis=1)
    rad = frame["radius"].values[keep]
    ids = frame["particle"].values[keep]
    lo, hi = frame["box_lo"].values, frame["box_hi"].values
    pbc = periodic_flags(frame.attrs.get("boundary"))
    cutoff = 2 * rad.max()
    peers = {}
    try:
        from ovito.data import CutoffNeighborFinder, DataCollection

        data = DataCollection()
        data.create_cell(np.column_stack([np.diag(hi - lo), lo]), pbc=pbc)
        data.create_particles(count=len(pos)).create_property("Position", data=pos)

        def ovito():
            idx, vec = CutoffNeighborFinder(cutoff, data).find_all()
            half = idx[:, 0] < idx[:, 1]
            i, j = touching(*idx[half].T, np.linalg.norm(vec[half], axis=1), rad)
            return ids[i], ids[j]

        peers["OVITO CutoffNeighborFinder"] = ovito
    except Exception as err:  # a peer that does not install or run: say so
        peers["OVITO CutoffNeighborFinder"] = f"{type(err).__name__}: {err}"[:80]
    if any(pbc):  # cKDTree wraps every dimension or none
        peers["scipy cKDTree.query_pairs"] = "not run: cKDTree has no mixed boundaries"
    else:
        from scipy.spatial import cKDTree

        def ckdtree():
            pairs = cKDTree(pos).query_pairs(cutoff, output_type="ndarray")
            i, j = pairs[:, 0], pairs[:, 1]
            i, j = touching(i, j, np.linalg.norm(pos[j] - pos[i], axis=1), rad)
            return ids[i], ids[j]

        peers["scipy cKDTree.query_pairs"] = ckdtree
    return peers


def small_worker(calls: int, rounds: int) -> dict:
    """Warm per-call times on the small frames: granxr (the C pair search; the numpy kernel
    beside it, the search without a compiler) and the peers, round-robin."""
    from granxr.analysis import _cells

    _cells.compile_kernels()  # load the C pair search kernels
    out = {}
    for label, (path, k) in SMALL_FRAMES.items():
        frame = small_frame(path, k)
        runners = {}
        for name, call in small_calls(frame, "auto").items():
            runners[("granxr", name)] = call
        for name, call in small_calls(frame, "numpy").items():
            if name in NEIGHBOUR_CALLS:
                runners[("granxr numpy kernel", name)] = call
        c = runners[("granxr", "contacts()")]()
        res = {"n": int(np.isfinite(frame["x"].values).sum()), "times": {}, "same": {}}
        res["pairs"] = int(c.sizes["contact"])
        mine = digest(c.i.values, c.j.values)
        for peer, go in small_peers(frame).items():
            if isinstance(go, str):
                res["same"][peer] = go
                continue
            runners[(peer, "contacts()")] = go
            res["same"][peer] = digest(*go()) == mine
        for _ in range(3):  # warm-up: imports, caches
            for go in runners.values():
                go()
        times = {key: [] for key in runners}
        for _ in range(rounds):
            for key, go in runners.items():
                t0 = time.perf_counter()
                for _ in range(calls):
                    go()
                times[key].append((time.perf_counter() - t0) / calls)
        res["times"] = {f"{tool}|{name}": t for (tool, name), t in times.items()}
        out[label] = res
    out["c_pairs"] = _cells.c_available()
    return out


def small_part(calls: int, rounds: int, timeout: int) -> list[str]:
    """Part 3: per-call ms of the per-frame analyses on small real frames, warm."""
    cmd = pinned([sys.executable, __file__, "--small-worker", json.dumps([calls, rounds])])
    env = dict(os.environ, **ONE_CORE_ENV)
    load = [os.getloadavg()[0]]
    run = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=timeout)
    load.append(os.getloadavg()[0])
    if run.returncode != 0:
        raise RuntimeError(f"small-frame worker failed: {run.stderr.strip()[-2000:]}")
    res = json.loads(run.stdout.strip().splitlines()[-1])
    frames = [label for label in SMALL_FRAMES]
    rows = [
        f"Per-call time of the per-frame analyses on small real frames ({', '.join(frames)}; "
        f"{', '.join(str(res[f]['n']) for f in frames)} particles), warm, in one process on "
        f"one core: medians of {rounds} interleaved rounds of {calls} calls each (min-max "
        f"over the rounds); load average {min(load):.1f}-{max(load):.1f} (2 cores, shared). "
        "'granxr' is `frame.gran.<call>` with the C pair search; 'numpy kernel' is the "
        'search of an install without a C compiler (`backend="numpy"`, the same results). '
        "Peers search the same frame's touching "
        "pairs (a cell says so when they differ from granxr's).",
        "",
        "| call | tool | " + " | ".join(f"{f}, ms" for f in frames) + " |",
        "|---|---|" + "---|" * len(frames),
    ]
    keys = list(res[frames[0]]["times"])
    for f in frames[1:]:
        keys += [k for k in res[f]["times"] if k not in keys]
    keys.sort(key=lambda k: (SMALL_CALLS.index(k.split("|")[1]), k.split("|")[0] != "granxr"))
    for key in keys:
        tool, name = key.split("|")
        cells = []
        for f in frames:
            t = res[f]["times"].get(key)
            same = res[f]["same"].get(tool)
            if t is None:
                text = same if str(same).startswith("not run") else f"not run: {same}"
                cells.append(text if isinstance(same, str) else "-")
                continue
            s = _harness.spread(t)
            mark = "" if same in (None, True) else " (**other pairs**)"
            cells.append(f"{s.median * 1e3:.2f} ({s.low * 1e3:.2f}-{s.high * 1e3:.2f}){mark}")
        rows.append(f"| {name} | {tool} | " + " | ".join(cells) + " |")
    for f in frames:
        for peer, same in res[f]["same"].items():
            if isinstance(same, str) and not same.startswith("not run"):
                rows.append(f"| contacts() | {peer} | not run on {f}: {same} | |")
    return rows


# ----------------------------------------------------------------- main ----


def versions() -> str:
    import platform

    found = [f"Python {platform.python_version()}"]
    for mod in ("numpy", "scipy", "numba", "ovito", "freud", "dask", "distributed"):
        try:
            m = __import__(mod)
            found.append(f"{mod} {getattr(m, '__version__', getattr(m, 'version', '?'))}")
        except Exception:
            found.append(f"{mod} not installed")
    return ", ".join(found)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--particles", type=int, default=100_000)
    ap.add_argument("--rounds", type=int, default=5, help="interleaved rounds (median)")
    ap.add_argument("--dask-frames", type=int, default=50, help="0: no dask part")
    ap.add_argument("--dask-rounds", type=int, default=3)
    ap.add_argument("--no-contacts", action="store_true", help="leave out part 1")
    ap.add_argument("--small-rounds", type=int, default=7, help="part 3 rounds; 0: no part 3")
    ap.add_argument("--small-calls", type=int, default=50, help="part 3 calls per round")
    ap.add_argument("--timeout", type=int, default=900)
    ap.add_argument("--update-readme", action="store_true")
    ap.add_argument("--worker", help=argparse.SUPPRESS)
    ap.add_argument("--small-worker", help=argparse.SUPPRESS)
    ap.add_argument("--threads-worker", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.threads_worker:
        print(json.dumps(threads_worker(*json.loads(args.threads_worker))))
        return
    if args.worker:
        n, periodic, rounds = json.loads(args.worker)
        print(json.dumps(warm_worker(n, periodic, rounds)))
        return
    if args.small_worker:
        print(json.dumps(small_worker(*json.loads(args.small_worker))))
        return
    rows = [] if args.no_contacts else contacts_part(args.particles, args.rounds, args.timeout)
    if not args.no_contacts:
        rows += ["", *threads_part(args.particles, args.rounds, args.timeout)]
    if args.dask_frames:
        rows += ["", *dask_part(args.dask_frames, args.dask_rounds)]
    if args.small_rounds:
        rows += ["", *small_part(args.small_calls, args.small_rounds, args.timeout)]
    argv = [a for a in sys.argv[1:] if a != "--update-readme"]
    command = "nice -n 5 python benchmarks/bench_analysis.py " + " ".join(argv)
    section = "\n".join(
        [
            HEADING,
            "",
            "Made by `benchmarks/bench_analysis.py` (its docstring says what each row times) "
            f"on a shared 2-core machine ({versions()}). Ratios compare rows of the same run.",
            "",
            "```",
            command.strip() + " --update-readme",
            "```",
            "",
            *rows,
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
