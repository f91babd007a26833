"""NetCDF export: the one NetCDF writer of granxr, the CF convention, dump conversion.

:func:`write_netcdf` writes a Dataset, or a DataTree as NetCDF-4 groups. Every
granxr NetCDF output goes through it: :func:`to_netcdf` (``ds.gran.to_netcdf``),
:func:`convert` (``granxr convert``), :func:`granxr.io.system.to_netcdf`
(``tree.gran.to_netcdf``) and :func:`granxr.simulation.ingest`. So they share
one set of rules:

- **Streaming.** Variables along ``frame`` (or, for contacts, ``contact``) are
  written in blocks of frames of about 32 MB, one block in memory at a time; a
  lazy Dataset larger than memory is written without loading it whole.
  Dask-backed variables are written chunk by chunk. Everything is computed on
  dask's synchronous scheduler, so nothing is still running after an error.
- **Atomic.** The file is written under a hidden temporary name beside the
  target (:mod:`granxr._atomic`) and renamed when complete.
- **An existing target** is refused with :class:`FileExistsError` naming it
  unless ``overwrite=True``, which replaces it atomically.
- **Dtypes are kept.** Integer variables (``type``, ``mol``, ``ix`` ...) are
  written without a ``_FillValue`` attribute: their fill value (-2147483647) is
  netCDF's default fill for 32-bit integers, which CF readers treat as
  missing, while xarray reads the integers back unchanged. Text (labels, a
  dump's ``element`` column) is written as fixed-length char arrays (CF 2.2),
  as wide as the longest value: so text variables are read whole once before
  writing (not streamed), then written with the rest. ``xr.open_dataset`` /
  ``xr.open_datatree`` of the file is identical to what was written.

CF files follow DESIGN §2.1 as it is: dims ``frame`` (unlimited) and
``particle``, ``Conventions = "CF-1.11"``, ``featureType = "trajectory"``,
UDUNITS units, NaN for absent particles in float variables.

Uncompressed float64 is the default: zlib made real trajectories only ~14%
smaller for ~57x the write time (DESIGN §4). Pass ``compression="zlib"`` to
compress. Variables along ``frame`` are chunked one frame per chunk.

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

import functools
import operator
import os
import uuid
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np
import xarray as xr

from granxr._atomic import atomic_path, refuse_existing

__all__ = ["to_netcdf", "convert", "write_netcdf"]

#: dimensions streamed in blocks, in order of preference (frames, contact rows)
STREAM_DIMS = ("frame", "contact")
#: about this many bytes of one group's streamed variables are in memory at a time
BLOCK_BYTES = 32 << 20


def _text_width(var: xr.Variable) -> int | None:
    """Bytes of the longest UTF-8 value of a text variable (at least 1); None if not text.

    This is the length of the ``string<N>`` dimension of the CF char array xarray writes.
    """
    if var.dtype.kind not in "UO":
        return None
    values = np.asarray(var.values).ravel().tolist()
    if var.dtype.kind == "O" and not all(isinstance(v, str) for v in values):
        return None
    return max((len(v.encode("utf-8")) for v in values), default=0) or 1


def _with_text_loaded(ds: xr.Dataset) -> xr.Dataset:
    """``ds`` with its text variables in memory, read once (their width is needed first)."""
    names = [n for n, v in ds.variables.items() if v.dtype.kind in "UO" and n not in ds.dims]
    if not names:
        return ds
    out = ds.copy(deep=False)  # new Variable objects: loading them leaves ``ds`` lazy
    for name in names:
        out.variables[name].load()
    return out


def _encoding(ds: xr.Dataset, compression: str | None, complevel: int) -> dict:
    if compression not in (None, "zlib"):
        raise ValueError(f"compression must be None or 'zlib', not {compression!r}")
    encoding = {}
    for name, var in ds.variables.items():
        enc: dict = {}
        if var.dtype.kind in "iu" and name not in ds.dims:
            # netCDF's default fill is our fill: no attribute, so xarray keeps the ints
            enc["_FillValue"] = None
        width = _text_width(var)
        if width is not None:
            # CF (2.2) has no variable-length strings: a fixed-length char array with a
            # ``string<N>`` dimension and ``_Encoding``, which xarray decodes back to str
            enc["dtype"] = "S1"
        if "frame" in var.dims and var.ndim > 1:
            sizes = [1 if d == "frame" else max(1, ds.sizes[d]) for d in var.dims]
            # a char array's chunks span its string<N> dimension too
            enc["chunksizes"] = tuple(sizes + ([width] if width is not None else []))
            if compression == "zlib":
                enc.update(zlib=True, complevel=complevel)
        encoding[name] = enc
    return encoding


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


def _load_block(sub: xr.Dataset, dim: str, start: int, stop: int, bar) -> dict:
    """The values of every variable of ``sub`` in one block (all parsed together)."""
    block = sub.isel({dim: slice(start, stop)}).compute()
    if bar is not None:
        bar.update(stop - start)
    return {name: np.asarray(var.values) for name, var in block.variables.items()}


def _streamed(ds: xr.Dataset, block_bytes: int, bar) -> xr.Dataset:
    """``ds`` with its lazy or in-memory variables along the stream dimension as dask
    arrays whose chunks are blocks of frames: one task loads all variables of a block
    (so a dump frame is parsed once, not once per column), one task per variable and
    block writes it. Dask-backed and text variables are left as they are."""
    from dask.array import Array
    from dask.highlevelgraph import HighLevelGraph

    from granxr.io.export._common import frame_bounds

    dim = next((d for d in STREAM_DIMS if d in ds.dims), None)
    if dim is None or ds.sizes[dim] == 0:
        return ds
    names = [
        str(name)
        for name, var in ds.variables.items()
        if dim in var.dims and name not in ds.dims and var.chunks is None
        and var.dtype.kind in "biuf"
    ]  # fmt: skip
    if not names:
        return ds
    sub = xr.Dataset({name: ds.variables[name] for name in names})
    bounds = frame_bounds(sub, names, block_bytes, dim=dim)
    token = uuid.uuid4().hex
    blocks = f"granxr-block-{token}"
    layer = {
        (blocks, k): (functools.partial(_load_block, sub, dim, a, b, bar),)
        for k, (a, b) in enumerate(bounds)
    }
    out = ds.copy(deep=False)
    for i, name in enumerate(names):
        var = ds.variables[name]
        axis = var.dims.index(dim)
        key = f"granxr-var{i}-{token}"
        graph = {
            (key, *(k if j == axis else 0 for j in range(var.ndim))): (
                operator.getitem, (blocks, k), name,
            )
            for k in range(len(bounds))
        }  # fmt: skip
        hlg = HighLevelGraph({blocks: layer, key: graph}, {blocks: set(), key: {blocks}})
        chunks = tuple(
            tuple(b - a for a, b in bounds) if j == axis else (size,)
            for j, size in enumerate(var.shape)
        )
        data = Array(hlg, key, chunks, meta=np.empty((0,) * var.ndim, dtype=var.dtype))
        new = var.copy(deep=False, data=data)
        if name in ds.coords:
            out = out.assign_coords({name: new})
        else:
            out[name] = new
    return out


def _stream_size(ds: xr.Dataset) -> int:
    dim = next((d for d in STREAM_DIMS if d in ds.dims), None)
    return 0 if dim is None else int(ds.sizes[dim])


def write_netcdf(
    obj: xr.Dataset | xr.DataTree,
    path: str | os.PathLike,
    *,
    overwrite: bool = False,
    compression: str | None = None,
    complevel: int = 4,
    encoding: Mapping | None = None,
    progress: bool | None = None,
    desc: str | None = None,
    block_bytes: int = BLOCK_BYTES,
) -> Path:
    """Write a Dataset, or a DataTree as NetCDF-4 groups: streamed, atomic, dtypes kept.

    The one NetCDF writer of granxr (see the module notes for its rules).

    Parameters
    ----------
    obj : xarray.Dataset or xarray.DataTree
        What to write; lazy and dask-backed data is computed block by block.
    path : path-like
        The ``.nc`` file.
    overwrite : bool
        Replace an existing ``path`` (atomically). Default: refuse it.
    compression : {None, "zlib"}
        Compress the variables along ``frame`` (off by default).
    complevel : int
        zlib level when compressing.
    encoding : mapping, optional
        Extra per-variable encoding, merged over granxr's (``{"x": {"dtype":
        "f4"}}``; for a DataTree keyed by group path, ``{"/particles": {...}}``).
    progress : bool, optional
        tqdm bar over the frames written (default: the ``progress`` option).
    desc : str, optional
        Label of the bar (default ``"writing <file name>"``).
    block_bytes : int
        About this many bytes of a group's streamed variables per block.

    Returns
    -------
    pathlib.Path
        ``path``.

    Raises
    ------
    FileExistsError
        If ``path`` exists and ``overwrite`` is false (nothing is written).
    ValueError
        For an unknown ``compression`` or an invalid ``encoding``.

    Examples
    --------
    >>> import granxr, tempfile, os
    >>> import xarray as xr
    >>> ds = granxr.testing.make_trajectory(n_particles=4, n_frames=3, seed=0)
    >>> path = os.path.join(tempfile.mkdtemp(), "w.nc")
    >>> _ = write_netcdf(ds, path, progress=False, block_bytes=1)  # one frame per block
    >>> with xr.open_dataset(path) as back:
    ...     xr.testing.assert_identical(back.load(), ds)
    >>> write_netcdf(ds, path)
    Traceback (most recent call last):
    ...
    FileExistsError: ... exists; pass overwrite=True to replace it
    """
    from granxr.options import progress_enabled

    if not isinstance(obj, (xr.Dataset, xr.DataTree)):
        raise TypeError(f"write_netcdf writes a Dataset or DataTree, not {type(obj).__name__}")
    target = Path(path)
    if compression not in (None, "zlib"):
        raise ValueError(f"compression must be None or 'zlib', not {compression!r}")
    refuse_existing(target, overwrite)  # before any work; atomic_path checks again
    if isinstance(obj, xr.Dataset):
        parts = {"/": _with_text_loaded(_clean(obj))}
    else:
        parts = {
            node.path: _with_text_loaded(_clean(node.to_dataset(inherit=False)))
            for node in obj.subtree
        }
        unknown = set(encoding or {}) - set(parts)
        if unknown:
            raise ValueError(f"encoding for groups that are not in the tree: {sorted(unknown)}")
    bar = None
    if progress_enabled(progress):
        from granxr.options import progress_bar as tqdm

        total = sum(_stream_size(ds) for ds in parts.values())
        bar = tqdm(total=total, desc=desc or f"writing {target.name}", unit="frame")
    try:
        encodings, unlimited = {}, {}
        for group, ds in parts.items():
            enc = _encoding(ds, compression, complevel)
            user = encoding if isinstance(obj, xr.Dataset) else (encoding or {}).get(group)
            for name, extra in (user or {}).items():
                enc.setdefault(name, {}).update(extra)
            encodings[group] = enc
            unlimited[group] = ["frame"] if "frame" in ds.dims else None
            parts[group] = _streamed(ds, block_bytes, bar)
        with atomic_path(target, overwrite=overwrite) as tmp:
            if isinstance(obj, xr.Dataset):
                ds = parts["/"]
                delayed = ds.to_netcdf(
                    tmp, format="NETCDF4", engine="netcdf4", encoding=encodings["/"],
                    unlimited_dims=unlimited["/"], compute=False,
                )  # fmt: skip
            else:
                tree = xr.DataTree.from_dict(parts)
                delayed = tree.to_netcdf(
                    tmp, format="NETCDF4", engine="netcdf4", compute=False,
                    encoding={g: e for g, e in encodings.items() if e},
                    unlimited_dims={g: u for g, u in unlimited.items() if u},
                )  # fmt: skip
            if delayed is not None:
                # one block at a time, and no task still writing after an error
                delayed.compute(scheduler="synchronous")
    finally:
        if bar is not None:
            bar.close()
    return target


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
    """Write a particles Dataset to NetCDF (streamed and atomic, see the module notes).

    Parameters
    ----------
    ds : xarray.Dataset
        Particles Dataset (lazy or dask-backed data is computed block by block).
    path : path-like
        Output file.
    convention : {"cf", "amber"}
        ``"cf"``: NetCDF4, the granxr data model (exact round trip), written by
        :func:`write_netcdf`.
        ``"amber"``: the AMBER convention read by OVITO, VMD, MDAnalysis and
        ASE (see :func:`granxr.io.export.amber.write_amber`).
    compression : {None, "zlib"}
        Compress frame chunks (off by default; see the module notes).
    complevel : int
        zlib level when compressing.
    overwrite : bool
        Replace an existing file (default: refuse it).
    float_type, layout : optional
        ``convention="amber"`` only: passed to :func:`granxr.io.export.amber.write_amber`
        (its defaults when ``None``).
    progress : bool, optional
        Progress bar over frames (default: the ``progress`` option).

    Raises
    ------
    FileExistsError
        ``path`` exists and ``overwrite`` is false.
    TypeError
        ``float_type`` or ``layout`` given with ``convention="cf"``, or
        ``compression`` with ``convention="amber"``.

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
        from granxr.io.export.amber import write_amber

        if compression is not None:
            raise TypeError("compression is for convention='cf' (AMBER files are NetCDF-3)")
        return write_amber(ds, path, overwrite=overwrite, **amber)
    if convention != "cf":
        raise ValueError(f"convention must be 'cf' or 'amber', not {convention!r}")
    amber.pop("progress", None)
    if amber:
        raise TypeError(f"unexpected arguments for convention='cf': {sorted(amber)}")
    write_netcdf(
        ds, path, overwrite=overwrite, compression=compression, complevel=complevel,
        progress=progress,
    )  # fmt: skip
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
    """Convert dumps to a CF NetCDF file, streamed (memory independent of file size).

    The dumps are opened lazily (:func:`granxr.open_trajectory`) and written by
    :func:`write_netcdf` in blocks of frames, each frame parsed once for all
    columns. The result is identical to ``to_netcdf(open_trajectory(paths, ...),
    out)``. Parsed frames also pass through the reader's frame cache, whose size
    is bounded by the ``cache_bytes`` option.

    Parameters
    ----------
    paths : path-like, pattern or sequence
        As for :func:`granxr.open_trajectory`.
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

    Raises
    ------
    FileExistsError
        ``out`` exists and ``overwrite`` is false (checked before reading).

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
    from granxr.io.trajectory import open_trajectory

    target = Path(out)
    refuse_existing(target, overwrite)
    lazy = open_trajectory(paths, units=units, align=align, columns=columns, dt=dt)
    write_netcdf(
        lazy, out, overwrite=overwrite, compression=compression, complevel=complevel,
        progress=progress, desc=f"converting {target.name}",
    )  # fmt: skip
    return os.fspath(out)
