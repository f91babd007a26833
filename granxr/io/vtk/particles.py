"""Particle trajectories from VTK series (``dump custom/vtk``, ``atom/vtk``, ``custom/vtm``).

:func:`open_vtk_trajectory` gives the same Dataset model as the text dump
reader (dims ``frame``, ``particle``; see ``granxr.testing.make_trajectory``):
both are built by :func:`granxr.io.particles.particle_dataset`.
``granxr.open_trajectory`` hands VTK content here.

What is undone from the VTK side
--------------------------------
* names: ``v`` -> ``vx vy vz``, ``i`` -> ``ix iy iz``, ``f`` -> ``fx fy fz``,
  ``omega`` -> ``omegax omegay omegaz`` (likewise ``tq``, ``angmom``, ``mu``),
  ``c_str[1-3]`` -> ``c_str[1] c_str[2] c_str[3]``; ``dump atom/vtk`` names
  ``radii`` -> ``radius``, ``velocity_lin`` -> ``v*``, ``velocity_ang`` ->
  ``omega*``, ``force`` -> ``f*``; any other k-component array ``a`` becomes
  ``a[1] .. a[k]``. Positions come from the points as ``x y z``.
* order: LIGGGHTS re-orders the fields (``id type mol`` is written
  ``id mol type``). When the deck (``in.*`` in the folder of the files or up
  to two folders above, or ``deck=``) has the ``dump ... custom/vtk`` command
  that wrote the files, its column order is restored. Otherwise the order is
  canonical: ``mol type element proc``, then ``x y z``, then the file order.
* box: ``box_lo``/``box_hi`` from the ``boundingBox`` companion files
  (``chute_5000.vtk`` -> ``chute_boundingBox_5000.vtk``, ``dump0.vtu`` ->
  ``dumpboundingBox_0.vtr``, ``.pvtr``), or the ``Domain`` block of a
  ``.vtm``. A triclinic box (one hexahedron) gives ``box_lo`` = the origin
  corner, ``box_hi`` = origin + edge lengths and ``box_tilt`` (xy, xz, yz).
  Without a box file the box is NaN.
* ``timestep(frame)`` from the number in each file name (a ``.pvd``'s own
  ``timestep`` is a frame index, so the vtm/vtu names are used); ``time``
  when ``dt=`` is given or a ``log.liggghts`` is found beside the files or
  one folder up.

Precision: VTK stores positions as float32; ``x y z`` stay **float32** (their
``comment`` attribute says so) so nothing pretends to more digits than the
file has. Other float fields are float64, integer fields keep an integer dtype
with :data:`granxr.testing.INT_FILL` for absent particles.

Laziness: opening parses only the ``id`` array of each frame (to align the
particles), the box files, and one frame in full (to learn the columns). Every
other column is parsed from its files when first accessed, one VTK array at a
time (``vx vy vz`` share one parse of ``v``); ``chunks=`` gives dask arrays
whose tasks each parse their frames. The columns are those of the first frame
that holds particles.

Examples
--------
>>> import os, tempfile
>>> import numpy as np
>>> from granxr.io.vtk.generic import write_vtk
>>> from granxr.io.vtk.model import VTKData
>>> from granxr.io.vtk.particles import open_vtk_trajectory
>>> folder = tempfile.mkdtemp()
>>> for step, ids in [(1000, [2, 1]), (2000, [3, 1, 2])]:
...     n = len(ids)
...     pts = np.arange(3 * n, dtype=np.float32).reshape(n, 3)
...     d = VTKData(kind="polydata", path="", points=pts,
...                 connectivity=np.arange(n), offsets=np.arange(n + 1),
...                 cell_types=np.ones(n, np.uint8),
...                 point_data={"id": np.array(ids, np.int32), "v": np.ones((n, 3))})
...     write_vtk(os.path.join(folder, f"run_{step}.vtk"), d)
>>> ds = open_vtk_trajectory(os.path.join(folder, "run_*.vtk"))
>>> ds.particle.values.tolist(), ds.timestep.values.tolist(), list(ds.data_vars)[:4]
([1, 2, 3], [1000, 2000], ['x', 'y', 'z', 'vx'])
>>> bool(np.isnan(ds.vx.sel(particle=3)[0]))
True
"""

from __future__ import annotations

import glob
import os
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import xarray as xr
from xarray.backends import BackendArray
from xarray.core import indexing

from granxr._cache import FRAMES
from granxr.conventions import INT_FILL, column_info
from granxr.errors import VTKFormatError
from granxr.io import paths as _paths
from granxr.io.vtk._box import box_file, box_from
from granxr.io.vtk._columns import (
    POINTS,
    column,
    column_specs,
    find_near,
    order_columns,
    read_deck_order,
)
from granxr.io.vtk.generic import read_vtk
from granxr.io.vtk.model import VTKData, file_key

__all__ = ["open_vtk_trajectory", "vtk_to_columns", "expand_vtk_paths", "step_from_name"]

step_from_name = _paths.step_from_name  # the one rule (granxr.io.paths), kept under this name


@dataclass
class _Frame:
    path: str
    step: int
    ids: np.ndarray
    box: tuple[np.ndarray, np.ndarray, np.ndarray | None] | None


def expand_vtk_paths(paths) -> list[str]:
    """Glob string / path / list -> files (:func:`granxr.io.paths.expand`); ``boundingBox`` dropped.

    Examples
    --------
    >>> expand_vtk_paths(["b_20.vtk", "b_3.vtk", "b_boundingBox_3.vtk"])
    ['b_20.vtk', 'b_3.vtk']
    """
    from granxr.io.paths import expand

    if not isinstance(paths, (str, os.PathLike)) and not any(
        glob.has_magic(os.fspath(p)) for p in paths
    ):
        items = [os.fspath(p) for p in paths]  # a list of files: read in the order given
    else:
        items = expand(paths, what="VTK file").files
    items = [p for p in items if "boundingBox" not in os.path.basename(p)]
    if not items:
        raise FileNotFoundError(f"no particle VTK files in {paths!r} (only boundingBox files)")
    return items


def vtk_to_columns(data: VTKData) -> tuple[np.ndarray | None, dict[str, np.ndarray]]:
    """Split a particle VTKData into ids and dump-style columns (``x``, ``vx``, ``c_s[1]``...).

    Returns
    -------
    ids : numpy.ndarray or None
        int64 atom ids (``None`` when the file has no ``id`` array).
    columns : dict
        Column name -> 1-D array, in file order, positions first.

    Examples
    --------
    >>> import numpy as np
    >>> d = VTKData(kind="polydata", path="", points=np.zeros((2, 3), np.float32),
    ...             point_data={"id": np.array([4, 5]), "c_str[1-3]": np.zeros((2, 3))})
    >>> ids, cols = vtk_to_columns(d)
    >>> ids.tolist(), list(cols)
    ([4, 5], ['x', 'y', 'z', 'c_str[1]', 'c_str[2]', 'c_str[3]'])
    """
    ids = data.point_data.get("id")
    ids = None if ids is None else ids.astype(np.int64).ravel()
    cols = {col: column(data, name, comp) for col, name, comp in column_specs(data)}
    return ids, cols


def _particle_part(data: VTKData) -> tuple[VTKData, VTKData | None]:
    """The particles (and the domain box, if any) of a file or multiblock."""
    if data.kind not in ("multiblock", "collection"):
        return data, None
    particles = domain = None
    for b in data.blocks:
        if b.data is None:
            continue
        if b.name == "Domain" or b.data.kind == "rectilinear_grid":
            domain = domain or b.data
        elif particles is None and (
            b.name == "Particles"
            or (b.data.kind == "unstructured_grid" and "id" in b.data.point_data)
        ):
            particles = b.data
    if particles is None:  # an empty frame (e.g. the step-0 vtm has no Particles block)
        particles = VTKData(kind="unstructured_grid", path=data.path)
    return particles, domain


def _read_frame(path: str, step: int | None, need_ids: bool = True) -> _Frame:
    """The frame index: ids and box only (no other array is parsed).

    Without ``need_ids`` (``align="row"``) a file without an ``id`` array is
    read too; its ids are -1 (unknown).
    """
    data = read_vtk(path, arrays={"id"}, geometry=False)
    particles, domain = _particle_part(data)
    ids = particles.point_data.get("id")
    if ids is None and not need_ids:
        ids = np.full(particles.n_points, -1, np.int64)
    elif ids is None:
        if particles.n_points:
            raise VTKFormatError(
                "no 'id' array: particles cannot be followed between frames (dump the id column)",
                path=path,
            )
        ids = np.zeros(0, np.int64)
    ids = ids.astype(np.int64).ravel()
    ordered = np.sort(ids)
    if need_ids and ordered.size and (ordered[1:] == ordered[:-1]).any():
        raise VTKFormatError("duplicate particle ids in one frame", path=path)
    box = None
    if domain is not None:
        box = box_from(domain)
    else:
        box_path = box_file(path)
        if box_path is not None:
            box = box_from(read_vtk(box_path))
    return _Frame(path, step if step is not None else -1, ids, box)


class _FrameArrays:
    """Reads one VTK array of one frame on demand, through the shared frame cache.

    ``vx``, ``vy``, ``vz`` share the array ``v``: the cache parses it once. Entries
    are keyed by the file's identity (path, size, mtime), so a rewritten file is
    read afresh; the cache (:data:`granxr._cache.FRAMES`) is bounded by the option
    ``cache_bytes``.
    """

    def __init__(self, paths: list[str]) -> None:
        self.paths = paths

    def get(self, frame: int, vtk_name: str) -> np.ndarray | None:
        key = ("vtk", file_key(self.paths[frame]), vtk_name)
        arr = FRAMES.get(key)
        if arr is not None:
            return arr
        if vtk_name == POINTS:
            data = read_vtk(self.paths[frame], arrays=(), geometry="points")
        else:
            data = read_vtk(self.paths[frame], arrays={vtk_name}, geometry=False)
        particles, _ = _particle_part(data)
        if vtk_name == POINTS:
            arr = particles.points
        else:
            arr = particles.point_data.get(vtk_name)
        if arr is not None:
            FRAMES.put(key, arr, arr.nbytes)
        return arr


class _ColumnArray(BackendArray):
    """One dump column over (frame, particle), parsed from the files when indexed."""

    def __init__(
        self,
        reader: _FrameArrays,
        vtk_name: str,
        comp: int | None,
        rows: list[np.ndarray],
        n_particles: int,
        dtype: np.dtype,
        fill,
    ) -> None:
        self.reader, self.vtk_name, self.comp, self.rows = reader, vtk_name, comp, rows
        self.shape = (len(rows), n_particles)
        self.dtype = np.dtype(dtype)
        self.fill = fill

    def __getitem__(self, key):
        return indexing.explicit_indexing_adapter(
            key, self.shape, indexing.IndexingSupport.BASIC, self._getitem
        )

    def _getitem(self, key):
        frame_key, particle_key = key
        frames = np.arange(self.shape[0])[frame_key]
        out = np.full((np.size(frames), self.shape[1]), self.fill, self.dtype)
        for i, k in enumerate(np.atleast_1d(frames)):
            if self.rows[k].size == 0:
                continue
            arr = self.reader.get(int(k), self.vtk_name)
            if arr is None:  # a column missing from this frame stays at the fill value
                continue
            out[i, self.rows[k]] = arr if self.comp is None else arr[:, self.comp]
        out = out[:, particle_key]
        return out[0] if np.ndim(frames) == 0 else out


def open_vtk_trajectory(
    paths: str | os.PathLike | Sequence[str | os.PathLike],
    *,
    units: str = "si",
    columns: Sequence[str] | None = None,
    dt: float | None = None,
    chunks: dict | int | str | None = None,
    deck: str | os.PathLike | None = None,
    progress: bool | None = None,
    align: str = "id",
    source_units: str | None = None,
) -> xr.Dataset:
    """Open a series of particle VTK files as a particles Dataset.

    Parameters
    ----------
    paths : str, path-like or list
        A glob (``"post/chute_*.vtk"``), one file, or a list; legacy ``.vtk``,
        XML ``.vtu/.vtp/.pvtu/.pvtp`` (also XML inside ``.vtk``), ``.vtm``
        multiblocks (their ``Particles`` block) or one ``.pvd``. Frames are
        sorted by the step in the file names; ``boundingBox`` files are used
        for the box, not as frames.
    units : {"si", "micro", "cgs", "nano"}
        Unit system of the result; values are converted when read.
    columns : sequence of str, optional
        Keep only these variables (dump names, e.g. ``["x", "y", "z", "radius"]``).
    dt : float, optional
        Timestep size in seconds; gives ``time(frame)``. Default: from a
        ``log.liggghts`` (or ``log.lammps``) beside the files or one folder up,
        as for text dumps.
    chunks : dict, int or str, optional
        Return dask-backed variables with these chunks (e.g. ``{"frame": 1}``).
    deck : str or path-like, optional
        The input deck that wrote the files (to restore the dump column order
        and ``boundary``); default: an ``in.*`` file found near the files.
    progress : bool, optional
        Show a progress bar while reading (default: the ``progress`` option).
    align : {"id", "row"}
        As in :func:`granxr.open_trajectory`: ``"id"`` aligns particles by
        atom id; ``"row"`` makes ``particle`` the row in the file (padded to
        the largest frame) with ``id(frame, particle)`` a variable (-1 for
        files without an ``id`` array, which only this mode can read).
    source_units : {"si", "cgs", "micro", "nano"}, optional
        The run's LIGGGHTS ``units`` style, as in :func:`granxr.open_trajectory`
        (default: from the run's log, else SI).

    Returns
    -------
    xarray.Dataset
        dims ``frame``, ``particle`` (sorted union of ids, or rows), ``spatial``.

    Raises
    ------
    granxr.errors.VTKFormatError
        A file is malformed or has no particle ids.

    Examples
    --------
    See the module docstring for a complete example:

    >>> from granxr.io.vtk.particles import step_from_name
    >>> step_from_name("post/stream_35000.vtk")
    35000
    """
    from granxr.io.particles import check_options
    from granxr.options import progress_enabled

    check_options(units, align, source_units)
    files = expand_vtk_paths(paths)
    entries: list[tuple[str, int | None]] = []
    if len(files) == 1 and _is_collection(files[0]):
        coll = read_vtk(files[0], blocks=False)
        for k, b in enumerate(coll.blocks):
            if b.path is None:
                continue
            step = step_from_name(b.path)
            entries.append((b.path, step if step is not None else k))
    else:
        entries = [(p, step_from_name(p)) for p in files]

    iterator = entries
    if progress_enabled(progress) and len(entries) > 20:
        from granxr.options import progress_bar as tqdm

        iterator = tqdm(entries, desc="reading VTK frames", unit="frame")
    frames = [_read_frame(p, s, need_ids=align == "id") for p, s in iterator]
    for k, fr in enumerate(frames):
        if fr.step < 0:
            fr.step = k

    decks = (
        [os.fspath(deck)]
        if deck is not None
        else [p for p in find_near(files, "in.*") if not p.endswith((".orig", "~"))]
    )
    deck_order = boundary = None
    for d in decks:
        deck_order, boundary = read_deck_order(d, [e[0] for e in entries])
        if deck_order is not None:
            break
    return _assemble(frames, deck_order, columns, align, units, dt, boundary, chunks, source_units)


def _is_collection(path: str) -> bool:
    with open(path, "rb") as f:
        head = f.read(1024)
    return b'type="Collection"' in head


def _flavour(path: str) -> str:
    from granxr.io.vtk.model import sniff_vtk

    return sniff_vtk(path) or "legacy"


def _schema(frames: list[_Frame]) -> tuple[list[tuple[str, str, int | None]], dict]:
    """Columns and dtypes from the first frame with particles (one full read)."""
    for fr in frames:
        if fr.ids.size:
            data, _ = _particle_part(read_vtk(fr.path))
            specs = column_specs(data)
            return specs, {col: column(data, name, comp).dtype for col, name, comp in specs}
    return [], {}


def _sorted_union(id_sets: list[np.ndarray]) -> np.ndarray:
    # sort-based: numpy's hash-based np.unique is several times slower on ids
    ids = np.sort(np.concatenate(id_sets)) if id_sets else np.zeros(0, np.int64)
    return ids[np.concatenate([[True], ids[1:] != ids[:-1]])] if ids.size else ids


def _assemble(
    frames: list[_Frame],
    deck_order,
    keep,
    align: str,
    units: str,
    dt,
    boundary: str,
    chunks=None,
    source_units: str | None = None,
) -> xr.Dataset:
    """The Dataset of a VTK series, built by :func:`granxr.io.particles.particle_dataset`."""
    from granxr.io.particles import particle_dataset, select_columns

    n_frames = len(frames)
    if align == "id":
        union = _sorted_union([fr.ids for fr in frames])
        rows = [np.searchsorted(union, fr.ids) for fr in frames]
    else:
        union = np.arange(max((fr.ids.size for fr in frames), default=0), dtype=np.int64)
        rows = [np.arange(fr.ids.size) for fr in frames]
    specs, dtypes = _schema(frames)
    by_name = {col: (name, comp) for col, name, comp in specs}
    ordered = order_columns(list(by_name), deck_order)
    available = (["id"] if align == "row" else []) + ordered
    names = select_columns(available, keep, align=align, where="the VTK files")

    reader = _FrameArrays([fr.path for fr in frames])
    variables, extra = {}, {}
    for name in names:
        if name == "id":  # align="row": the ids of each row (-1 for files without ids)
            ids = np.full((n_frames, union.size), INT_FILL, np.int64)
            for k, fr in enumerate(frames):
                ids[k, : fr.ids.size] = fr.ids
            variables["id"] = ids
            continue
        info = column_info(name)
        sample = dtypes[name]
        if info.is_int or sample.kind in "iu":
            dtype, fill = np.dtype(info.dtype if info.is_int else "int32"), INT_FILL
        elif name in ("x", "y", "z") and sample == np.float32:
            dtype, fill = np.dtype(np.float32), np.nan
            extra[name] = {"comment": "single precision, as stored in the VTK file"}
        else:
            dtype, fill = np.dtype(np.float64), np.nan
        vtk_name, comp = by_name[name]
        variables[name] = _ColumnArray(reader, vtk_name, comp, rows, union.size, dtype, fill)

    lo = np.full((n_frames, 3), np.nan)
    hi = np.full((n_frames, 3), np.nan)
    tilt = None
    for k, fr in enumerate(frames):
        if fr.box is None:  # no companion file: the box stays NaN
            continue
        lo[k], hi[k] = fr.box[0], fr.box[1]
        if fr.box[2] is not None:
            tilt = np.zeros((n_frames, 3)) if tilt is None else tilt
            tilt[k] = fr.box[2]
    return particle_dataset(
        variables,
        particle=union,
        align=align,
        timesteps=np.array([fr.step for fr in frames], np.int64),
        natoms=np.array([fr.ids.size for fr in frames], np.int64),
        box_lo=lo,
        box_hi=hi,
        box_tilt=tilt,
        units=units,
        dt=dt,
        files=[fr.path for fr in frames],
        format="vtk-" + ("xml" if _flavour(frames[0].path) == "xml" else "legacy"),
        boundary=boundary or "",
        extra_attrs=extra,
        chunks=chunks,
        source_units=source_units,
    )
