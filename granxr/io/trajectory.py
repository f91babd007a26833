"""``granxr.open_trajectory``: one entry point for particle trajectories, chosen by content.

Examples
--------
>>> import granxr, tempfile, os
>>> ds0 = granxr.testing.make_trajectory(n_particles=5, n_frames=3, seed=0)
>>> path = granxr.testing.write_dump(ds0, os.path.join(tempfile.mkdtemp(), "t.dump"))
>>> ds = granxr.open_trajectory(path, chunks={"frame": 1}, dt=1e-5)
>>> ds.x.chunks[0]
(1, 1, 1)
"""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence

import numpy as np
import xarray as xr
from xarray.backends import BackendArray
from xarray.core import indexing

__all__ = ["open_trajectory"]


def open_trajectory(
    paths,
    *,
    units: str = "si",
    align: str = "id",
    columns: Sequence[str] | None = None,
    chunks: Mapping[str, int] | int | str | None = None,
    dt: float | None = None,
    refresh_index: bool = False,
    source_units: str | None = None,
) -> xr.Dataset:
    """Open LIGGGHTS particle output as a lazy Dataset (dims ``frame``, ``particle``).

    The reader is chosen by file content, not by extension: LIGGGHTS/LAMMPS
    text dumps (plain, ``.gz``, ``.bz2``; one file, a glob, a ``%``
    per-processor pattern, or a list), binary ``.bin`` dumps, VTK particle
    files (legacy ``.vtk``, XML ``.vtu/.vtp``, ``.vtm``, ``.pvd``), H5MD and
    NetCDF.

    Parameters
    ----------
    paths : path-like, str pattern or sequence of path-like
        ``"post/dump.chute"``, ``"post/dump.*.liggghts"`` (one file per frame,
        natural sort), ``"post/dump.%.*.txt"`` (one file per processor, merged
        into one frame), or a list of files of one run.
    units : {"si", "micro", "cgs", "nano"}
        Unit system of the returned values (any key of :data:`granxr.units.SYSTEMS`),
        converted from the run's own system (``source_units``).
    align : {"id", "row"}
        ``"id"``: ``particle`` is the sorted union of atom ids, so
        ``ds.sel(particle=42)`` follows one grain. ``"row"``: ``particle`` is
        the row number (padded to the largest frame) and ``id`` is a variable.
    columns : sequence of str, optional
        Only these columns become variables (and only they are ever parsed).
        For ``.bin`` dumps, the names of all columns in file order (the format
        does not store them; default: read from the deck beside the file).
    chunks : mapping, int or "auto", optional
        Dask chunks, e.g. ``{"frame": 10}``; each task parses its own frames.
        None gives lazily indexed (not dask) variables.
    dt : float, optional
        Timestep size in seconds; gives ``time(frame)``. Default: from a
        ``log.liggghts`` beside the dump (or one folder up) when it is there.
    refresh_index : bool
        Rebuild the cached frame index.
    source_units : {"si", "cgs", "micro", "nano"}, optional
        The LIGGGHTS ``units`` style of the run that wrote the files (``micro``
        is LIGGGHTS' um/us/pg, ``nano`` nm/ns/ag). Default: the ``units`` line
        the run's log echoes (found as for ``dt``), else the input decks
        (``in.*``) beside the files, else SI (LIGGGHTS' default ``lj`` is read as
        SI with a :class:`granxr.errors.UnitsWarning`). Attributes
        ``source_units`` and ``source_units_from`` say which and why. Saved files
        (H5MD, NetCDF) carry their own units and refuse it.

    Returns
    -------
    xarray.Dataset
        Per DESIGN §2.1: variables per column, ``box_lo``/``box_hi``
        (``box_tilt`` when triclinic), coords ``particle``, ``frame``,
        ``timestep``, ``natoms`` and (when known) ``time``.

    Raises
    ------
    granxr.errors.DumpFormatError
        Malformed dump (the message names file, frame and line).
    granxr.errors.UnitsError
        ``source_units`` differs from the run's log (or deck), or the run's style is
        not one granxr reads.
    FileNotFoundError
        No file matches.

    Examples
    --------
    >>> import granxr, tempfile, os
    >>> ds0 = granxr.testing.make_trajectory(n_particles=6, n_frames=3, seed=2,
    ...                                      insert_over_time=True)
    >>> path = granxr.testing.write_dump(ds0, os.path.join(tempfile.mkdtemp(), "t.dump"))
    >>> ds = granxr.open_trajectory(path, units="micro")
    >>> ds.natoms.values.tolist(), ds.x.attrs["units"]
    ([2, 4, 6], 'um')
    >>> bool(ds.x.isel(frame=0).isnull().sum() == 4)
    True
    """
    from granxr.io.backend import open_dump_dataset
    from granxr.io.particles import check_options
    from granxr.io.paths import expand
    from granxr.io.sniff import TRAJECTORY, check_opener, sniff

    check_options(units, align, source_units)
    found = expand(paths, what="particle file")
    files = found.files
    if isinstance(paths, (str, os.PathLike)) and os.path.isdir(paths):
        files = [f for f in files if TRAJECTORY in sniff(f).openers]
        if not files:
            raise FileNotFoundError(f"no particle files in the folder {os.fspath(paths)!r}")
        paths = files
    # a glob over a VTK series also matches its boundingBox companions: judge a particle file
    first = next((f for f in files if "boundingBox" not in os.path.basename(f)), files[0])
    kind = check_opener(first, TRAJECTORY)
    vtk_like = kind.kind == "unknown" and kind.flavour in ("legacy", "xml")  # VTK's own error
    if kind.kind in ("vtk-particles", "vtm", "pvd") or vtk_like:
        if found.per_processor:
            raise ValueError(
                f"{first}: the files look like per-processor pieces (one field of the names "
                "runs over the ranks 0..P-1); granxr merges per-processor pieces only for "
                "text and binary dumps (VTK: open the .pvtu/.pvtp master files)"
            )
        from granxr.io.vtk.particles import open_vtk_trajectory

        # refresh_index: a VTK series has no cached index (every open reads the files)
        return open_vtk_trajectory(
            paths,
            units=units,
            columns=columns,
            dt=dt,
            chunks=chunks,
            align=align,
            source_units=source_units,
        )
    if kind.kind in ("h5md", "netcdf-cf"):
        if source_units is not None:
            from granxr.errors import UnitsError

            raise UnitsError(
                f"{first}: source_units={source_units!r} is for LIGGGHTS output; a saved "
                f"file ({kind.kind}) carries its own units (open it without source_units=)"
            )
        # refresh_index: saved files are read directly, there is no index to rebuild
        return _open_saved(files, kind.kind, units, align, columns, chunks, dt)
    return open_dump_dataset(
        paths,
        units=units,
        align=align,
        columns=columns,
        chunks=chunks,
        dt=dt,
        refresh_index=refresh_index,
        source_units=source_units,
    )


def _open_saved(files, kind, units, align, columns, chunks, dt) -> xr.Dataset:
    """H5MD or CF NetCDF files, each built by the one builder, joined lazily along ``frame``."""
    if kind == "h5md":
        from granxr.io.export.h5md import open_h5md as reader
    else:
        from granxr.io.export.netcdf_read import open_netcdf as reader

    columns = None if columns is None else list(columns)
    if len(files) == 1:
        return reader(files[0], units=units, align=align, columns=columns, chunks=chunks, dt=dt)
    # each file lazily (not dask), joined by frame-mapping arrays, chunked once as a whole
    parts = [reader(f, units=units, align=align, columns=columns, dt=dt) for f in files]
    out = _concat_frames(parts, files)
    if chunks is not None:
        out = out.chunk(dict(chunks) if isinstance(chunks, Mapping) else chunks)
    return out


class _FramesArray(BackendArray):
    """One variable of several files as one lazy array along ``frame``.

    Frame ``k`` is read from the file that holds it (``parts[i]``, a lazily indexed
    :class:`xarray.Variable` of one file, dims ``(frame, particle, ...)``), only when
    asked for; its particles go to their columns of the union (``columns[i]``), the
    particles a file does not have hold ``fill``. Picklable when the parts are.
    """

    def __init__(self, parts, columns, n_particles: int, dtype, fill):
        self.parts, self.columns, self.fill = parts, columns, fill
        self.starts = np.cumsum([0] + [p.shape[0] for p in parts])
        self.shape = (int(self.starts[-1]), n_particles, *parts[0].shape[2:])
        self.dtype = np.dtype(dtype)

    def __getitem__(self, key: indexing.ExplicitIndexer) -> np.ndarray:
        return indexing.explicit_indexing_adapter(
            key, self.shape, indexing.IndexingSupport.OUTER, self._raw
        )

    def _raw(self, key: tuple) -> np.ndarray:
        frames = np.arange(self.shape[0])[key[0]]
        wanted = np.atleast_1d(frames)
        out = np.full((wanted.size, *self.shape[1:]), self.fill, dtype=self.dtype)
        owner = np.searchsorted(self.starts, wanted, side="right") - 1
        for i in np.unique(owner):  # one read per file, of its frames asked for only
            rows = np.flatnonzero(owner == i)
            part = self.parts[i]  # lazily indexed: only these frames are read
            values = part.isel(frame=wanted[rows] - self.starts[i]).values
            out[np.ix_(rows, self.columns[i])] = values
        out = out[(slice(None), *key[1:])]  # outer indexing: each key a slice, int or 1-D
        return out[0] if np.ndim(frames) == 0 else out


def _concat_frames(parts: list[xr.Dataset], files: list[str]) -> xr.Dataset:
    """Datasets of one run, one after the other along ``frame`` (union of particles).

    The ``(frame, particle, ...)`` variables that are not dask-backed stay lazy
    (:class:`_FramesArray`): a frame is read from its file when asked for. The rest
    (box, steps, times, per-frame observables; dask-backed variables, which stay
    lazy there; Datasets without particles, such as meshes) is joined by
    :func:`xarray.concat`.
    """
    from granxr.conventions import INT_FILL
    from granxr.errors import FormatError

    names = set(parts[0].data_vars)
    for ds, path in zip(parts[1:], files[1:], strict=True):
        if set(ds.data_vars) != names:
            raise FormatError(
                f"variables {sorted(ds.data_vars)} differ from {sorted(names)} of "
                f"{files[0]}; files of one run are concatenated along frame",
                path=path,
            )
    fill = {
        n: v.encoding.get("_FillValue", INT_FILL)
        for n, v in parts[0].data_vars.items()
        if v.dtype.kind in "iu"
    }
    order = [n for n in parts[0].variables if n != "frame"] + ["frame"]
    big = [  # dask-backed variables are joined lazily by xr.concat itself
        n
        for n, v in parts[0].variables.items()
        if v.dims[:2] == ("frame", "particle")
        and all(n not in ds.variables or ds[n].chunks is None for ds in parts)
    ]
    for ds, path in zip(parts[1:], files[1:], strict=True):
        for name in big:
            dims = ds[name].dims if name in ds.variables else None
            if dims != parts[0][name].dims:
                raise FormatError(
                    f"{name} has dims {dims}, not {parts[0][name].dims} as in {files[0]}; "
                    "files of one run are concatenated along frame",
                    path=path,
                )
    light = [ds.drop_vars(["frame", *big], errors="ignore") for ds in parts]
    extra = {"fill_value": fill} if fill else {}
    out = xr.concat(
        light,
        dim="frame",
        join="outer",
        data_vars="minimal",
        coords="minimal",
        compat="override",
        combine_attrs="override",
        **extra,
    )
    lazy = {}
    if big:
        union = out.get_index("particle")
        columns = [union.get_indexer(ds.get_index("particle")) for ds in parts]
    for name in big:
        first = parts[0][name].variable
        # a file without some of the particles is filled as xarray.concat fills it
        dtypes = [
            _fill(ds[name].dtype, fill.get(name))[0] if cols.size < union.size else ds[name].dtype
            for ds, cols in zip(parts, columns, strict=True)
        ]
        dtype = np.result_type(*dtypes)
        value = _fill(dtype, fill.get(name))[1]
        variables = [ds[name].variable for ds in parts]
        array = _FramesArray(variables, columns, union.size, dtype, value)
        encoding = dict(first.encoding)
        if name in fill:  # the CF fill stays declared, so a round trip is exact
            encoding["_FillValue"] = fill[name]
        lazy[name] = xr.Variable(
            first.dims, indexing.LazilyIndexedArray(array), dict(first.attrs), encoding
        )
    for name, value in fill.items():
        if name in out.variables:
            out[name].encoding["_FillValue"] = value
    out = out.assign_coords(frame=("frame", np.arange(out.sizes["frame"])))
    coords = set(out.coords) | {n for n in big if n in parts[0].coords}
    every = {**out.variables, **lazy}
    out = xr.Dataset(
        {n: every[n] for n in order if n not in coords},
        coords={n: every[n] for n in order if n in coords},
        attrs=out.attrs,
    )
    sources = (str(p.attrs.get("source", f)) for p, f in zip(parts, files, strict=True))
    out.attrs["source"] = ", ".join(sources)
    return out


def _fill(dtype: np.dtype, fill) -> tuple[np.dtype, object]:
    """(dtype, value) for particles a file does not have, as :func:`xarray.concat` fills
    them: integers their CF fill (without one: NaN, as floats), floats NaN, times NaT,
    anything else NaN (as objects)."""
    dtype = np.dtype(dtype)
    if dtype.kind in "iu":
        return (dtype, fill) if fill is not None else (np.dtype("float64"), np.nan)
    if dtype.kind in "fc":
        return dtype, np.nan
    if dtype.kind in "mM":
        return dtype, np.array("NaT", dtype)
    return np.dtype(object), np.nan
