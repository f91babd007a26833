"""VTK XML export for ParaView: a file per frame plus a ``.pvd`` time collection.

Particles go to ``.vtu`` (UnstructuredGrid, one vertex cell per particle, so
ParaView shows them in every representation), meshes (Datasets from
:func:`granxr.open_mesh`) to ``.vtp`` (PolyData triangles). Arrays are
written inline as base64 (``format="binary"``, the encoding LIGGGHTS itself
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

import base64
import os
import zlib
from pathlib import Path

import numpy as np
import xarray as xr

from granxr._atomic import atomic_folder
from granxr.errors import ExportError
from granxr.io.export import _common as ex
from granxr.options import progress_enabled

__all__ = ["to_vtk"]

_VTK_TYPES = {
    "f4": "Float32", "f8": "Float64", "i1": "Int8", "i2": "Int16", "i4": "Int32", "i8": "Int64",
    "u1": "UInt8", "u2": "UInt16", "u4": "UInt32", "u8": "UInt64",
}  # fmt: skip
_VTK_VERTEX, _VTK_HEXAHEDRON = 1, 12
_BLOCK = 1 << 15  # zlib block size (VTK's default)


def _encode(arr: np.ndarray, compress: bool) -> str:
    """base64 of VTK's binary layout: a UInt64 header, then the (compressed) bytes."""
    raw = np.ascontiguousarray(arr).astype(arr.dtype.newbyteorder("<"), copy=False).tobytes()
    if not compress:
        return (
            base64.b64encode(np.array([len(raw)], "<u8").tobytes()) + base64.b64encode(raw)
        ).decode()
    blocks = [raw[i : i + _BLOCK] for i in range(0, len(raw), _BLOCK)]
    packed = [zlib.compress(b) for b in blocks]
    last = len(blocks[-1]) if blocks else 0
    header = np.array([len(packed), _BLOCK, last, *map(len, packed)], "<u8").tobytes()
    return (base64.b64encode(header) + base64.b64encode(b"".join(packed))).decode()


def _array(name: str | None, arr: np.ndarray, compress: bool, tuples: bool = False) -> str:
    arr = np.asarray(arr)
    if arr.dtype.kind == "b":
        arr = arr.astype(np.uint8)
    key = f"{arr.dtype.kind}{arr.dtype.itemsize}"
    if key not in _VTK_TYPES:
        arr, key = arr.astype(np.float64), "f8"
    ncomp = 1 if arr.ndim == 1 else int(np.prod(arr.shape[1:]))
    named = f' Name="{_xml_escape(name)}"' if name is not None else ""
    extra = f' NumberOfTuples="{arr.shape[0]}"' if tuples else ""
    comps = f' NumberOfComponents="{ncomp}"' if ncomp > 1 else ""  # scalars: VTK's default 1
    flat = arr.reshape(arr.shape[0], ncomp) if arr.ndim > 1 else arr
    return (
        f'<DataArray type="{_VTK_TYPES[key]}"{named}{comps}{extra} '
        f'format="binary">{_encode(flat, compress)}</DataArray>\n'
    )


def _xml_escape(text: str) -> str:
    return (
        text.replace("&", "&amp;").replace('"', "&quot;").replace("<", "&lt;").replace(">", "&gt;")
    )


def _header(kind: str, compress: bool) -> str:
    comp = ' compressor="vtkZLibDataCompressor"' if compress else ""
    return (
        f'<?xml version="1.0"?>\n<VTKFile type="{kind}" version="1.0" byte_order="LittleEndian" '
        f'header_type="UInt64"{comp}>\n<{kind}>\n'
    )


def _field(time: float, step: int, compress: bool) -> str:
    return (
        "<FieldData>\n"
        + _array("TimeValue", np.array([time], np.float64), compress, tuples=True)
        + _array("timestep", np.array([step], np.int64), compress, tuples=True)
        + "</FieldData>\n"
    )


def _point_data(arrays: dict[str, np.ndarray], compress: bool) -> str:
    scalars = next((n for n, a in arrays.items() if a.ndim == 1), None)
    vectors = next((n for n, a in arrays.items() if a.ndim == 2 and a.shape[1] == 3), None)
    attrs = (f' Scalars="{_xml_escape(scalars)}"' if scalars else "") + (
        f' Vectors="{_xml_escape(vectors)}"' if vectors else ""
    )
    body = "".join(_array(n, a, compress) for n, a in arrays.items())
    return attrs, body


def _vtu(points, arrays, time, step, compress) -> str:
    n = points.shape[0]
    attrs, body = _point_data(arrays, compress)
    return (
        _header("UnstructuredGrid", compress)
        + _field(time, step, compress)
        + f'<Piece NumberOfPoints="{n}" NumberOfCells="{n}">\n'
        + "<Points>\n" + _array(None, points, compress) + "</Points>\n"
        + "<Cells>\n"
        + _array("connectivity", np.arange(n, dtype=np.int64), compress)
        + _array("offsets", np.arange(1, n + 1, dtype=np.int64), compress)
        + _array("types", np.full(n, _VTK_VERTEX, np.uint8), compress)
        + "</Cells>\n"
        + f"<PointData{attrs}>\n{body}</PointData>\n"
        + "</Piece>\n</UnstructuredGrid>\n</VTKFile>\n"
    )  # fmt: skip


def _vtp(points, point_arrays, cell_arrays, time, step, compress) -> str:
    n_cells = points.shape[0] // 3
    p_attrs, p_body = _point_data(point_arrays, compress)
    c_attrs, c_body = _point_data(cell_arrays, compress)
    return (
        _header("PolyData", compress)
        + _field(time, step, compress)
        + f'<Piece NumberOfPoints="{points.shape[0]}" NumberOfVerts="0" NumberOfLines="0" '
        + f'NumberOfStrips="0" NumberOfPolys="{n_cells}">\n'
        + "<Points>\n" + _array(None, points, compress) + "</Points>\n"
        + "<Polys>\n"
        + _array("connectivity", np.arange(3 * n_cells, dtype=np.int64), compress)
        + _array("offsets", 3 * np.arange(1, n_cells + 1, dtype=np.int64), compress)
        + "</Polys>\n"
        + f"<PointData{p_attrs}>\n{p_body}</PointData>\n"
        + f"<CellData{c_attrs}>\n{c_body}</CellData>\n"
        + "</Piece>\n</PolyData>\n</VTKFile>\n"
    )  # fmt: skip


def _box_vtr(lo, hi, time, step, compress) -> str:
    coords = "".join(
        _array(f"{c}_coordinates", np.array([lo[k], hi[k]], np.float64), compress)
        for k, c in enumerate("xyz")
    )
    extent = "0 1 0 1 0 1"
    return (
        _header("RectilinearGrid", compress).replace(
            "<RectilinearGrid>", f'<RectilinearGrid WholeExtent="{extent}">'
        )
        + _field(time, step, compress)
        + f'<Piece Extent="{extent}">\n<Coordinates>\n{coords}</Coordinates>\n'
        + "<PointData>\n</PointData>\n<CellData>\n</CellData>\n</Piece>\n"
        + "</RectilinearGrid>\n</VTKFile>\n"
    )


def _box_hex(lo, hi, tilt, time, step, compress) -> str:
    """Triclinic box: one hexahedron with edge vectors a=(lx,0,0), b=(xy,ly,0), c=(xz,yz,lz)."""
    lx, ly, lz = hi - lo
    xy, xz, yz = tilt
    a, b, c = np.array([lx, 0, 0]), np.array([xy, ly, 0]), np.array([xz, yz, lz])
    corners = lo + np.array([0 * a, a, a + b, b, c, a + c, a + b + c, b + c])
    return (
        _header("UnstructuredGrid", compress)
        + _field(time, step, compress)
        + '<Piece NumberOfPoints="8" NumberOfCells="1">\n'
        + "<Points>\n" + _array(None, corners.astype(np.float64), compress) + "</Points>\n"
        + "<Cells>\n"
        + _array("connectivity", np.arange(8, dtype=np.int64), compress)
        + _array("offsets", np.array([8], np.int64), compress)
        + _array("types", np.array([_VTK_HEXAHEDRON], np.uint8), compress)
        + "</Cells>\n</Piece>\n</UnstructuredGrid>\n</VTKFile>\n"
    )  # fmt: skip


def _pvd(entries: list[tuple[float, str]]) -> str:
    rows = "".join(
        f'<DataSet timestep="{t!r}" group="" part="0" file="{_xml_escape(f)}"/>\n'
        for t, f in entries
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
            (tmp / fname).write_text(_vtu(points, arrays, t, step, compress), encoding="ascii")
            entries.append((t, fname))
            if box is not None and np.isfinite(box[0][frame]).all():
                lo, hi = box[0][frame], box[1][frame]
                if box[2] is None:
                    text, ext = _box_vtr(lo, hi, t, step, compress), "vtr"
                else:
                    text, ext = _box_hex(lo, hi, box[2][frame], t, step, compress), "vtu"
                (tmp / f"{stem}_boundingBox_{labels[frame]}.{ext}").write_text(
                    text, encoding="ascii"
                )
    return entries


def _write_mesh_frames(ds, tmp: Path, stem: str, compress: bool, progress) -> list:
    has_frames = "frame" in ds.dims
    n_frames = ds.sizes["frame"] if has_frames else 1
    times, steps = _clock(ds) if has_frames else (np.zeros(1), np.zeros(1, np.int64))
    labels = _labels(ds, steps)
    entries = []
    frames = range(n_frames)
    if progress_enabled(progress):
        from tqdm.auto import tqdm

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
        (tmp / fname).write_text(text, encoding="ascii")
        entries.append((float(times[frame]), fname))
    return entries
