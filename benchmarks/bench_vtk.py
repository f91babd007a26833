"""Read time of large particle VTK series: granxr against VTK's C++ readers and meshio.

Generates a LIGGGHTS-like ``custom/vtk`` series (points float32; id, type,
image flags int; v, f, omega, radius double) with granxr's own writer, in two
flavours: legacy 5.1 ASCII POLYDATA (what the tutorials write) and XML
UnstructuredGrid, base64 + zlib (``dump_modify binary yes compressor zlib``).
Then each reader reads every frame to numpy arrays; the table reports the
median per-frame time and the ratio to VTK's reader.

Run (needs ``pip install vtk`` in the benchmark environment; meshio optional)::

    python benchmarks/bench_vtk.py --particles 100000 --frames 4 --repeat 3 --update-readme

Files go to ``benchmarks/_data/vtk`` (git-ignored) and are reused.
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import sys
import time
import warnings
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import _harness  # noqa: E402  (the benchmarks' shared timing and README helpers)

HERE = Path(__file__).parent
README = HERE / "README.md"
SECTION = "## VTK reading"


def make_frame(n: int, seed: int):
    from granxr.io.vtk.model import VTKData

    rng = np.random.default_rng(seed)
    ids = (rng.permutation(n) + 1).astype(np.int32)
    return VTKData(
        kind="polydata",
        path="",
        points=rng.uniform(-0.05, 0.05, (n, 3)).astype(np.float32),
        connectivity=np.arange(n),
        offsets=np.arange(n + 1),
        cell_types=np.ones(n, np.uint8),
        point_data={
            "id": ids,
            "type": rng.integers(1, 3, n).astype(np.int32),
            "i": np.zeros((n, 3), np.int32),
            "v": rng.normal(0, 0.3, (n, 3)),
            "f": rng.normal(0, 1e-3, (n, 3)),
            "radius": rng.uniform(0.002, 0.003, n),
            "omega": rng.normal(0, 5, (n, 3)),
        },
    )


def generate(folder: Path, n: int, frames: int) -> dict[str, list[Path]]:
    from granxr.io.vtk.generic import write_vtk

    folder.mkdir(parents=True, exist_ok=True)
    out = {"legacy-ascii": [], "xml-zlib": []}
    for k in range(frames):
        step = 1000 * (k + 1)
        legacy = folder / f"legacy_{n}_{step}.vtk"
        xml = folder / f"xml_{n}_{step}.vtu"
        if not legacy.exists() or not xml.exists():
            frame = make_frame(n, k)
            if not legacy.exists():
                write_vtk(legacy, frame)
            if not xml.exists():
                grid = frame
                grid.kind = "unstructured_grid"
                write_vtk(xml, grid, format="xml", binary=True, compressor="zlib")
        out["legacy-ascii"].append(legacy)
        out["xml-zlib"].append(xml)
    return out


def read_granxr(path: Path):
    from granxr.io.vtk.generic import read_vtk

    d = read_vtk(path)
    return d.points, d.point_data


def read_vtk_cpp(path: Path):
    import vtk
    from vtk.util.numpy_support import vtk_to_numpy

    if path.suffix == ".vtu":
        reader = vtk.vtkXMLUnstructuredGridReader()
    else:
        reader = vtk.vtkPolyDataReader()
        reader.ReadAllFieldsOn()
        reader.ReadAllScalarsOn()
        reader.ReadAllVectorsOn()
    reader.SetFileName(str(path))
    reader.Update()
    out = reader.GetOutput()
    points = vtk_to_numpy(out.GetPoints().GetData())
    pd = out.GetPointData()
    arrays = {
        pd.GetArrayName(i): vtk_to_numpy(pd.GetArray(i)) for i in range(pd.GetNumberOfArrays())
    }
    if points.shape[0] == 0 or "id" not in arrays:
        raise RuntimeError("VTK read no data")
    return points, arrays


def read_meshio(path: Path):
    import meshio

    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            m = meshio.read(path, file_format="vtu" if path.suffix == ".vtu" else "vtk")
    except SystemExit as exc:  # meshio calls sys.exit on files it cannot read
        raise RuntimeError("meshio exited (SystemExit)") from exc
    return m.points, m.point_data


READERS = {"granxr": read_granxr, "vtk (C++)": read_vtk_cpp, "meshio": read_meshio}


def time_reader(fn, files: list[Path], repeat: int) -> float | str:
    try:
        fn(files[0])  # warm-up (imports, page cache)
    except Exception as exc:  # noqa: BLE001 - report why a peer cannot read
        return f"fails: {str(exc).splitlines()[0][:60]}"
    per_frame = []
    for _ in range(repeat):
        for f in files:
            t0 = time.perf_counter()
            fn(f)
            per_frame.append(time.perf_counter() - t0)
    return statistics.median(per_frame)


def time_series(files: list[Path], repeat: int) -> float:
    """The whole series into a loaded particles Dataset (id alignment included), per frame."""
    from granxr.io.vtk.particles import open_vtk_trajectory

    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        open_vtk_trajectory([str(f) for f in files], progress=False).load()
        times.append((time.perf_counter() - t0) / len(files))
    return statistics.median(times)


def check_same(files: dict[str, list[Path]]) -> None:
    """granxr and VTK must read the same numbers (else the timing means nothing)."""
    for paths in files.values():
        try:
            p_vtk, a_vtk = read_vtk_cpp(paths[0])
        except Exception:  # noqa: BLE001
            return
        p_gx, a_gx = read_granxr(paths[0])
        np.testing.assert_array_equal(p_gx, p_vtk)
        for name in ("id", "v", "omega", "radius"):
            np.testing.assert_array_equal(np.asarray(a_gx[name]), a_vtk[name])


def run(args) -> str:
    files = generate(HERE / "_data" / "vtk", args.particles, args.frames)
    check_same(files)
    rows = []
    for flavour, paths in files.items():
        mb = statistics.mean(p.stat().st_size for p in paths) / 1e6
        results = {name: time_reader(fn, paths, args.repeat) for name, fn in READERS.items()}
        results["granxr open_trajectory (Dataset)"] = time_series(paths, args.repeat)
        ref = results["vtk (C++)"]
        for name, value in results.items():
            if isinstance(value, str):
                rows.append(f"| {flavour} | {mb:.1f} | {name} | {value} | | |")
                continue
            ratio = f"{value / ref:.2f}" if isinstance(ref, float) else "n/a"
            rows.append(
                f"| {flavour} | {mb:.1f} | {name} | {value * 1e3:.0f} | "
                f"{mb / value:.0f} | {ratio} |"
            )
    try:
        import vtk

        vtk_version = vtk.vtkVersion.GetVTKVersion()
    except ImportError:
        vtk_version = "not installed"
    try:
        import meshio

        meshio_version = meshio.__version__
    except ImportError:
        meshio_version = "not installed"
    head = [
        SECTION,
        "",
        f"{args.particles} particles per frame, {args.frames} frames, median of "
        f"{args.repeat} passes over the series (time per frame, read into numpy arrays); "
        f"measured while other jobs ran on the machine ({os.cpu_count()} cores, "
        f"Python {platform.python_version()}, VTK {vtk_version}, meshio {meshio_version}).",
        "Ratio = time / VTK's C++ reader (lower is better). The last row per file is the "
        "whole series opened as a particles Dataset (ids aligned), per frame.",
        "",
        "```",
        f"python benchmarks/bench_vtk.py --particles {args.particles} --frames {args.frames} "
        f"--repeat {args.repeat}" + (" --update-readme" if args.update_readme else ""),
        "```",
        "",
        "| file | MB/frame | reader | ms/frame | MB/s | ratio to VTK |",
        "|---|---|---|---|---|---|",
    ]
    return "\n".join(head + rows) + "\n"


def update_readme(table: str) -> None:
    _harness.update_readme(SECTION, table)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--particles", type=int, default=100_000)
    parser.add_argument("--frames", type=int, default=4)
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--update-readme", action="store_true")
    args = parser.parse_args(argv)
    table = run(args)
    sys.stdout.write(table)
    if args.update_readme:
        update_readme(table)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
