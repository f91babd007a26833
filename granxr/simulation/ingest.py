"""Ingest a LIGGGHTS run (particles, meshes, contacts, thermo log) into one NetCDF file.

The run's files are opened with the io layer (:func:`granxr.open_trajectory`,
:func:`granxr.open_mesh`, :func:`granxr.open_contacts`, :func:`granxr.read_log`;
this module parses nothing itself) and written to groups ``/particles``,
``/meshes/<name>``, ``/contacts`` and ``/log``, streamed frame by frame (contacts in
blocks of rows), so memory does not grow with the length of the run. The file is
written under a temporary name in the same folder and renamed when complete.
Read it back with ``xr.open_datatree(path)``.

Examples
--------
>>> import tempfile, pathlib, xarray as xr
>>> import granxr
>>> from granxr.simulation.ingest import ingest
>>> tmp = pathlib.Path(tempfile.mkdtemp())
>>> parts = granxr.testing.make_trajectory(n_particles=20, n_frames=4, seed=0)
>>> out = ingest({"particles": parts}, tmp / "run.nc", progress=False)
>>> tree = xr.open_datatree(out)
>>> tree["particles"].sizes["frame"]
4
"""

from __future__ import annotations

import json
import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from granxr._atomic import atomic_path
from granxr.errors import ExportError
from granxr.options import progress_enabled

__all__ = ["ingest", "run_sources"]

_CONTACT_BLOCK = 65536  # contact rows written per step of the stream
_BLOCK_BYTES = 32 * 2**20  # memory bound of one streamed block of frames


def run_sources(run_dir: str | os.PathLike) -> dict[str, Any]:
    """The files of a run directory, by part, for :func:`ingest` or ``open_system``.

    A run made by :func:`granxr.simulation.run` (with ``scene.toml``) lists exactly the
    scene's outputs; any other directory uses what is in ``post/``.

    Examples
    --------
    >>> import tempfile
    >>> run_sources(tempfile.mkdtemp())
    {}
    """
    from granxr.simulation.runner import DECK, LOG, find_outputs

    run_dir = Path(run_dir)
    if not run_dir.is_dir():
        raise ExportError(f"run directory {str(run_dir)!r} does not exist")
    scene = None
    if (run_dir / "scene.toml").exists():
        from granxr.simulation.scene import load_scene

        scene = load_scene(run_dir / "scene.toml")
    outputs = find_outputs(run_dir, scene)
    sources: dict[str, Any] = {}
    particles = outputs["particles"]
    text = [p for p in particles if p.suffix == ".dump"]
    if text or particles:
        sources["particles"] = text or particles
    if outputs["mesh"]:
        sources["meshes"] = {"walls": outputs["mesh"]}
    if outputs["contacts"]:
        sources["contacts"] = outputs["contacts"]
    if (run_dir / LOG).exists():
        sources["log"] = run_dir / LOG
    if (run_dir / DECK).exists():
        sources["deck"] = run_dir / DECK
    if scene is not None:
        sources["scene"] = (run_dir / "scene.toml").read_text()
    return sources


def _open_parts(
    sources: Mapping[str, Any], progress: bool | None = False
) -> list[tuple[str, Any, str | None]]:
    """(group path, Dataset, streaming dimension) for every part that is present."""
    import xarray as xr

    import granxr

    def as_list(value):
        if isinstance(value, (str, os.PathLike)):
            return [str(value)]
        return [str(v) for v in value]

    parts: list[tuple[str, Any, str | None]] = []
    dt = None
    log = sources.get("log")
    if log is not None:
        log_ds = log if isinstance(log, xr.Dataset) else granxr.read_log(log)
        steps = np.unique(log_ds["timestep"].values) if "timestep" in log_ds else []
        dt = float(steps[0]) if len(steps) == 1 else None
    particles = sources.get("particles")
    if particles is not None:
        if not isinstance(particles, xr.Dataset):
            particles = granxr.open_trajectory(as_list(particles), dt=dt)
        parts.append(("particles", _unique_frames(particles), "frame"))
    for name, mesh in dict(sources.get("meshes") or {}).items():
        if not isinstance(mesh, xr.Dataset):
            mesh = granxr.open_mesh(as_list(mesh), progress=progress)
        parts.append((f"meshes/{name}", _unique_frames(mesh), "frame"))
    contacts = sources.get("contacts")
    if contacts is not None:
        if not isinstance(contacts, xr.Dataset):
            deck = sources.get("deck")
            contacts = granxr.open_contacts(
                as_list(contacts), deck=None if deck is None else str(deck), progress=progress
            )
        parts.append(("contacts", _unique_contact_frames(contacts), "contact"))
    if log is not None:
        parts.append(("log", log_ds, None))
    return parts


def _first_of_each(steps: np.ndarray) -> np.ndarray | None:
    """Indices of the first occurrence of every step, or None if all are unique."""
    _, first = np.unique(steps, return_index=True)
    return None if len(first) == len(steps) else np.sort(first)


def _unique_frames(ds):
    """Drop repeated timesteps (each stage's output starts with the step the previous
    stage's output ended with), keeping the first."""
    if "timestep" not in ds.coords or "frame" not in ds.dims:
        return ds
    keep = _first_of_each(np.asarray(ds["timestep"].values))
    if keep is None:
        return ds
    ds = ds.isel(frame=keep)
    return ds.assign_coords(frame=np.arange(len(keep))) if "frame" in ds.coords else ds


def _unique_contact_frames(ds):
    """The same for contacts: rows of a repeated step's second frame are dropped."""
    if "step" not in ds.dims or "frame" not in ds.coords:
        return ds
    keep = _first_of_each(np.asarray(ds["step"].values))
    if keep is None:
        return ds
    frames = np.asarray(ds["frame"].values)
    rows = np.flatnonzero(np.isin(frames, keep))
    ds = ds.isel(step=keep, contact=rows)
    renumber = np.full(int(frames.max(initial=0)) + 1, -1, dtype=np.int64)
    renumber[keep] = np.arange(len(keep))
    return ds.assign_coords(frame=("contact", renumber[np.asarray(ds["frame"].values)]))


def ingest(
    run_dir_or_paths: str | os.PathLike | Mapping[str, Any],
    out_nc: str | os.PathLike,
    *,
    overwrite: bool = False,
    compress: bool = False,
    progress: bool | None = None,
) -> Path:
    """Write a run's particles, meshes, contacts and log into one NetCDF file with groups.

    Parameters
    ----------
    run_dir_or_paths : path or mapping
        A run directory (from :func:`granxr.simulation.run` or any folder with a ``post/``
        and ``log.liggghts``), or a mapping with any of ``particles`` (paths or a
        Dataset), ``meshes`` (``{name: paths or Dataset}``), ``contacts``, ``log``,
        ``deck``.
    out_nc : path
        The NetCDF file to write.
    overwrite : bool
        Replace an existing file (otherwise an existing file is an error).
    compress : bool
        zlib compression (level 1) of the variables; off by default because on DEM
        float data it costs far more time than it saves space.
    progress : bool, optional
        Progress bar over frames (default: the global option).

    Returns
    -------
    Path
        ``out_nc``.

    Raises
    ------
    ExportError
        If the output exists (without ``overwrite``), or there is nothing to ingest.

    Examples
    --------
    >>> import tempfile, pathlib
    >>> import granxr
    >>> tmp = pathlib.Path(tempfile.mkdtemp())
    >>> parts = granxr.testing.make_trajectory(n_particles=5, n_frames=2, seed=1)
    >>> ingest({"particles": parts}, tmp / "a.nc", progress=False).name
    'a.nc'
    """
    import netCDF4
    from tqdm.auto import tqdm

    out = Path(out_nc).absolute()
    if out.exists() and not overwrite:
        raise ExportError(f"{out} exists; pass overwrite=True to replace it")
    if isinstance(run_dir_or_paths, Mapping):
        sources = dict(run_dir_or_paths)
        source_label = "mapping"
    else:
        sources = run_sources(run_dir_or_paths)
        source_label = str(Path(run_dir_or_paths).absolute())
    parts = _open_parts(sources, progress)
    if not parts:
        raise ExportError(f"nothing to ingest in {source_label}")
    total = sum(ds.sizes.get(dim, 0) if dim == "frame" else 1 for _, ds, dim in parts if dim)

    try:
        with atomic_path(out, overwrite=overwrite) as tmp, netCDF4.Dataset(
            tmp, "w", format="NETCDF4"
        ) as root:
            root.setncatts(
                {
                    "Conventions": "CF-1.11",
                    "title": "LIGGGHTS run ingested by granxr",
                    "source": source_label,
                    "groups": json.dumps([g for g, _, _ in parts]),
                }
            )
            if sources.get("scene"):
                root.setncattr("scene_toml", str(sources["scene"]))
            with tqdm(total=total, unit="frame", desc="ingest",
                      disable=not progress_enabled(progress)) as bar:  # fmt: skip
                for group, ds, dim in parts:
                    _write_group(root.createGroup(group), ds, dim, compress, bar)
    except FileExistsError as err:  # created by someone else while we wrote
        raise ExportError(f"{out} exists; pass overwrite=True to replace it") from err
    return out


def _nc_attr(value: Any) -> Any:
    if isinstance(value, (bool, np.bool_)):
        return int(value)
    if isinstance(value, (str, int, float, np.integer, np.floating)):
        return value
    if isinstance(value, np.ndarray) and value.dtype.kind in "iuf":
        return value
    if isinstance(value, (list, tuple)) and all(isinstance(v, (int, float)) for v in value):
        return np.asarray(value)
    return str(value)


def _storage(var) -> tuple[Any, dict[str, Any], Any]:
    """netCDF dtype, extra attributes and fill value of an xarray variable."""
    kind = var.dtype.kind
    fill = var.encoding.get("_FillValue", var.attrs.get("_FillValue"))
    if kind == "b":
        return np.int8, {"dtype": "bool"}, None
    if kind in "US" or kind == "O":
        return str, {}, None
    if kind == "f":
        return var.dtype, {}, np.nan if fill is None else fill
    if kind in "iu":
        return var.dtype, {}, fill
    raise ExportError(f"cannot write variable {var.name!r} of dtype {var.dtype} to NetCDF")


def _write_group(group, ds, stream_dim: str | None, compress: bool, bar) -> None:
    """Create the dims and variables of ``ds`` in ``group``, then fill them, streaming
    along ``stream_dim`` one frame (or one block of contact rows) at a time."""
    for dim, size in ds.sizes.items():
        group.createDimension(dim, size)
    group.setncatts({k: _nc_attr(v) for k, v in ds.attrs.items()})
    # CF: non-index coordinates are named in each variable's `coordinates` attribute
    # (and, if no variable takes them, the group's), so they come back as coordinates
    extra_coords = [c for c in ds.coords if c not in ds.dims]
    attached: dict[str, list[str]] = {}
    for name, var in ds.data_vars.items():
        attached[name] = [c for c in extra_coords if set(ds[c].dims) <= set(var.dims)]
    orphans = [c for c in extra_coords if not any(c in v for v in attached.values())]
    if orphans:
        group.setncattr("coordinates", " ".join(orphans))
    names = list(ds.variables)
    nc_vars = {}
    for name in names:
        var = ds.variables[name]
        if stream_dim in var.dims and var.dims[0] != stream_dim:
            var = var.transpose(stream_dim, ...)
        dtype, extra, fill = _storage(var)
        chunks = None
        if var.dims and stream_dim in var.dims and dtype is not str:
            block = 1 if stream_dim == "frame" else min(_CONTACT_BLOCK, ds.sizes[stream_dim])
            chunks = [max(1, block)] + [max(1, ds.sizes[d]) for d in var.dims[1:]]
        nc = group.createVariable(
            name, dtype, var.dims, fill_value=fill, zlib=compress and dtype is not str,
            complevel=1, chunksizes=chunks if chunks and all(chunks) else None,
        )  # fmt: skip
        attrs = {k: _nc_attr(v) for k, v in var.attrs.items() if k != "_FillValue"}
        attrs.update(extra)
        if attached.get(name):
            attrs["coordinates"] = " ".join(attached[name])
        if attrs:
            nc.setncatts(attrs)
        nc_vars[name] = (nc, var)

    def put(nc, values, key=slice(None)):
        if nc.dtype is str:
            values = np.asarray(values, dtype=object).astype(str).astype(object)
        elif values.dtype.kind == "b":
            values = values.astype(np.int8)
        if values.ndim == 0:
            nc.assignValue(values)
        else:
            nc[key] = values

    # everything not along the stream dimension is small: write it at once
    for nc, var in nc_vars.values():
        if stream_dim not in var.dims:
            put(nc, np.asarray(var.values))
    if stream_dim is None:
        return
    streamed = [(nc, var) for nc, var in nc_vars.values() if stream_dim in var.dims]
    n = ds.sizes[stream_dim]
    if stream_dim == "frame":
        # several frames per write (HDF5 calls are costly), at most ~32 MB in memory
        frame_bytes = sum(var.dtype.itemsize * var.size // max(n, 1) for _, var in streamed)
        block = int(max(1, min(16, _BLOCK_BYTES // max(frame_bytes, 1))))
    else:
        block = _CONTACT_BLOCK
    for start in range(0, n, block):
        stop = min(start + block, n)
        for nc, var in streamed:
            part = var.isel({stream_dim: slice(start, stop)})
            put(nc, np.asarray(part.values), slice(start, stop))
        if stream_dim == "frame":
            bar.update(stop - start)
    if stream_dim != "frame":
        bar.update(1)
