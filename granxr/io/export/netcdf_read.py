"""CF NetCDF import: :func:`open_netcdf` reads the particles files that
:func:`granxr.io.export.netcdf.to_netcdf` writes, exactly.

``granxr.open_trajectory("t.nc")`` reads through here. The file is opened lazily by
xarray (CF decoding: NaN fills, char-array labels); each ``(frame, particle)``
variable is handed as a lazy array to :func:`granxr.io.particles.particle_dataset`
with the file's own coordinates, times, box and attributes, so the Dataset is the
one that was written, in the units asked for.
"""

from __future__ import annotations

import os

import numpy as np
import xarray as xr
from xarray.backends import BackendArray
from xarray.core import indexing

from granxr.errors import FormatError

__all__ = ["open_netcdf"]

#: what the builder makes from a file's coordinates and box: name -> dims
_MADE = {
    "particle": ("particle",),
    "frame": ("frame",),
    "timestep": ("frame",),
    "natoms": ("frame",),
    "time": ("frame",),
    "spatial": ("spatial",),
    "tilt": ("tilt",),
    "box_lo": ("frame", "spatial"),
    "box_hi": ("frame", "spatial"),
    "box_tilt": ("frame", "tilt"),
}


class _StoredArray(BackendArray):
    """One variable of the opened file as a lazy array: only the rows asked for are read.

    Holds xarray's lazily loaded variable (which pickles by reopening the file).
    """

    def __init__(self, variable: xr.Variable):
        self.variable = variable
        self.shape = tuple(variable.shape)
        self.dtype = np.dtype(variable.dtype)

    def __getitem__(self, key: indexing.ExplicitIndexer) -> np.ndarray:
        return indexing.explicit_indexing_adapter(
            key, self.shape, indexing.IndexingSupport.OUTER, self._raw
        )

    def _raw(self, key: tuple) -> np.ndarray:
        return np.asarray(self.variable[key].values)


def open_netcdf(
    path: str | os.PathLike,
    *,
    units: str = "si",
    align: str | None = None,
    columns: list[str] | None = None,
    chunks: dict | int | str | None = None,
    dt: float | None = None,
) -> xr.Dataset:
    """Open a CF NetCDF particles file (as granxr writes it) as a lazy Dataset.

    Files written by :func:`granxr.io.export.netcdf.to_netcdf` come back exactly
    (variables, values, dtypes, attributes, order) when read in their own unit
    system; in another one, values are scaled when read.

    Parameters
    ----------
    path : str or path-like
        The ``.nc`` file (dims ``frame`` and ``particle``, a ``timestep`` coordinate).
    units : {"si", "micro", "cgs", "nano"}
        Unit system of the result.
    align : {"id", "row"}, optional
        Checked against the file's alignment (granxr does not re-align saved files).
    columns : list of str, optional
        Per-particle variables to keep (all by default).
    chunks : dict, int or "auto", optional
        Dask chunks, e.g. ``{"frame": 10}``.
    dt : float, optional
        Timestep size in seconds: ``time`` is recomputed as ``timestep * dt``.

    Returns
    -------
    xarray.Dataset

    Raises
    ------
    FormatError
        Not a NetCDF file, or not a particles file (the message names the file).
    KeyError
        A column in ``columns`` is not in the file.
    ValueError
        ``align`` is not the file's alignment, or ``units`` is unknown.

    Examples
    --------
    >>> import tempfile, os
    >>> import xarray as xr
    >>> from granxr.testing import make_trajectory
    >>> ds = make_trajectory(n_particles=4, n_frames=2, seed=0, insert_over_time=True)
    >>> path = os.path.join(tempfile.mkdtemp(), "t.nc")
    >>> ds.gran.to_netcdf(path)
    >>> xr.testing.assert_identical(open_netcdf(path).load(), ds)
    >>> open_netcdf(path, units="micro", columns=["x"]).x.attrs["units"]
    'um'
    """
    from granxr.io.particles import check_options

    check_options(units, align or "id")
    where = os.fspath(path)
    try:
        stored = xr.open_dataset(where)  # lazily: values are read on access
    except (OSError, ValueError) as err:
        raise FormatError(f"not a NetCDF file xarray can read ({err})", path=where) from None
    try:
        return _build(stored, where, units, align, columns, chunks, dt)
    except Exception:
        stored.close()  # nothing of it is handed out
        raise


def _build(stored: xr.Dataset, where: str, units, align, columns, chunks, dt) -> xr.Dataset:
    from granxr.io.particles import particle_dataset, saved_alignment
    from granxr.io.particles import select_columns as select

    if not {"frame", "particle"} <= set(stored.dims) or not _has(stored, "timestep"):
        raise FormatError(
            "not a particles file: granxr reads NetCDF with dims 'frame' and 'particle' "
            "and a 'timestep' coordinate",
            path=where,
        )
    per_particle = [str(n) for n, v in stored.data_vars.items() if v.dims == ("frame", "particle")]
    written = saved_alignment(where, "id" in per_particle, align)
    names = select(per_particle, columns, align=written, where=where)
    made = set(per_particle) | {n for n in _MADE if _has(stored, n)}
    if not {"box_lo", "box_hi"} <= made:  # half a box is not a box: kept as stored
        made -= {"box_lo", "box_hi", "box_tilt"}
    others = [
        n
        for n in stored.variables
        if n not in made and not (columns is not None and "particle" in stored[n].dims)
    ]
    fills = {  # integers are written without _FillValue: the default (INT_FILL) is theirs
        n: stored[n].encoding["_FillValue"]
        for n in names
        if stored[n].dtype.kind in "iu" and stored[n].encoding.get("_FillValue") is not None
    }

    def values(name):
        return stored[name].values if name in made else None

    return particle_dataset(
        {n: _StoredArray(stored[n].variable) for n in names},
        particle=_or(values("particle"), np.arange(stored.sizes["particle"])),
        align=written,
        timesteps=values("timestep"),
        natoms=values("natoms"),
        box_lo=values("box_lo"),
        box_hi=values("box_hi"),
        box_tilt=values("box_tilt"),
        units=units,
        dt=dt,
        files=[where],
        format="netcdf",
        time=values("time"),
        frame=values("frame"),
        var_attrs={str(n): dict(stored[n].attrs) for n in made},
        fills=fills,
        global_attrs=dict(stored.attrs),
        order=names + [str(n) for n in stored.variables if n not in names],  # columns= order
        others=xr.Dataset(
            {n: stored[n].variable for n in others if n in stored.data_vars},
            coords={n: stored[n].variable for n in others if n in stored.coords},
        ),
        chunks=chunks,
        log=False,
    )


def _has(ds: xr.Dataset, name: str) -> bool:
    """``name`` is in the file with the dims the builder gives it."""
    return name in ds.variables and ds[name].dims == _MADE.get(name, ds[name].dims)


def _or(value, default):
    return default if value is None else value
