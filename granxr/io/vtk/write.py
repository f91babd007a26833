"""VTK XML export for ParaView: a file per frame plus a ``.pvd`` time collection.

Particles go to ``.vtu`` (UnstructuredGrid, one vertex cell per particle, so
ParaView shows them in every representation), meshes (Datasets from
:func:`granxr.open_mesh`) to ``.vtp`` (PolyData triangles). Every file is
written by the one XML writer, :func:`granxr.io.vtk.xml_write.write_xml`:
arrays inline as base64 (``format="binary"``, the encoding LIGGGHTS itself
uses), uncompressed by default, zlib on request; positions and floats stay
float64. Each file carries its simulation time as the ``TimeValue`` field
that ParaView reads, and the ``.pvd`` lists the files with their real times
(seconds, the ``time`` coordinate; the timestep number when there is none).
Values keep the Dataset's units (VTK has no unit metadata).

Files are named like LIGGGHTS' own ``dump custom/vtk`` output, so granxr's VTK
reader (and any LIGGGHTS post-processing) reads them back: the step number
ends the name (``particles_5000.vtu``; the frame index when the timesteps are
missing or repeat) and each frame has a ``boundingBox`` companion with the
simulation box (``particles_boundingBox_5000.vtr``, a 2x2x2 RectilinearGrid,
or a ``.vtu`` hexahedron for a triclinic box) that ParaView can show too.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import xarray as xr

from granxr._atomic import atomic_folder
from granxr.errors import ExportError
from granxr.io.export import _common as ex
from granxr.io.vtk.model import VTK_HEXAHEDRON, VTK_TRIANGLE, VTK_VERTEX, VTKData
from granxr.io.vtk.xml_write import escape, write_xml
from granxr.options import progress_enabled

__all__ = ["to_vtk"]


def _xml(data: VTKData, compress: bool) -> bytes:
    """One file through the one XML writer: inline base64, UInt64 headers, zlib on request."""
    return write_xml(
        data, encoding="binary", compressor="zlib" if compress else None, header_type="UInt64"
    )


def _clock_fields(time: float, step: int) -> dict[str, np.ndarray]:
    """``TimeValue`` (what ParaView reads) and the LIGGGHTS ``timestep`` as field data."""
    return {"TimeValue": np.array([time], np.float64), "timestep": np.array([step], np.int64)}


def _vtu(points, arrays, time, step, compress) -> bytes:
    n = points.shape[0]
    data = VTKData(
        kind="unstructured_grid", path="", points=points,
        connectivity=np.arange(n, dtype=np.int64), offsets=np.arange(n + 1, dtype=np.int64),
        cell_types=np.full(n, VTK_VERTEX, np.uint8), point_data=arrays,
        field_data=_clock_fields(time, step),
    )  # fmt: skip
    return _xml(data, compress)


def _vtp(points, point_arrays, cell_arrays, time, step, compress) -> bytes:
    n_cells = points.shape[0] // 3
    data = VTKData(
        kind="polydata", path="", points=points,
        connectivity=np.arange(3 * n_cells, dtype=np.int64),
        offsets=3 * np.arange(n_cells + 1, dtype=np.int64),
        cell_types=np.full(n_cells, VTK_TRIANGLE, np.uint8),
        point_data=point_arrays, cell_data=cell_arrays, field_data=_clock_fields(time, step),
    )  # fmt: skip
    return _xml(data, compress)


def _box_vtr(lo, hi, time, step, compress) -> bytes:
    coords = tuple(np.array([lo[k], hi[k]], np.float64) for k in range(3))
    data = VTKData(
        kind="rectilinear_grid", path="", coordinates=coords, dimensions=(2, 2, 2),
        field_data=_clock_fields(time, step),
    )  # fmt: skip
    return _xml(data, compress)


def _box_hex(lo, hi, tilt, time, step, compress) -> bytes:
    """Triclinic box: one hexahedron with edge vectors a=(lx,0,0), b=(xy,ly,0), c=(xz,yz,lz)."""
    lx, ly, lz = hi - lo
    xy, xz, yz = tilt
    a, b, c = np.array([lx, 0, 0]), np.array([xy, ly, 0]), np.array([xz, yz, lz])
    corners = lo + np.array([0 * a, a, a + b, b, c, a + c, a + b + c, b + c])
    data = VTKData(
        kind="unstructured_grid", path="", points=corners.astype(np.float64),
        connectivity=np.arange(8, dtype=np.int64), offsets=np.array([0, 8], np.int64),
        cell_types=np.array([VTK_HEXAHEDRON], np.uint8), field_data=_clock_fields(time, step),
    )  # fmt: skip
    return _xml(data, compress)


def _pvd(entries: list[tuple[float, str]]) -> str:
    rows = "".join(
        f'<DataSet timestep="{t!r}" group="" part="0" file="{escape(f)}"/>\n' for t, f in entries
    )
    return (
        '<?xml version="1.0"?>\n'
        '<VTKFile type="Collection" version="0.1" byte_order="LittleEndian">\n'
        f"<Collection>\n{rows}</Collection>\n</VTKFile>\n"
    )


def _clock(ds: xr.Dataset) -> tuple[np.ndarray, np.ndarray]:
    n = ds.sizes.get("frame", 1)
    steps = (
        np.asarray(ds["timestep"].values, np.int64) if "timestep" in ds.variables else np.arange(n)
    )
    if "time" in ds.variables:
        times = np.asarray(ds["time"].values, float)
    else:
        times = steps.astype(float)
    return np.atleast_1d(times), np.atleast_1d(steps)


def _is_mesh(ds: xr.Dataset) -> bool:
    return "points" in ds.variables and {"cell", "vertex"} <= set(ds["points"].dims)


def to_vtk(
    ds: xr.Dataset,
    folder: str | os.PathLike,
    *,
    overwrite: bool = False,
    name: str | None = None,
    compress: bool = False,
    progress: bool | None = None,
) -> Path:
    """Write a Dataset as VTK XML files for ParaView: one file per frame and a ``.pvd``.

    Particles Datasets give ``<name>_<frame>.vtu`` files holding the
    particles that exist in the frame (one vertex cell each) with every
    per-particle column as point data, 3-vectors grouped (``vx vy vz`` -> ``v``,
    ``fx fy fz`` -> ``f``, ``omegax ...`` -> ``omega``, ``c_a[1..3]`` -> ``c_a``)
    and the particle ids as ``id``. Mesh Datasets (from :func:`granxr.open_mesh`:
    ``points(frame, cell, vertex, spatial)``) give ``.vtp`` files with one
    triangle per cell, cell data and point data. ``<name>.pvd`` lists the
    files with their simulation times; open it in ParaView for a time slider.

    The folder is built under a temporary name beside it and renamed when
    complete, so an interrupted export leaves no partial folder.

    Parameters
    ----------
    ds : xarray.Dataset
        Particles Dataset (``x``, ``y``, ``z`` required) or mesh Dataset.
    folder : str or path-like
        Output folder; it must not exist or be empty, unless ``overwrite``.
    overwrite : bool
        Replace a folder that holds a previous VTK export (only ``.vtu``,
        ``.vtp`` and ``.pvd`` files; any other file makes it an error).
    name : str, optional
        File name stem (default ``"particles"`` or ``"mesh"``).
    compress : bool
        zlib-compress the arrays (``vtkZLibDataCompressor``).
    progress : bool, optional
        Show a progress bar (default: ``granxr.get_options()["progress"]``).

    Returns
    -------
    pathlib.Path
        The ``.pvd`` file.

    Raises
    ------
    ExportError
        Neither particles with positions nor a mesh.
    FileExistsError
        The folder exists, is not empty and ``overwrite`` is false.

    Examples
    --------
    >>> import tempfile, os, meshio
    >>> from granxr.testing import make_trajectory
    >>> ds = make_trajectory(n_particles=6, n_frames=3, seed=0, insert_over_time=True)
    >>> pvd = to_vtk(ds, os.path.join(tempfile.mkdtemp(), "vtk"), progress=False)
    >>> sorted(p.name for p in pvd.parent.iterdir())
    ... # doctest: +NORMALIZE_WHITESPACE
    ['particles.pvd', 'particles_0.vtu', 'particles_1000.vtu', 'particles_2000.vtu',
     'particles_boundingBox_0.vtr', 'particles_boundingBox_1000.vtr',
     'particles_boundingBox_2000.vtr']
    >>> m = meshio.read(pvd.parent / "particles_0.vtu")
    >>> m.points.shape, m.point_data["v"].shape
    ((2, 3), (2, 3))
    """
    folder = Path(folder)
    if isinstance(ds, xr.Dataset) and _is_mesh(ds):
        writer, stem = _write_mesh_frames, name or "mesh"
    else:
        ex.require_particles(ds, folder)
        writer, stem = _write_particle_frames, name or "particles"
    if "/" in stem or stem in ("", ".", ".."):
        raise ExportError(f"{folder}: bad file name stem {stem!r}")
    replaceable = (".vtu", ".vtp", ".vtr", ".pvd")  # what an earlier to_vtk wrote
    with atomic_folder(folder, overwrite=overwrite, replaceable=replaceable) as tmp:
        entries = writer(ds, tmp, stem, compress, progress)
        (tmp / f"{stem}.pvd").write_text(_pvd(entries), encoding="utf-8")
    return folder / f"{stem}.pvd"


def _labels(ds: xr.Dataset, steps: np.ndarray) -> np.ndarray:
    """Number ending each file name: the timestep when unique, else the frame index."""
    if "timestep" in ds.variables and np.unique(steps).size == steps.size and (steps >= 0).all():
        return steps
    return np.arange(steps.size)


def _write_particle_frames(ds, tmp: Path, stem: str, compress: bool, progress) -> list:
    times, steps = _clock(ds)
    labels = _labels(ds, steps)
    box = None
    if "box_lo" in ds.variables and "box_hi" in ds.variables:
        box = (
            np.asarray(ds["box_lo"].transpose("frame", "spatial").values, float),
            np.asarray(ds["box_hi"].transpose("frame", "spatial").values, float),
            np.asarray(ds["box_tilt"].transpose("frame", ...).values, float)
            if "box_tilt" in ds.variables
            else None,
        )
    names = ex.per_particle_vars(ds, "VTK")
    groups = [(p, c) for p, c in ex.group_vectors(names) if p not in ("", "id")]
    entries = []
    for start, block in ex.iter_frame_blocks(ds, names, progress=progress, desc="VTK"):
        present = ex.presence(block)
        ids = ex.particle_ids(ds, block)
        for k in range(present.shape[0]):
            frame = start + k
            keep = np.flatnonzero(present[k])
            fr = block.isel(frame=k)
            cols = {c: fr[c].transpose("particle").values[keep] for c in names}
            points = np.stack([cols["x"], cols["y"], cols["z"]], axis=1).astype(np.float64)
            arrays = {"id": ids[k, keep].astype(np.int64)}
            for prefix, comps in groups:
                arrays[prefix] = (
                    np.stack([cols[c] for c in comps], 1) if len(comps) == 3 else cols[comps[0]]
                )
            t, step = float(times[frame]), int(steps[frame])
            fname = f"{stem}_{labels[frame]}.vtu"
            (tmp / fname).write_bytes(_vtu(points, arrays, t, step, compress))
            entries.append((t, fname))
            if box is not None and np.isfinite(box[0][frame]).all():
                lo, hi = box[0][frame], box[1][frame]
                if box[2] is None:
                    text, ext = _box_vtr(lo, hi, t, step, compress), "vtr"
                else:
                    text, ext = _box_hex(lo, hi, box[2][frame], t, step, compress), "vtu"
                (tmp / f"{stem}_boundingBox_{labels[frame]}.{ext}").write_bytes(text)
    return entries


def _write_mesh_frames(ds, tmp: Path, stem: str, compress: bool, progress) -> list:
    has_frames = "frame" in ds.dims
    n_frames = ds.sizes["frame"] if has_frames else 1
    times, steps = _clock(ds) if has_frames else (np.zeros(1), np.zeros(1, np.int64))
    labels = _labels(ds, steps)
    entries = []
    frames = range(n_frames)
    if progress_enabled(progress):
        from granxr.options import progress_bar as tqdm

        frames = tqdm(frames, desc="VTK", unit="frame")
    for frame in frames:
        fr = (ds.isel(frame=frame) if has_frames else ds).compute()
        points = fr["points"].transpose("cell", "vertex", "spatial").values.reshape(-1, 3)
        point_arrays, cell_arrays = {}, {}
        for vname, var in fr.data_vars.items():
            if vname == "points" or "cell" not in var.dims or var.dtype.kind not in "fiub":
                continue
            if "vertex" in var.dims:  # point data: one value per (cell, vertex)
                rest = [d for d in var.dims if d not in ("cell", "vertex")]
                values = var.transpose("cell", "vertex", *rest).values
                point_arrays[str(vname)] = values.reshape(points.shape[0], *values.shape[2:])
            else:
                rest = [d for d in var.dims if d != "cell"]
                cell_arrays[str(vname)] = var.transpose("cell", *rest).values
        fname = f"{stem}_{labels[frame]}.vtp"
        text = _vtp(
            points, point_arrays, cell_arrays, float(times[frame]), int(steps[frame]), compress
        )
        (tmp / fname).write_bytes(text)
        entries.append((float(times[frame]), fname))
    return entries
