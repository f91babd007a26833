"""NetCDF export of particle Datasets (CF convention) and streaming dump conversion.

CF files follow DESIGN §2.1 as it is: dims ``frame`` (unlimited) and
``particle``, ``Conventions = "CF-1.11"``, ``featureType = "trajectory"``,
UDUNITS units, NaN for absent particles in float variables. Integer variables
are written without a ``_FillValue`` attribute: their fill value
(-2147483647) is netCDF's default fill for 32-bit integers, which CF readers
treat as missing, while xarray reads the integers back unchanged, so
``xr.open_dataset`` of the file is identical to the Dataset written.

Uncompressed float64 is the default: zlib made real trajectories only ~14%
smaller for ~57x the write time (DESIGN §4). Pass ``compression="zlib"`` to
compress. Variables are chunked one frame per chunk.

Examples
--------
>>> import granxr, tempfile, os
>>> import xarray as xr
>>> ds = granxr.testing.make_trajectory(n_particles=5, n_frames=3, seed=0, insert_over_time=True)
>>> path = os.path.join(tempfile.mkdtemp(), "t.nc")
>>> to_netcdf(ds, path)
>>> with xr.open_dataset(path) as back:
...     xr.testing.assert_identical(back.load(), ds)
"""

from __future__ import annotations

import contextlib
import os
from collections.abc import Sequence

import numpy as np
import xarray as xr

from granxr._atomic import atomic_path

__all__ = ["to_netcdf", "convert"]


def _is_text(var: xr.Variable) -> bool:
    if var.dtype.kind == "U":
        return True
    if var.dtype.kind != "O":
        return False
    values = np.asarray(var.values).ravel()
    return all(isinstance(v, str) for v in values.tolist())


def _encoding(ds: xr.Dataset, compression: str | None, complevel: int) -> dict:
    encoding = {}
    for name, var in ds.variables.items():
        enc: dict = {}
        if var.dtype.kind in "iu" and name not in ds.dims:
            # netCDF's default fill is our fill: no attribute, so xarray keeps the ints
            enc["_FillValue"] = None
        if _is_text(var):
            # CF (2.2) has no variable-length strings: a fixed-length char array with a
            # ``string<N>`` dimension and ``_Encoding``, which xarray decodes back to str
            enc["dtype"] = "S1"
        if "frame" in var.dims and var.ndim > 1:
            enc["chunksizes"] = tuple(1 if d == "frame" else max(1, ds.sizes[d]) for d in var.dims)
            if compression == "zlib":
                enc.update(zlib=True, complevel=complevel)
            elif compression is not None:
                raise ValueError(f"compression must be None or 'zlib', not {compression!r}")
        encoding[name] = enc
    return encoding


@contextlib.contextmanager
def _atomic_target(path: str | os.PathLike, overwrite: bool):
    # one implementation of "temporary file, then rename" for every writer (normal file mode)
    with atomic_path(path, overwrite=overwrite) as tmp:
        yield os.fspath(tmp)


def _clean(ds: xr.Dataset) -> xr.Dataset:
    # encodings from a file we read (source, original_shape, old chunk sizes) must not leak
    out = ds.copy(deep=False)
    for var in out.variables.values():
        var.encoding = {
            k: v
            for k, v in var.encoding.items()
            if k in ("_FillValue", "dtype", "units", "calendar")
        }
    return out


def to_netcdf(
    ds: xr.Dataset,
    path: str | os.PathLike,
    *,
    convention: str = "cf",
    compression: str | None = None,
    complevel: int = 4,
    overwrite: bool = False,
    float_type: str | None = None,
    layout: str | None = None,
    progress: bool | None = None,
) -> None:
    """Write a particles Dataset to NetCDF (atomic: a temporary file, then ``os.replace``).

    Parameters
    ----------
    ds : xarray.Dataset
        Particles Dataset (lazy or dask-backed data is computed while writing).
    path : path-like
        Output file.
    convention : {"cf", "amber"}
        ``"cf"``: NetCDF4, the granxr data model (exact round trip).
        ``"amber"``: the AMBER convention read by OVITO, VMD, MDAnalysis and
        ASE (see :func:`granxr.io.amber.write_amber`).
    compression : {None, "zlib"}
        Compress frame chunks (off by default; see the module notes).
    complevel : int
        zlib level when compressing.
    overwrite : bool
        Replace an existing file (default: refuse it).
    float_type, layout, progress : optional
        ``convention="amber"`` only: passed to :func:`granxr.io.amber.write_amber`
        (its defaults when ``None``).

    Raises
    ------
    FileExistsError
        ``path`` exists and ``overwrite`` is false.
    TypeError
        ``float_type``, ``layout`` or ``progress`` given with ``convention="cf"``.

    Examples
    --------
    >>> import granxr, tempfile, os
    >>> ds = granxr.testing.make_trajectory(n_particles=4, n_frames=2, seed=0)
    >>> path = os.path.join(tempfile.mkdtemp(), "z.nc")
    >>> to_netcdf(ds, path, compression="zlib")
    >>> os.path.getsize(path) > 0
    True
    """
    amber = {
        k: v
        for k, v in (("float_type", float_type), ("layout", layout), ("progress", progress))
        if v is not None
    }
    if convention == "amber":
        from granxr.io.amber import write_amber

        return write_amber(ds, path, overwrite=overwrite, **amber)
    if convention != "cf":
        raise ValueError(f"convention must be 'cf' or 'amber', not {convention!r}")
    if amber:
        raise TypeError(f"unexpected arguments for convention='cf': {sorted(amber)}")
    ds = _clean(ds)
    encoding = _encoding(ds, compression, complevel)
    unlimited = ["frame"] if "frame" in ds.dims else None
    with _atomic_target(path, overwrite) as tmp:
        ds.to_netcdf(
            tmp, format="NETCDF4", engine="netcdf4", encoding=encoding, unlimited_dims=unlimited
        )
    return None


def convert(
    paths,
    out: str | os.PathLike,
    *,
    units: str = "si",
    align: str = "id",
    columns: Sequence[str] | None = None,
    dt: float | None = None,
    compression: str | None = None,
    complevel: int = 4,
    overwrite: bool = False,
    progress: bool | None = None,
) -> str:
    """Convert dumps to a CF NetCDF file frame by frame (memory independent of file size).

    Each frame is parsed once (all columns) and appended to the file, so the
    peak memory is about one frame of values. The result is identical to
    ``to_netcdf(open_trajectory(paths, ...), out)``.

    Parameters
    ----------
    paths : path-like, pattern or sequence
        As for :func:`granxr.open_trajectory` (text or ``.bin`` dumps).
    out : path-like
        The NetCDF file to write (atomically).
    units, align, columns, dt
        As for :func:`granxr.open_trajectory`.
    compression, complevel, overwrite
        As for :func:`to_netcdf`.
    progress : bool, optional
        tqdm bar over frames (default: the ``progress`` option).

    Returns
    -------
    str
        ``out``.

    Examples
    --------
    >>> import granxr, tempfile, os
    >>> import xarray as xr
    >>> folder = tempfile.mkdtemp()
    >>> ds = granxr.testing.make_trajectory(6, 3, seed=1, insert_over_time=True)
    >>> dump = granxr.testing.write_dump(ds, os.path.join(folder, "t.dump"), shuffle=True)
    >>> nc = convert(dump, os.path.join(folder, "t.nc"), dt=1e-5, progress=False)
    >>> with xr.open_dataset(nc) as back:
    ...     xr.testing.assert_identical(back.load(), granxr.open_trajectory(dump, dt=1e-5).load())
    """
    import netCDF4

    from granxr.backend import open_dump_dataset
    from granxr.options import progress_enabled

    lazy = open_dump_dataset(paths, units=units, align=align, columns=columns, dt=dt)
    names = [n for n, v in lazy.data_vars.items() if v.dims == ("frame", "particle")]
    source = lazy[names[0]].variable._data.array.source if names else None
    n_frames = lazy.sizes["frame"]
    empty = _clean(lazy.isel(frame=slice(0, 0)))
    encoding = _encoding(empty, compression, complevel)
    for name, var in lazy.variables.items():  # chunk sizes from the full shape
        if "chunksizes" in encoding.get(name, {}):
            encoding[name]["chunksizes"] = tuple(
                1 if d == "frame" else max(1, lazy.sizes[d]) for d in var.dims
            )
    frames = range(n_frames)
    if progress_enabled(progress):
        from tqdm.auto import tqdm

        frames = tqdm(frames, desc=f"converting {os.path.basename(os.fspath(out))}", unit="frame")
    with _atomic_target(out, overwrite) as tmp:
        empty.to_netcdf(
            tmp, format="NETCDF4", engine="netcdf4", encoding=encoding, unlimited_dims=["frame"]
        )
        with netCDF4.Dataset(tmp, "a") as nc:
            nc.set_auto_maskandscale(False)
            for var in nc.variables.values():
                # netCDF's default chunk cache (tens of MB per variable) would hold every
                # frame written so far; two chunks are all a frame-by-frame append needs
                if var.chunking() != "contiguous":
                    chunk = int(np.prod(var.chunking())) * var.dtype.itemsize
                    var.set_var_chunk_cache(size=2 * chunk + 1024, nelems=7, preemption=1.0)
            frame_vars = [n for n, v in lazy.variables.items() if "frame" in v.dims]
            in_memory = [n for n in frame_vars if n not in names]
            for k in frames:
                values = source._parse(k, names) if names else {}
                for name in names:
                    nc.variables[name][k, :] = values[name]
                for name in in_memory:
                    nc.variables[name][k, ...] = np.asarray(lazy[name].values[k])
    return os.fspath(out)
