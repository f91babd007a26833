"""Wall meshes as xarray Datasets (``granxr.open_mesh``).

Reads ``dump mesh/vtk`` and ``mesh/gran/VTK`` (legacy ``.vtk``, ``.vtp``,
``.pvtp``), ``dump mesh/vtm`` (``.vtm``, or a ``.pvd`` of them; also the mesh
blocks of ``custom/vtm``), ``dump mesh/stl`` series and STL input meshes into
one Dataset:

* dims ``frame``, ``cell`` (triangles), ``vertex`` (3), ``spatial`` (x, y, z);
* ``points(frame, cell, vertex, spatial)``, or ``points(cell, vertex,
  spatial)`` when the mesh does not move (every frame has the same
  coordinates);
* CFD-DEM grids of hexahedra (VTK cell type 12: an ``UNSTRUCTURED_GRID`` in a legacy
  ``.vtk``, ASCII or binary, or a ``.vtu``) are read the same way, with ``vertex``
  of size 8 (VTK's node order) and the cell ``volume`` (exact for the trilinear
  cell, :func:`hexahedron_volume`) instead of ``area`` and ``normal``;
  ``attrs["cell_type"]`` is ``"triangle"`` or ``"hexahedron"``. A file mixing
  cell types is refused;
* cell data as ``(frame, cell)`` or ``(frame, cell, spatial)`` for 3-vectors
  (``normal_stress_average``, ``shear_stress_average``, ``stress``, ``wear``,
  ``v``, ``meshid``, ``owner`` ...), point data (``output interpolate``) as
  ``(frame, cell, vertex)``;
* ``area`` and ``normal`` computed from the geometry in 3D (float64, from the
  cross product of two edges; LIGGGHTS' own ``area`` array, when dumped, is
  kept as ``liggghts_area``);
* ``timestep(frame)`` from the step in the file names (a frame index for
  files without one, e.g. an input STL); ``mesh(cell)`` names the block or
  solid when several meshes are read together.
* values in ``units`` (SI by default), converted from the run's own ``units`` style
  (``units cgs``: cm), found beside the files as for particles
  (:func:`granxr.io.particles.in_run_units`) or given by ``source_units=``.

Triangles are put back in STL order by ``meshid`` when it was dumped and is
unique (MPI runs write triangles grouped by owner rank); without ``meshid``
the file order is kept.

An array that only some frames have (LIGGGHTS writes a wall's ``v`` only once
the mesh moves) or only some blocks of a multiblock frame have is kept: the
variables are the union over frames and blocks, NaN where the array was not
written (integer arrays keep their dtype and hold
:data:`granxr.conventions.INT_FILL` there, with ``encoding["_FillValue"]``),
and the variable's ``absent_frames`` attribute lists the frames without it.

Examples
--------
>>> import os, tempfile
>>> import numpy as np
>>> import granxr
>>> from granxr.io.vtk.generic import write_vtk
>>> from granxr.io.vtk.model import VTKData
>>> folder = tempfile.mkdtemp()
>>> tri = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 1]], np.float32)
>>> for step in (100, 200):
...     d = VTKData(kind="polydata", path="", points=tri, connectivity=np.arange(3),
...                 offsets=np.array([0, 3]), cell_types=np.array([5], np.uint8),
...                 cell_data={"normal_stress_average": np.array([step * 1.0])})
...     write_vtk(os.path.join(folder, f"wall_{step}.vtk"), d)
>>> mesh = granxr.open_mesh(os.path.join(folder, "wall_*.vtk"))
>>> {d: mesh.sizes[d] for d in ("frame", "cell", "vertex", "spatial")}
{'frame': 2, 'cell': 1, 'vertex': 3, 'spatial': 3}
>>> round(float(mesh.area[0]), 6)  # inclined triangle: sqrt(2) / 2
0.707107
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
import xarray as xr

from granxr.conventions import INT_FILL
from granxr.errors import VTKFormatError
from granxr.io.vtk.generic import read_vtk
from granxr.io.vtk.model import VTK_HEXAHEDRON, VTK_TRIANGLE, VTKData, sniff_vtk
from granxr.io.vtk.particles import expand_vtk_paths, step_from_name

__all__ = ["open_mesh", "triangle_geometry", "hexahedron_volume"]

_CELL_KINDS = {VTK_TRIANGLE: "triangle", VTK_HEXAHEDRON: "hexahedron"}

_UNITS = {
    "normal_stress_average": ("Pa", "average normal stress on the element"),
    "shear_stress_average": ("Pa", "average shear stress on the element"),
    "stress": ("Pa", "stress components (force / area) on the element"),
    "v": ("m s-1", "wall velocity of the element"),
    "liggghts_area": ("m2", "element area as written by LIGGGHTS"),
    "meshid": ("1", "triangle index in the STL file"),
    "owner": ("1", "owning MPI rank"),
    "wear": ("1", "accumulated wear (model units)"),
    "active_edges": ("1", "active edges"),
    "active_corners": ("1", "active corners"),
    "nneighs": ("1", "number of neighbour elements"),
}


@dataclass
class _MeshFrame:
    path: str
    step: int | None
    triangles: np.ndarray  # (n, k, 3): the vertices of each cell (k = 3, or 8 for hexahedra)
    cell_data: dict[str, np.ndarray] = field(default_factory=dict)  # (n,) / (n, k)
    point_data: dict[str, np.ndarray] = field(default_factory=dict)  # (n, 3) / (n, 3, k)
    mesh_names: np.ndarray | None = None  # (n,) block or solid name
    cell_kind: str = "triangle"  # or "hexahedron"


def triangle_geometry(points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Area and unit normal of triangles from their vertices, in 3D.

    Parameters
    ----------
    points : array-like or xarray.DataArray
        ``(..., 3 vertices, 3 coordinates)``; a DataArray needs dims
        ``vertex`` and ``spatial``.

    Returns
    -------
    area, normal
        ``area`` of shape ``(...)``, ``normal`` of shape ``(..., 3)``
        (right-hand rule over the vertex order; NaN for degenerate triangles).

    Examples
    --------
    >>> import numpy as np
    >>> a, n = triangle_geometry(np.array([[0, 0, 0], [1, 0, 0], [0, 1, 1]], float))
    >>> round(float(a), 6), np.round(n, 6).tolist()
    (0.707107, [0.0, -0.707107, 0.707107])
    """
    if isinstance(points, xr.DataArray):
        p = points.astype(np.float64)
        e1 = p.isel(vertex=1) - p.isel(vertex=0)
        e2 = p.isel(vertex=2) - p.isel(vertex=0)
        cross = xr.cross(e1, e2, dim="spatial")
        norm = np.sqrt((cross**2).sum("spatial"))
        return 0.5 * norm, cross / norm.where(norm > 0)
    p = np.asarray(points, dtype=np.float64)
    cross = np.cross(p[..., 1, :] - p[..., 0, :], p[..., 2, :] - p[..., 0, :])
    norm = np.linalg.norm(cross, axis=-1)
    with np.errstate(invalid="ignore", divide="ignore"):
        normal = cross / np.where(norm > 0, norm, np.nan)[..., None]
    return 0.5 * norm, normal


# 2-point Gauss rule on [0, 1]^3 (exact for the trilinear Jacobian determinant)
_GAUSS = 0.5 + np.array([-0.5, 0.5]) / np.sqrt(3.0)
# VTK hexahedron nodes in the reference cube (VTK_HEXAHEDRON node order)
_HEX_NODES = np.array(
    [[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0], [0, 0, 1], [1, 0, 1], [1, 1, 1], [0, 1, 1]],
    dtype=np.float64,
)


def hexahedron_volume(points: np.ndarray) -> np.ndarray:
    """Volume of hexahedra (VTK cell type 12) from their 8 vertices.

    The cell is VTK's trilinear hexahedron (nodes 0-3 one face, 4-7 the
    opposite one, ``4 + k`` above ``k``); its volume, the integral of the
    Jacobian determinant over the reference cube, is exact with a 2-point Gauss
    rule per direction, also for skewed cells with non-planar faces. The sign
    of the node order is dropped (either orientation gives a positive volume).

    Parameters
    ----------
    points : array-like
        ``(..., 8 vertices, 3 coordinates)``.

    Returns
    -------
    numpy.ndarray
        ``(...)`` volumes.

    Examples
    --------
    >>> import numpy as np
    >>> cube = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0],
    ...                  [0, 0, 1], [1, 0, 1], [1, 1, 1], [0, 1, 1]], float)
    >>> round(float(hexahedron_volume(cube * [2, 3, 4])), 12)
    24.0
    >>> sheared = cube.copy(); sheared[4:, 0] += 5.0  # a parallelepiped: base x height
    >>> round(float(hexahedron_volume(sheared)), 12)
    1.0
    """
    p = np.asarray(points, dtype=np.float64)
    if p.shape[-2:] != (8, 3):
        raise ValueError(f"hexahedra need (..., 8, 3) vertices, got shape {p.shape}")
    total = np.zeros(p.shape[:-2])
    n = _HEX_NODES
    for u in _GAUSS:
        for v in _GAUSS:
            for w in _GAUSS:
                # derivatives of the 8 trilinear shape functions at (u, v, w)
                fu = np.where(n[:, 0] == 1, 1.0, -1.0) * np.where(n[:, 1] == 1, v, 1 - v)
                fu = fu * np.where(n[:, 2] == 1, w, 1 - w)
                fv = np.where(n[:, 1] == 1, 1.0, -1.0) * np.where(n[:, 0] == 1, u, 1 - u)
                fv = fv * np.where(n[:, 2] == 1, w, 1 - w)
                fw = np.where(n[:, 2] == 1, 1.0, -1.0) * np.where(n[:, 0] == 1, u, 1 - u)
                fw = fw * np.where(n[:, 1] == 1, v, 1 - v)
                jac = np.stack([fu @ p, fv @ p, fw @ p], axis=-2)  # (..., 3, 3)
                total += np.linalg.det(jac) / 8.0
    return np.abs(total)


def _from_vtk(path: str, data: VTKData, step: int | None, block: str | None) -> _MeshFrame:
    if data.kind in ("multiblock", "collection"):
        parts, names = [], []
        for b in data.blocks:
            if b.data is None or (block is not None and b.name != block):
                continue
            if b.data.kind == "multiblock":
                sub = _from_vtk(path, b.data, step, None)
                parts.append(sub)
                names.append(sub.mesh_names)
                continue
            if (
                b.data.kind != "polydata"
                or not b.data.n_cells
                or not np.all(b.data.cell_types == VTK_TRIANGLE)
            ):
                continue  # particles, contact lines, the domain box: not meshes
            parts.append(_from_vtk(path, b.data, step, None))
            names.append(np.full(b.data.n_cells, b.name, dtype=object))
        if not parts:
            wanted = f"a block named {block!r}" if block else "triangle mesh blocks"
            raise VTKFormatError(
                f"no {wanted} (blocks: {[b.name for b in data.blocks]})", path=path
            )
        return _concat(path, step, parts, np.concatenate(names))
    found = sorted(set(data.cell_types.tolist()))
    if len(found) > 1 or (found and found[0] not in _CELL_KINDS):
        raise VTKFormatError(
            "a mesh must be all triangles (VTK cell type 5) or all hexahedra (type 12); "
            f"found types {found}",
            path=path,
        )
    kind = _CELL_KINDS[found[0]] if found else "triangle"
    k = 8 if kind == "hexahedron" else 3
    tri = data.cell_array() if data.n_cells else np.zeros((0, k), np.int64)
    frame = _MeshFrame(
        path,
        step,
        data.points[tri].astype(np.float64) if tri.size else np.zeros((0, k, 3)),
        cell_kind=kind,
    )
    frame.cell_data = dict(data.cell_data)
    for name, arr in data.point_data.items():
        frame.point_data[name] = arr[tri]
    return frame


def _fill_dtype(dtype: np.dtype) -> tuple[np.dtype, float | int]:
    """Dtype and fill value for the places where an array was not written."""
    if dtype.kind in "iu":
        target = np.promote_types(dtype, np.int32)
        if target.kind == "i":
            return target, INT_FILL
    return np.promote_types(dtype, np.float32), np.nan


def _union(
    path: str, what: str, arrays: list[dict[str, np.ndarray]], counts: list[int]
) -> tuple[dict[str, np.ndarray], dict[str, list[int]]]:
    """Concatenate same-named arrays of several parts, filling the parts that lack one.

    Returns the arrays (first axis: the parts one after the other) and, per
    name, the indices of the parts that did not have it.
    """
    names = list(dict.fromkeys(k for part in arrays for k in part))
    out, absent = {}, {}
    for name in names:
        have = [part[name] for part in arrays if name in part]
        trailing = {a.shape[1:] for a in have}
        if len(trailing) > 1:
            raise VTKFormatError(
                f"{what} array {name!r} has different component counts "
                f"{sorted(trailing)} in different frames or blocks",
                path=path,
            )
        dtype = np.result_type(*have)
        missing = [k for k, part in enumerate(arrays) if name not in part]
        if missing:
            dtype, fill = _fill_dtype(dtype)
            blank = [np.full((n, *have[0].shape[1:]), fill, dtype) for n in counts]
        out[name] = np.concatenate(
            [
                part[name].astype(dtype, copy=False) if name in part else blank[k]
                for k, part in enumerate(arrays)
            ]
        )
        if missing:
            absent[name] = missing
    return out, absent


def _concat(path: str, step, parts: list[_MeshFrame], names: np.ndarray) -> _MeshFrame:
    out = _MeshFrame(path, step, np.concatenate([p.triangles for p in parts]))
    counts = [p.triangles.shape[0] for p in parts]
    out.cell_data, _ = _union(path, "cell", [p.cell_data for p in parts], counts)
    out.point_data, _ = _union(path, "point", [p.point_data for p in parts], counts)
    out.mesh_names = names
    return out


def _read_frame(path: str, step: int | None, block: str | None) -> _MeshFrame:
    if sniff_vtk(path) is None:
        from granxr.io.stl import read_stl

        stl = read_stl(path)
        frame = _MeshFrame(path, step, stl.triangles)
        if len(stl.solids) > 1:
            frame.mesh_names = np.concatenate(
                [np.full(b - a, name, dtype=object) for name, a, b in stl.solids]
            )
        return frame
    return _from_vtk(path, read_vtk(path), step, block)


def _stl_order(frame: _MeshFrame) -> None:
    """Sort triangles by meshid (within each mesh) when it is there and unique."""
    meshid = frame.cell_data.get("meshid")
    if meshid is None or meshid.ndim != 1:
        return
    groups = frame.mesh_names if frame.mesh_names is not None else np.zeros(meshid.size)
    keys = np.unique(groups.astype(str)) if frame.mesh_names is not None else [None]
    for key in keys:
        sel = np.ones(meshid.size, bool) if key is None else groups.astype(str) == key
        if np.unique(meshid[sel]).size != sel.sum():
            return  # ids repeat (several meshes merged): keep the file order
    if frame.mesh_names is not None:
        first = {k: i for i, k in enumerate(dict.fromkeys(frame.mesh_names.astype(str)))}
        order = np.lexsort((meshid, [first[n] for n in frame.mesh_names.astype(str)]))
    else:
        order = np.argsort(meshid, kind="stable")
    frame.triangles = frame.triangles[order]
    frame.cell_data = {k: v[order] for k, v in frame.cell_data.items()}
    frame.point_data = {k: v[order] for k, v in frame.point_data.items()}
    if frame.mesh_names is not None:
        frame.mesh_names = frame.mesh_names[order]


def _entries(paths) -> list[tuple[str, int | None]]:
    files = expand_vtk_paths(paths)
    if len(files) == 1 and sniff_vtk(files[0]) == "xml":
        with open(files[0], "rb") as f:
            head = f.read(1024)
        if b'type="Collection"' in head:
            coll = read_vtk(files[0], blocks=False)
            return [(b.path, step_from_name(b.path)) for b in coll.blocks if b.path]
    return [(p, step_from_name(p)) for p in files]


def open_mesh(
    paths: str | os.PathLike | Sequence[str | os.PathLike],
    *,
    block: str | None = None,
    units: str = "si",
    source_units: str | None = None,
    progress: bool | None = None,
) -> xr.Dataset:
    """Open a wall-mesh series (or one mesh file) as a mesh Dataset.

    Parameters
    ----------
    paths : str, path-like or list
        A glob (``"post/mesh_*.vtk"``), one file or a list: legacy or XML
        VTK mesh dumps, ``.vtm``/``.pvd`` multiblocks, ``mesh/stl`` output
        or STL input meshes, or grids of hexahedra (legacy ``.vtk`` or ``.vtu``,
        e.g. a CFD-DEM fluid mesh). Files are sorted by the step in their names.
    block : str, optional
        For multiblock files: read only the block with this name (``"cad"``);
        default: every triangle-mesh block, concatenated, with ``mesh(cell)``
        telling them apart.
    units : {"si", "micro", "cgs", "nano"}
        Unit system of the result. The files hold the numbers of the run's own
        ``units`` style (``units cgs``: centimetres, dyn/cm2): it is found in the run's
        log (or ``in.*`` deck) beside the files or one folder up, as for particles
        (:func:`granxr.io.particles.source_units_near`), else SI, and said in
        ``attrs["source_units"]`` and ``attrs["source_units_from"]``.
    source_units : {"si", "cgs", "micro", "nano"}, optional
        The run's ``units`` style, when no log or deck beside the files says it (it is
        checked against them: a disagreement is a :class:`granxr.errors.UnitsError`).
        An input STL is taken to be in the run's units (a deck's ``scale`` is not applied).
    progress : bool, optional
        Progress bar for long series (default: the ``progress`` option).

    Returns
    -------
    xarray.Dataset
        See the module docstring for the variables and dims.

    Raises
    ------
    granxr.errors.VTKFormatError, granxr.errors.STLFormatError
        Malformed files, cells other than triangles or hexahedra (or a mix), or
        frames whose cell count or cell type differs.
    granxr.errors.UnitsError
        ``source_units`` differs from the run's log (or deck), or the run's style is one
        granxr does not read.

    Examples
    --------
    See the module docstring; for an STL input mesh:

    >>> import os, tempfile, granxr
    >>> p = os.path.join(tempfile.mkdtemp(), "plate.stl")
    >>> with open(p, "w") as f:
    ...     _ = f.write("solid s\\nfacet normal 0 0 1\\nouter loop\\nvertex 0 0 0\\n"
    ...                 "vertex 2 0 0\\nvertex 0 2 0\\nendloop\\nendfacet\\nendsolid s\\n")
    >>> granxr.open_mesh(p).area.values.tolist()
    [2.0]
    """
    from granxr.io.particles import check_options, in_run_units
    from granxr.options import progress_enabled

    check_options(units, "id", source_units)
    entries = _entries(paths)
    from granxr.io.sniff import MESH, check_opener

    check_opener(entries[0][0], MESH)  # e.g. a text dump is not read as a binary STL
    iterator = entries
    if progress_enabled(progress) and len(entries) > 20:
        from granxr.options import progress_bar as tqdm

        iterator = tqdm(entries, desc="reading mesh frames", unit="frame")
    frames = [_read_frame(p, s, block) for p, s in iterator]
    for fr in frames:
        _stl_order(fr)
    # the numbers of the run's own units: labelled so, then expressed in `units`
    return in_run_units(_assemble(frames), [fr.path for fr in frames], source_units, units)


def _assemble(frames: Sequence[_MeshFrame]) -> xr.Dataset:
    n_cells = frames[0].triangles.shape[0]
    kind = frames[0].cell_kind
    for fr in frames:
        if fr.triangles.shape[0] != n_cells or fr.cell_kind != kind:
            plural = {"triangle": "triangles", "hexahedron": "hexahedra"}
            raise VTKFormatError(
                f"{fr.triangles.shape[0]} {plural[fr.cell_kind]}, but the first frame "
                f"({frames[0].path}) has {n_cells} {plural[kind]}",
                path=fr.path,
            )
    pts = np.stack([fr.triangles for fr in frames])  # (frame, cell, vertex, spatial)
    static = bool(np.all(pts == pts[:1]))
    data_vars: dict[str, xr.Variable] = {}
    geo_dims = ("cell",) if static else ("frame", "cell")
    geo_pts = pts[0] if static else pts
    data_vars["points"] = xr.Variable(
        geo_dims + ("vertex", "spatial"), geo_pts, {"units": "m", "long_name": f"{kind} vertices"}
    )
    derived = {"area": "liggghts_area"}  # a file's own array of a derived name is renamed
    if kind == "hexahedron":
        derived = {"volume": "file_volume"}
        data_vars["volume"] = xr.Variable(
            geo_dims,
            hexahedron_volume(geo_pts),
            {"units": "m3", "long_name": "hexahedron volume (trilinear cell)"},
        )
    else:
        area, normal = triangle_geometry(geo_pts)
        data_vars["area"] = xr.Variable(
            geo_dims, area, {"units": "m2", "long_name": "triangle area (3D geometry)"}
        )
        data_vars["normal"] = xr.Variable(
            geo_dims + ("spatial",),
            normal,
            {"units": "1", "long_name": "unit normal (right-hand rule)"},
        )

    counts = [n_cells] * len(frames)
    for attr, base_dims, what in (
        ("cell_data", ("frame", "cell"), "cell"),
        ("point_data", ("frame", "cell", "vertex"), "point"),
    ):
        arrays, absent = _union(frames[0].path, what, [getattr(fr, attr) for fr in frames], counts)
        for name, flat in arrays.items():
            stacked = flat.reshape(len(frames), n_cells, *flat.shape[1:])
            out_name = derived.get(name, name) if what == "cell" else name
            dims = base_dims
            if stacked.ndim == len(base_dims) + 1:
                dims += ("spatial",) if stacked.shape[-1] == 3 else (f"{out_name}_component",)
            units, long_name = _UNITS.get(out_name, (None, out_name))
            if what == "point":
                long_name += " (at vertices)"
                out_name = out_name if out_name not in data_vars else f"{out_name}_vertex"
            attrs = {"long_name": long_name} | ({"units": units} if units else {})
            encoding = {}
            if name in absent:
                fill = "NaN" if stacked.dtype.kind == "f" else f"the fill value {INT_FILL}"
                attrs["absent_frames"] = np.asarray(absent[name], np.int64)
                attrs["comment"] = (
                    f"not written in every frame: {fill} in the frames listed in absent_frames"
                )
                if stacked.dtype.kind == "i":
                    encoding["_FillValue"] = INT_FILL
            data_vars[out_name] = xr.Variable(dims, stacked, attrs, encoding)

    steps = [fr.step if fr.step is not None else k for k, fr in enumerate(frames)]
    coords = {
        "frame": ("frame", np.arange(len(frames))),
        "timestep": ("frame", np.array(steps, np.int64), {"long_name": "LIGGGHTS timestep"}),
        "cell": ("cell", np.arange(n_cells)),
        "vertex": ("vertex", np.arange(pts.shape[2])),
        "spatial": ("spatial", np.array(["x", "y", "z"])),
    }
    if frames[0].mesh_names is not None:
        coords["mesh"] = (
            "cell",
            frames[0].mesh_names.astype(str),
            {"long_name": "mesh (block or solid) of the triangle"},
        )
    fmt = "stl" if frames[0].path.lower().endswith(".stl") else "vtk"
    return xr.Dataset(
        data_vars,
        coords=coords,
        attrs={
            "source": ", ".join(fr.path for fr in frames),
            "format": fmt,
            "units_system": "si",
            "Conventions": "CF-1.11",
            "mesh_motion": "static" if static else "moving",
            "cell_type": kind,
        },
    )
