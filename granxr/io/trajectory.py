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

import xarray as xr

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
        Unit system of the returned values (LIGGGHTS output is read as SI).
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
    from granxr.backend import open_dump_dataset, sniff
    from granxr.io.index import expand_paths

    files, _ = expand_paths(paths)
    first = files[0]
    kind = sniff(first)
    lower = os.fspath(first).lower()
    if kind == "vtk" or lower.endswith((".vtm", ".pvd", ".pvtu", ".pvtp")):
        from granxr.io.vtk_particles import open_vtk_trajectory

        return open_vtk_trajectory(paths, units=units, columns=columns, dt=dt, chunks=chunks)
    if kind == "hdf5" and _is_h5md(first):
        from granxr.io.h5md import open_h5md

        return open_h5md(first, units=units, columns=columns, chunks=chunks)
    if kind in ("hdf5", "netcdf"):
        ds = xr.open_dataset(first, chunks=chunks)
        if columns is not None:
            keep = [c for c in columns if c in ds.data_vars]
            ds = ds[keep + [b for b in ("box_lo", "box_hi", "box_tilt") if b in ds.data_vars]]
        if ds.attrs.get("units_system", "si") != units:
            from granxr.units import to_units

            ds = to_units(ds, units)
        return ds
    ds = open_dump_dataset(
        paths, units=units, align=align, columns=columns, dt=dt, refresh_index=refresh_index
    )
    if chunks is not None:
        if isinstance(chunks, Mapping):
            chunks = dict(chunks)
        ds = ds.chunk(chunks)
    return ds


def _is_h5md(path) -> bool:
    import h5py

    try:
        with h5py.File(path, "r") as fh:
            return "h5md" in fh
    except OSError:
        return False
