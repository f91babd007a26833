"""Writing trajectories for other tools: granxr's exporters against the peers' writers.

One synthetic trajectory (``granxr.testing.make_trajectory``, constant particle
count so every peer can take it) is written, as medians of several repeats:

* AMBER NetCDF: ``granxr.io.export.amber.write_amber`` (positions, velocities, forces,
  float32) against MDAnalysis' ``NCDFWriter`` with the same content;
* H5MD: ``granxr.io.export.h5md.to_h5md`` (same three vectors) against MDAnalysis'
  ``H5MDWriter``;
* VTK: ``granxr.io.vtk.write.to_vtk`` (every column, binary base64) against
  ``meshio.write`` of the same ``.vtu`` files (binary, uncompressed);
* the granxr writers on the full Dataset, eager and dask-backed (peak traced
  memory shows the frame-by-frame writing);
* reading the AMBER file back: OVITO (every frame computed) and MDAnalysis
  (every frame iterated), relative to the granxr write time.

Peers that are not installed are reported as such. Prints a markdown table;
``--update-readme`` replaces the ``## export`` section of benchmarks/README.md.

Usage::

    python benchmarks/bench_export.py --particles 50000 --frames 20 --repeat 3
"""

from __future__ import annotations

import argparse
import platform
import shutil
import statistics
import sys
import tempfile
import time
import tracemalloc
from pathlib import Path

import numpy as np

from granxr.io.export.amber import write_amber
from granxr.io.export.h5md import to_h5md
from granxr.io.vtk.write import to_vtk
from granxr.testing import make_trajectory

sys.path.insert(0, str(Path(__file__).resolve().parent))
import _harness  # noqa: E402  (the benchmarks' shared timing and README helpers)

HERE = Path(__file__).parent
VECTORS = ["x", "y", "z", "vx", "vy", "vz", "fx", "fy", "fz"]


def timed(fn, repeat: int) -> tuple[float, float]:
    """Median seconds over ``repeat`` runs, and the peak traced memory (MB) of one run."""
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    tracemalloc.start()
    fn()
    peak = tracemalloc.get_traced_memory()[1] / 1e6
    tracemalloc.stop()
    return statistics.median(times), peak


def fresh(path: Path) -> Path:
    if path.is_dir():
        shutil.rmtree(path)
    elif path.exists():
        path.unlink()
    return path


def mda_universe(ds):
    import MDAnalysis as mda
    from MDAnalysis.coordinates.memory import MemoryReader

    n = ds.sizes["particle"]
    stack = lambda p: np.stack([ds[p + c].values for c in "xyz"], -1)  # noqa: E731
    pos = (np.stack([ds[c].values for c in "xyz"], -1) * 1e10).astype(np.float32)
    vel = (stack("v") * 1e-2).astype(np.float32)
    frc = (stack("f") * 6.02214076e23 / 4184 / 1e10).astype(np.float32)
    box = np.array([[1e8, 1e8, 1e8, 90, 90, 90]] * ds.sizes["frame"], np.float32)
    u = mda.Universe.empty(n, trajectory=False)
    u.load_new(pos, format=MemoryReader, velocities=vel, forces=frc, dimensions=box, dt=10.0)
    return u


def mda_write(u, path: Path, **kw) -> None:
    import MDAnalysis as mda

    with mda.Writer(str(fresh(path)), n_atoms=u.atoms.n_atoms, **kw) as w:
        for _ in u.trajectory:
            w.write(u)


def meshio_write(ds, folder: Path) -> None:
    import meshio

    fresh(folder).mkdir()
    names = [n for n in ds.data_vars if set(ds[n].dims) == {"frame", "particle"}]
    for k in range(ds.sizes["frame"]):
        fr = ds.isel(frame=k)
        pts = np.stack([fr[c].values for c in "xyz"], 1)
        data = {n: fr[n].values for n in names if n not in ("x", "y", "z")}
        cells = [("vertex", np.arange(len(pts)).reshape(-1, 1))]
        meshio.write(folder / f"p_{k}.vtu", meshio.Mesh(pts, cells, point_data=data), binary=True)


def size_mb(path: Path) -> float:
    files = path.rglob("*") if path.is_dir() else [path]
    return sum(p.stat().st_size for p in files if p.is_file()) / 1e6


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--particles", type=int, default=50_000)
    parser.add_argument("--frames", type=int, default=20)
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--update-readme", action="store_true")
    args = parser.parse_args()

    ds = make_trajectory(n_particles=args.particles, n_frames=args.frames, seed=0)
    vec = ds[VECTORS]
    tmp = Path(tempfile.mkdtemp(prefix="granxr-bench-export-"))
    rows = []

    def row(task, who, seconds, peak, ref, out):
        ratio = f"{seconds / ref:.2f}" if ref else ""
        rows.append(
            f"| {task} | {who} | {seconds:.3f} | {ratio} | {peak:.0f} | {size_mb(out):.1f} |"
        )

    # AMBER
    out = tmp / "g.nc"
    g, peak = timed(lambda: write_amber(vec, fresh(out), progress=False), args.repeat)
    row("AMBER, x/v/f", "granxr write_amber", g, peak, g, out)
    try:
        u = mda_universe(ds)
    except ImportError:
        u = None
        rows.append("| AMBER, x/v/f | MDAnalysis NCDFWriter | not installed | | | |")
    if u is not None:
        p_out = tmp / "m.nc"
        t, peak = timed(lambda: mda_write(u, p_out, velocities=True, forces=True), args.repeat)
        row("AMBER, x/v/f", "MDAnalysis NCDFWriter", t, peak, g, p_out)

    # H5MD
    out = tmp / "g.h5md"
    g, peak = timed(lambda: to_h5md(vec, fresh(out), progress=False), args.repeat)
    row("H5MD, x/v/f", "granxr to_h5md", g, peak, g, out)
    if u is not None:
        p_out = tmp / "m.h5md"
        units = {"lengthunit": "Angstrom", "timeunit": "ps", "velocityunit": "Angstrom/ps",
                 "forceunit": "kcal/(mol*Angstrom)"}  # fmt: skip
        t, peak = timed(lambda: mda_write(u, p_out, **units), args.repeat)
        row("H5MD, x/v/f", "MDAnalysis H5MDWriter", t, peak, g, p_out)

    # VTK
    out = tmp / "gvtk"
    g, peak = timed(lambda: to_vtk(ds, fresh(out), progress=False), args.repeat)
    row("VTK .vtu per frame, all columns", "granxr to_vtk", g, peak, g, out)
    try:
        p_out = tmp / "mvtk"
        t, peak = timed(lambda: meshio_write(ds, p_out), args.repeat)
        row("VTK .vtu per frame, all columns", "meshio.write", t, peak, g, p_out)
    except ImportError:
        rows.append("| VTK | meshio | not installed | | | |")

    # all columns, eager vs dask (frame chunks)
    lazy = ds.chunk({"frame": 1})
    for name, fn, suffix in (("AMBER", write_amber, ".nc"), ("H5MD", to_h5md, ".h5md")):
        out = tmp / f"all{suffix}"
        g, peak = timed(lambda fn=fn, out=out: fn(ds, fresh(out), progress=False), args.repeat)
        row(f"{name}, all columns", "granxr (numpy)", g, peak, g, out)
        t, peak = timed(lambda fn=fn, out=out: fn(lazy, fresh(out), progress=False), args.repeat)
        row(f"{name}, all columns", "granxr (dask, 1 frame/chunk)", t, peak, g, out)

    # reading granxr's AMBER file back
    amber = tmp / "all.nc"
    write_amber(ds, fresh(amber), progress=False)
    g, _ = timed(lambda: write_amber(ds, fresh(tmp / "ref.nc"), progress=False), 1)
    try:
        from ovito.io import import_file

        def ovito_read():
            pipeline = import_file(str(amber))
            for k in range(pipeline.source.num_frames):
                pipeline.compute(k)

        t, peak = timed(ovito_read, args.repeat)
        row("read the AMBER file (all frames)", "OVITO import_file", t, peak, g, amber)
    except ImportError:
        rows.append("| read the AMBER file | OVITO | not installed | | | |")
    if u is not None:
        import MDAnalysis as mda

        def mda_read():
            v = mda.Universe.empty(ds.sizes["particle"], trajectory=False)
            v.load_new(str(amber), format="NCDF")
            for _ in v.trajectory:
                pass

        t, peak = timed(mda_read, args.repeat)
        row("read the AMBER file (all frames)", "MDAnalysis NCDFReader", t, peak, g, amber)
    shutil.rmtree(tmp)

    head = (
        f"{args.particles} particles x {args.frames} frames (synthetic, constant count), median of "
        f"{args.repeat}; measured while other jobs ran (Python {platform.python_version()}, "
        f"{_versions()}). Ratio = time / the granxr writer of the same task (read rows: / granxr's "
        "AMBER write of all columns). Peak MB = Python-traced allocations of one run (numpy "
        "buffers included, C-library buffers not).\n\n"
        "```\npython benchmarks/bench_export.py "
        f"--particles {args.particles} --frames {args.frames} --repeat {args.repeat} "
        "--update-readme\n```\n\n"
        "| task | writer / reader | s | ratio | peak MB | file MB |\n|---|---|---|---|---|---|\n"
    )
    table = head + "\n".join(rows) + "\n"
    print(table)
    if args.update_readme:
        _update_readme(table)


def _versions() -> str:
    out = []
    for mod in ("MDAnalysis", "ovito", "meshio", "netCDF4", "h5py"):
        try:
            m = __import__(mod)
            out.append(f"{mod} {getattr(m, '__version__', getattr(m, 'version_string', '?'))}")
        except ImportError:
            out.append(f"{mod} missing")
    return ", ".join(out)


def _update_readme(table: str) -> None:
    _harness.update_readme("## export", "## export\n\n" + table)


if __name__ == "__main__":
    main()
