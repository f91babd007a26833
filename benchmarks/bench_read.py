"""Reading LIGGGHTS text dumps as a user meets it: fresh processes, peers in the same run.

Generates (once) a dump in LIGGGHTS' own format (``%g``, unsorted rows whose order changes per
frame, trailing spaces) under ``benchmarks/_data``: ``--size issue`` (the default) 40,000
particles x 20 frames x 15 columns (~116 MB, the size of issue 17), ``--size full`` 100,000 x 50
x 19 (~800 MB), ``--size small`` (or ``--small``) 10,000 x 10 x 19 (~16 MB). Every case runs as
a whole fresh process (``python -c``: interpreter, imports, loading the C row parser, first use;
as a script or a new notebook kernel meets it; Python's bytecode cached as an installed package
has it, in ``benchmarks/_data/pycache``) and, beside it and labelled, warm in one process after
a warm-up call. Rounds interleave the cases so changes in the machine's load hit all of them
alike; the table gives medians with their min-max spread, MB/s, the ratio to OVITO's full read
in the same run, and the fraction of ~1 GB/s per core (the best C++ float parsers) that is
reached. Cases:

* granxr full read (``open_trajectory(p).load()``, frame index on disk), 4 of the columns,
  the same read with the index rebuilt in the call (``refresh_index=True``), one middle frame,
  and the row parser alone on one frame (warm: the floor of the middle-frame read);
* peers, when installed: OVITO ``import_file`` + ``compute`` per frame, pandas' C parser per
  frame (frame offsets from granxr's index, given to it), MDAnalysis ``LAMMPSDUMP``, PyGran;
* the bare interpreter (``python -c pass``) and ``import granxr``, for what a process costs
  before it reads anything;
* peak memory of ``granxr convert`` (a subprocess).

Usage::

    python benchmarks/bench_read.py                  # issue size, 116 MB (a few minutes)
    python benchmarks/bench_read.py --size full      # 100,000 x 50 x 19 (~800 MB)
    python benchmarks/bench_read.py --small          # 10,000 x 10, about a minute
    python benchmarks/bench_read.py --update-readme  # and rewrite its README section
"""

from __future__ import annotations

import argparse
import os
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
COLUMNS15 = [c for c in COLUMNS if c not in ("ix", "iy", "iz", "mass")]
SIZES = {  # particles, frames, columns
    "small": (10_000, 10, COLUMNS),
    "issue": (40_000, 20, COLUMNS15),
    "full": (100_000, 50, COLUMNS),
}
INTS = ("id", "type", "ix", "iy", "iz")
FOUR = ["x", "y", "z", "radius"]
HEADING = "## Reading dumps"
PARSER_LIMIT_MB_S = 1000.0  # ~1 GB/s per core: the best C++ float parsers


def generate(path: Path, n: int, frames: int, columns=COLUMNS, seed: int = 0) -> None:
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
                f"ITEM: ATOMS {' '.join(columns)} \n"
            )
            keep = [COLUMNS.index(c) for c in columns]
            row = "".join("%d " if c in INTS else "%g " for c in columns) + "\n"
            table = np.column_stack([cols[j] for j in keep])
            ints = [k for k, c in enumerate(columns) if c in INTS]
            values = table.astype(object)
            values[:, ints] = table[:, ints].astype(int)
            fh.write("".join(row % tuple(r) for r in values.tolist()))
    os.replace(tmp, path)


# ---------------------------------------------------------------------------
# the cases: code for a fresh process, and a callable for the warm in-process figure


def clear_granxr_caches() -> None:
    from granxr import _cache
    from granxr.io.dump import index

    _cache.FRAMES.clear()
    index._MEMORY.clear()


def granxr_cases(path: Path, mid: int, columns) -> dict[str, tuple[str, object]]:
    """name -> (fresh-process code, warm callable or None)."""
    import granxr
    from granxr.io.dump.index import index_file, read_piece

    p = str(path)
    head = f"import granxr\np = {p!r}\n"

    def warm(**kw):
        def fn():
            clear_granxr_caches()
            ds = granxr.open_trajectory(path, **{k: v for k, v in kw.items() if k != "frame"})
            (ds.isel(frame=kw["frame"]) if "frame" in kw else ds).load()

        return fn

    def parse_one():
        read_piece(index_file(path), mid, list(dict.fromkeys(columns)))

    return {
        "granxr full read": (head + "granxr.open_trajectory(p).load()", warm()),
        f"granxr 4 of {len(columns)} columns": (
            head + f"granxr.open_trajectory(p, columns={FOUR!r}).load()",
            warm(columns=FOUR),
        ),
        "granxr full read, index rebuilt in the call": (
            head + "granxr.open_trajectory(p, refresh_index=True).load()",
            warm(refresh_index=True),
        ),
        "granxr one middle frame": (
            head + f"granxr.open_trajectory(p).isel(frame={mid}).load()",
            warm(frame=mid),
        ),
        "granxr row parser, one frame (all columns)": (None, parse_one),
    }


def peer_cases(path: Path, columns) -> dict[str, tuple[str, object] | str]:
    """OVITO, pandas, MDAnalysis and PyGran when they import (else a note)."""
    from granxr.io.dump.index import index_file

    idx = index_file(path)
    spans = [(int(a), int(b)) for a, b in zip(idx.offsets, idx.ends, strict=True)]
    p = str(path)
    code = {
        "ovito": (
            "import numpy as np\nfrom ovito.io import import_file\n"
            f"pipe = import_file({p!r}, multiple_frames=True)\n"
            "for k in range(pipe.source.num_frames):\n"
            "    np.asarray(pipe.compute(k).particles.positions)\n"
        ),
        "pandas": (
            "import io\nimport pandas as pd\n"
            f"with open({p!r}, 'rb') as fh:\n"
            f"    for a, b in {spans!r}:\n"
            "        fh.seek(a)\n"
            "        pd.read_csv(io.BytesIO(fh.read(b - a)), sep=' ', header=None,\n"
            f"                    usecols=range({len(columns)}), engine='c')\n"
        ),
        "MDAnalysis": (
            "import numpy as np\nimport MDAnalysis as mda\n"
            f"u = mda.Universe({p!r}, format='LAMMPSDUMP', dt=1.0)\n"
            "for ts in u.trajectory:\n"
            "    np.asarray(ts.positions)\n"
        ),
        "pygran": (
            "import contextlib, io\nimport numpy as np\nfrom pygran import analysis\n"
            "with contextlib.redirect_stdout(io.StringIO()):\n"
            f"    system = analysis.System(Particles={p!r})\n"
            "    for _ in system:\n"
            "        np.asarray(system.Particles.x)\n"
        ),
    }
    names = {
        "ovito": "OVITO import_file + compute per frame",
        "pandas": "pandas C parser per frame",
        "MDAnalysis": "MDAnalysis LAMMPSDUMP",
        "pygran": "PyGran analysis.System",
    }
    out: dict = {}
    for module, name in names.items():
        try:
            __import__(module)
        except Exception as exc:  # not installed or a broken install
            out[name] = f"not available ({type(exc).__name__})"
            continue
        src = code[module]
        out[name] = (src, lambda src=src, module=module: exec(compile(src, module, "exec"), {}))
    return out


BASELINES = {
    "python -c pass": "pass",
    "import granxr": "import granxr",
    "import granxr, open (index on disk)": None,  # filled in with the path
}


def run_rounds(cases: dict, rounds: int, fresh: bool) -> dict:
    """Times of every case, rounds interleaving the cases: name -> list of s, or a note."""
    times: dict = {name: [] for name in cases}
    argv = [sys.executable, "-c"]
    # bytecode cached, as an installed package has it (not in the checkout: under _data)
    env = {k: v for k, v in os.environ.items() if k != "PYTHONDONTWRITEBYTECODE"}
    env["PYTHONPYCACHEPREFIX"] = str(DATA / "pycache")
    for _ in range(rounds):
        for name, case in cases.items():
            if isinstance(case, str) or isinstance(times[name], str):
                times[name] = case if isinstance(case, str) else times[name]
                continue
            code, fn = case
            if (code if fresh else fn) is None:
                times[name] = "(warm only)" if fresh else "(fresh only)"
                continue
            t0 = time.perf_counter()
            try:
                if fresh:
                    subprocess.run([*argv, code], check=True, capture_output=True, env=env)
                else:
                    fn()
            except Exception as exc:  # a peer that cannot read the file
                err = getattr(exc, "stderr", b"") or b""
                last = err.decode(errors="replace").strip().splitlines()[-1:] or [str(exc)]
                times[name] = f"failed ({last[0][:80]})"
                continue
            times[name].append(time.perf_counter() - t0)
    return {k: (_harness.spread(v) if isinstance(v, list) else v) for k, v in times.items()}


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
        "import granxr.io.export.netcdf, granxr.io.dump._ckernel, netCDF4\n"
        "base = hwm()\n"
        "from granxr.cli import main\n"
        f"main(['convert', {str(path)!r}, {str(out)!r}, '--quiet'])\n"
        "print(base, hwm())\n"
    )
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    out.unlink(missing_ok=True)
    base, peak = (float(v) for v in res.stdout.split()[-2:])
    return peak, base


def heavy_imports(path: Path, mid: int) -> dict[str, list[str]]:
    """Which of the heavy modules a fresh process has imported after open and after a frame.

    Measured, not assumed: xarray imports some of them by itself (e.g. ``dask.array`` when a
    scalar ``isel`` indexes a dimension coordinate).
    """
    mods = ("pandas", "dask", "dask.array", "scipy", "numba")
    code = (
        "import sys, granxr\n"
        f"mods = {mods!r}\n"
        "have = lambda: ','.join(m for m in mods if m in sys.modules)\n"
        f"ds = granxr.open_trajectory({str(path)!r}); a = have()\n"
        f"ds.isel(frame={mid}).load(); print(a, '|', have())\n"
    )
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    opened, frame = (part.strip() for part in res.stdout.strip().splitlines()[-1].split("|"))
    return {"open": opened.split(",") if opened else [], "frame": frame.split(",") if frame else []}


# ---------------------------------------------------------------------------
# the table


def _s(t) -> str:
    if isinstance(t, str):
        return t
    return f"{t.median:.3f} ({t.low:.3f}-{t.high:.3f})"


def _ratio(ref, t) -> str:
    if isinstance(ref, str) or isinstance(t, str) or ref is None:
        return ""
    return f"{ref.median / t.median:.2f}x"


def _rate(mb: float, t) -> str:
    return "" if isinstance(t, str) else f"{mb / t.median:.0f}"


def _fraction(mb: float, t, cores: int) -> str:
    if isinstance(t, str):
        return ""
    return f"{mb / t.median / (PARSER_LIMIT_MB_S * cores):.2f}"


def build_table(meta: dict, fresh: dict, warm: dict, base: dict, memory, imports=None) -> str:
    size_mb, frames, n, rounds = meta["size_mb"], meta["frames"], meta["n"], meta["rounds"]
    ncols = meta["columns"]
    threads, ovito_name = meta["threads"], "OVITO import_file + compute per frame"
    ovito_fresh, ovito_warm = fresh.get(ovito_name), warm.get(ovito_name)
    frame_mb = size_mb / frames
    lines = [
        f"Dump: {n:,} particles x {frames} frames x {ncols} columns, {size_mb:.1f} MB "
        f"(`%g`, unsorted rows). {rounds} interleaved rounds; medians (min-max) in seconds. "
        "*Fresh*: a whole `python -c` process (interpreter, imports, first use); *warm*: the "
        "same call again in one process. Ratios are to OVITO's full read of the same kind "
        f'(fresh to fresh, warm to warm). "of 1 GB/s": MB/s over 1000 MB/s per core used '
        f"(granxr parses on `parse_threads` = {threads} threads here; peers on one).",
        "",
        "| case | fresh (s) | fresh MB/s | fresh vs OVITO | warm (s) | warm MB/s | "
        "warm vs OVITO | of 1 GB/s (fresh) |",
        "|---|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for name in fresh:
        one_frame = "middle" in name or "one frame" in name
        mb = frame_mb if one_frame else size_mb
        cores = threads if name.startswith("granxr") else 1
        f, w = fresh[name], warm[name]
        # a one-frame read is not compared with OVITO's full read
        of, ow = (None, None) if one_frame else (ovito_fresh, ovito_warm)
        lines.append(
            f"| {name} | {_s(f)} | {_rate(mb, f)} | {_ratio(of, f)} | {_s(w)} | "
            f"{_rate(mb, w)} | {_ratio(ow, w)} | {_fraction(mb, f, cores)} |"
        )
    for name, t in base.items():
        lines.append(f"| {name} (no read) | {_s(t)} | | | | | | |")
    peak, base_mb = memory
    lines.append(
        f"| `granxr convert` peak memory | {peak:.0f} MB | | | imports alone: {base_mb:.0f} MB; "
        f"one frame = {n * ncols * 8 / 1e6:.0f} MB of float64 | | | |"
    )
    lines += ["", *notes(meta, fresh, warm, base, imports)]
    return "\n".join(lines)


def notes(meta: dict, fresh: dict, warm: dict, base: dict, imports=None) -> list[str]:
    """What the figures say against the targets of issue 17, computed from this run."""
    out = []
    ov = fresh.get("OVITO import_file + compute per frame")

    def r(name, table=fresh):
        t = table.get(name)
        if isinstance(t, str) or t is None or isinstance(ov, str) or ov is None:
            return None
        return (
            ov.median if table is fresh else table["OVITO import_file + compute per frame"].median
        ) / t.median

    checks = [
        ("full read", r("granxr full read"), 1.5),
        ("index built in the same call", r("granxr full read, index rebuilt in the call"), 1.2),
        (f"4 of {meta['columns']} columns", r(f"granxr 4 of {meta['columns']} columns"), 3.0),
    ]
    parts = [
        f"{what} {val:.2f}x OVITO (target >= {goal}x{'' if val >= goal else ', missed'})"
        for what, val, goal in checks
        if val is not None
    ]
    if parts:
        out.append("Fresh processes against the targets: " + "; ".join(parts) + ".")
    mid, one = (
        warm.get("granxr one middle frame"),
        warm.get("granxr row parser, one frame (all columns)"),
    )
    mid_fresh = fresh.get("granxr one middle frame")
    imp = base.get("import granxr, open (index on disk)")
    if not any(isinstance(v, str) or v is None for v in (mid, one, mid_fresh, imp)):
        first_use = mid_fresh.median - imp.median
        out.append(
            f"One middle frame: warm {mid.median / one.median:.2f}x the parse of one frame "
            f"(target <= 1.2x); in a fresh process it costs {first_use:.3f} s beyond "
            f"`import granxr` + open ({first_use / one.median:.1f}x one warm parse: first use "
            "included)."
        )
    full = fresh.get("granxr full read")
    if not any(isinstance(v, str) or v is None for v in (full, imp, ov)):
        out.append(
            f"Before reading anything, `import granxr` + open (index on disk) took "
            f"{imp.median:.2f} s of the fresh full read's {full.median:.2f} s (mostly xarray "
            f"and what it imports{_imports_said(imports)}); the read "
            f"itself, {full.median - imp.median:.2f} s, is "
            f"{_ratio_of(ov.median, full.median - imp.median)} OVITO's whole fresh process."
        )
    spreads = [
        (t.high - t.low) / t.median
        for table in (fresh, warm)
        for t in table.values()
        if not isinstance(t, str) and t.median > 0
    ]
    if spreads:
        out.append(
            f"Noise: the spread (max-min over median) of a case was {min(spreads):.0%} to "
            f"{max(spreads):.0%} in this run ({meta['load']}); compare ratios within the run, "
            "not absolute MB/s between runs."
        )
    return out


def _imports_said(imports) -> str:
    if not imports:
        return ""
    said = "; of pandas, dask, dask.array, scipy and numba, opening imported "
    said += f"{', '.join(imports['open']) or 'none'}, one frame (`isel(frame=k).load()`) "
    said += f"{', '.join(imports['frame']) or 'none'}"
    if "dask.array" in imports["frame"] and "dask.array" not in imports["open"]:
        said += " (xarray's scalar `isel` of the `frame` index imports dask.array itself)"
    return said


def _ratio_of(ref: float, t: float) -> str:
    return f"{ref / t:.2f}x" if t > 0 else "n/a"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--size", choices=sorted(SIZES), default="issue", help="issue: 40,000 x 20 x 15 (116 MB)"
    )
    parser.add_argument("--small", action="store_true", help="the same as --size small")
    parser.add_argument("--rounds", type=int, default=3, help="interleaved rounds (median)")
    parser.add_argument(
        "--update-readme", action="store_true", help=f"rewrite '{HEADING}' in benchmarks/README.md"
    )
    args = parser.parse_args()
    size = "small" if args.small else args.size
    n, frames, columns = SIZES[size]
    DATA.mkdir(exist_ok=True)
    suffix = "" if len(columns) == len(COLUMNS) else f"x{len(columns)}"
    path = DATA / f"bench_{n}x{frames}{suffix}.dump"
    if not path.exists():
        t0 = time.perf_counter()
        generate(path, n, frames, columns)
        print(f"generated {path.name} in {time.perf_counter() - t0:.0f} s", file=sys.stderr)
    import granxr

    granxr.open_trajectory(path)  # the index on disk (sidecar) for the "index on disk" cases
    mid = frames // 2
    cases = {**granxr_cases(path, mid, columns), **peer_cases(path, columns)}
    base_cases = dict(BASELINES)
    base_cases["import granxr, open (index on disk)"] = (
        f"import granxr\ngranxr.open_trajectory({str(path)!r})"
    )
    base_cases = {k: (v, None) for k, v in base_cases.items()}
    load0 = os.getloadavg()[0]
    fresh = run_rounds({**cases, **base_cases}, args.rounds, fresh=True)
    base = {k: fresh.pop(k) for k in base_cases}
    warm_cases = dict(cases)
    for case in warm_cases.values():  # warm-up: the parser, caches of the peers' imports
        if not isinstance(case, str) and case[1] is not None:
            try:
                case[1]()
            except Exception:  # reported by run_rounds
                pass
    warm = run_rounds(warm_cases, args.rounds, fresh=False)
    memory = convert_peak_memory(path)
    imports = heavy_imports(path, mid)
    load1 = os.getloadavg()[0]
    meta = {
        "n": n,
        "frames": frames,
        "columns": len(columns),
        "rounds": args.rounds,
        "size_mb": path.stat().st_size / 1e6,
        "threads": granxr.get_options()["parse_threads"],
        "load": f"1-minute load average {load0:.1f} -> {load1:.1f} on {os.cpu_count()} cores",
    }
    table = build_table(meta, fresh, warm, base, memory, imports)
    (DATA / "bench_read.md").write_text(table + "\n")
    print(table)
    if args.update_readme:
        command = "python benchmarks/bench_read.py" + ("" if size == "issue" else f" --size {size}")
        if os.nice(0) > 0:  # the run was niced: say so with the command
            command = f"nice -n {os.nice(0)} {command}"
        _harness.update_readme(HEADING, readme_section(command, table))


def readme_section(command: str, table: str) -> str:
    return (
        f"{HEADING}\n\n"
        f"`{command}` (made this table; `--size full` for 100,000 x 50 x 19, add "
        "`--update-readme` to rewrite this section). The dump is generated into "
        "`benchmarks/_data/` (not committed). Each case runs as a fresh process and, labelled, "
        "warm in one process; pandas gets the frame offsets from granxr's index, so its figure "
        "is its pure parsing speed. Peers are whatever is installed in the benchmark "
        "environment (OVITO, pandas, MDAnalysis, PyGran).\n\n"
        f"{table}\n"
    )


if __name__ == "__main__":
    main()
