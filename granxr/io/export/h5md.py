"""H5MD 1.1 export (h5py); the reader :func:`open_h5md` is in :mod:`granxr.io.export.h5md_read`.

Layout written by :func:`to_h5md` (one particles group, ``all`` by default)::

    /h5md                      version = [1, 1]; author, creator; modules/units
    /particles/all/box         dimension = 3, boundary = periodic|none per axis
        edges/{step,time,value}    (T, 3), or (T, 3, 3) rows a, b, c when triclinic
        offset/{step,time,value}   (T, 3) lower box corner
    /particles/all/position/{step,time,value}   (T, N, 3), NaN where absent
    /particles/all/velocity, force, image, species (= type), mass, charge (= q),
        id (T, N, fill -1 where absent), and every other column by its name
    /observables/natoms/{step,time,value}
    /parameters/granxr         what a granxr round trip needs to be exact

Column ``j`` of every ``value`` holds particle ``j`` of the Dataset (the
``particle`` coordinate); a particle absent from a frame has the dataset's
fill value there (NaN for floats, -2147483647 for integers, -1 in ``id``),
which is H5MD's way to vary the particle count. Units are H5MD ``unit``
attributes (UDUNITS spelling, e.g. ``"m s-1"``).

MDAnalysis' H5MD reader accepts lengths only in Å, nm, pm or fm, so it cannot
read SI files; ``to_h5md(..., units="nm-ps")`` writes nm, ps, nm/ps and
kJ/mol/nm, which it reads.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
import xarray as xr

from granxr._atomic import atomic_path
from granxr.errors import ExportError
from granxr.io.export import _common as ex
from granxr.io.export.h5md_read import META, open_h5md

__all__ = ["to_h5md", "open_h5md"]  # open_h5md is defined in granxr.io.export.h5md_read

# vector prefix / scalar name -> H5MD element name
_ELEMENTS = {"": "position", "v": "velocity", "f": "force", "i": "image"}
_ELEMENTS_SCALAR = {"type": "species", "q": "charge", "mass": "mass"}
_UNIT_SYSTEMS = {"nm-ps": ("nm", "ps", "kJ mol-1 nm-1"), "angstrom-ps": ("angstrom", "ps", None)}
_ID_FILL = -1


def _json_safe(value):
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, (list, tuple)):
        return [_json_safe(v) for v in value]
    return value


def _target_units(units: str | None, system: str | None) -> tuple[str | None, float]:
    if units is None or system is None:
        return units, 1.0
    length, time, force = _UNIT_SYSTEMS[system]
    if force is not None:
        try:
            return force, ex.unit_factor(units, force)
        except ValueError:
            pass
    target = ex.length_time_units(units, length, time)
    if target is None:
        return units, 1.0
    return target, ex.unit_factor(units, target)


def to_h5md(
    ds: xr.Dataset,
    path: str | os.PathLike,
    *,
    overwrite: bool = False,
    units: str | None = None,
    group: str = "all",
    author: str = "unknown",
    compression: str | None = None,
    progress: bool | None = None,
) -> Path:
    """Write a particles Dataset as an H5MD 1.1 file.

    Every ``(frame, particle)`` column becomes a time-dependent H5MD element
    (3-vectors grouped: ``x y z`` -> ``position``, ``vx vy vz`` -> ``velocity``,
    ``fx fy fz`` -> ``force``, ``ix iy iz`` -> ``image``, ``type`` -> ``species``,
    ``omegax ...`` -> ``omega``); absent particles hold the dataset fill value and
    ``id`` is -1 there. The box is ``box/edges`` plus ``box/offset`` (the lower
    corner). Lazy (dask) Datasets are written frame chunk by frame chunk, to a
    temporary file renamed when complete. :func:`open_h5md` reads the file back
    exactly.

    Parameters
    ----------
    ds : xarray.Dataset
        Particles Dataset (dims ``frame``, ``particle``; ``x``, ``y``, ``z`` required).
    path : str or path-like
        Output file (``.h5md`` or ``.h5``).
    overwrite : bool
        Replace an existing file; otherwise :class:`FileExistsError`.
    units : {None, "nm-ps", "angstrom-ps"}
        None keeps the Dataset's units. ``"nm-ps"`` converts lengths to nm,
        times to ps (velocities nm ps-1) and forces to kJ mol-1 nm-1, the units
        MDAnalysis' H5MD reader accepts; ``"angstrom-ps"`` uses Å and ps.
        Columns of other dimensions (mass...) keep their units.
    group : str
        Name of the particles group.
    author : str
        ``/h5md/author`` name (required by H5MD).
    compression : {None, "gzip", "lzf"}
        HDF5 filter for the per-particle datasets (off by default: it costs
        much more write time than it saves space on float64 trajectories).
    progress : bool, optional
        Show a progress bar (default: ``granxr.get_options()["progress"]``).

    Returns
    -------
    pathlib.Path
        The written file.

    Raises
    ------
    ExportError
        No positions, or ``units`` unknown.
    FileExistsError
        ``path`` exists and ``overwrite`` is false.

    Examples
    --------
    >>> import tempfile, os, h5py
    >>> from granxr.testing import make_trajectory
    >>> ds = make_trajectory(n_particles=6, n_frames=3, seed=0, insert_over_time=True)
    >>> out = to_h5md(ds, os.path.join(tempfile.mkdtemp(), "traj.h5md"), progress=False)
    >>> with h5py.File(out) as f:
    ...     f["h5md"].attrs["version"].tolist(), f["particles/all/position/value"].shape
    ([1, 1], (3, 6, 3))
    >>> open_h5md(out).equals(ds)
    True
    """
    import h5py

    path = Path(path)
    ex.require_particles(ds, path)
    if units is not None and units not in _UNIT_SYSTEMS:
        raise ExportError(
            f"{path}: units must be None or one of {sorted(_UNIT_SYSTEMS)}, not {units!r}"
        )
    columns = ex.particle_columns(ds, "H5MD")
    names = columns.names
    n_frames, n_part = ds.sizes["frame"], ds.sizes["particle"]

    plan = []  # (element, columns, dtype, fill, units, factor)
    for prefix, comps, is_int in columns.groups:
        if len(comps) == 3:
            element = _ELEMENTS.get(prefix, prefix)
        else:
            element = _ELEMENTS_SCALAR.get(prefix, prefix)
        if "/" in element:
            raise ExportError(f"{path}: column name {element!r} cannot be an HDF5 name")
        var = ds[comps[0]]
        src = ex.units_of(ds, comps[0]) if units else var.attrs.get("units")
        target, factor = (None, 1.0) if is_int else _target_units(src, units)
        fill = var.encoding.get("_FillValue", ex.INT_FILL) if is_int else np.nan
        dtype = var.dtype if (is_int or factor == 1.0) else np.dtype("float64")
        plan.append((element, comps, dtype, fill, target, factor))
    time_units, time_factor = _target_units(
        ex.units_of(ds, "time") if "time" in ds.variables else None, units
    )
    box_units, box_factor = _target_units(
        (ex.units_of(ds, "box_lo") if units else ds["box_lo"].attrs.get("units"))
        if "box_lo" in ds.variables
        else None,
        units,
    )

    with atomic_path(path, overwrite=overwrite) as tmp:
        with h5py.File(tmp, "w") as f:
            _write_root(f, author)
            meta = f.create_group(META)
            pg = f.create_group(f"particles/{group}")
            step, time = _write_clock(meta, ds, time_factor, time_units)
            kw = {"compression": compression} if compression else {}
            if compression:
                kw["chunks"] = True
            values = {}
            for element, comps, dtype, fill, target, _factor in plan:
                shape = (n_frames, n_part, 3) if len(comps) == 3 else (n_frames, n_part)
                values[element] = _element(pg, element, step, time, shape, dtype, fill, target, kw)
                values[element].parent.attrs["granxr_columns"] = comps
            # align="row" Datasets keep their own id fill, so the id variable round-trips
            id_fill = (
                int(ds["id"].encoding.get("_FillValue", _ID_FILL)) if "id" in names else _ID_FILL
            )
            values["id"] = _element(
                pg, "id", step, time, (n_frames, n_part), np.int64, id_fill, None, kw
            )
            blocks = ex.iter_frame_blocks(ds, columns.wanted, progress=progress, desc="H5MD")
            for start, block in blocks:
                _write_block(ds, block, start, plan, values)
            _write_box(pg, ds, step, time, box_factor, box_units)
            nat = f.create_group("observables/natoms")
            nat["step"] = step
            if time is not None:
                nat["time"] = time
            counts = ds["natoms"].values if "natoms" in ds.variables else None
            if counts is None:
                counts = (values["id"][()] != id_fill).sum(axis=1)
            nat.create_dataset("value", data=np.asarray(counts, dtype=np.int64))
            _write_meta(meta, ds, units, box_factor, box_units)
    return path


def _write_root(f, author: str) -> None:
    from granxr import __version__

    h5 = f.create_group("h5md")
    h5.attrs["version"] = np.array([1, 1], dtype=np.int32)
    h5.create_group("author").attrs["name"] = author
    creator = h5.create_group("creator")
    creator.attrs["name"] = "granxr"
    creator.attrs["version"] = __version__
    h5.create_group("modules/units").attrs["version"] = np.array([1, 0], dtype=np.int32)


def _write_clock(clock, ds: xr.Dataset, time_factor: float, time_units: str | None):
    # one step and one time dataset, hard-linked into every element
    steps = ds["timestep"].values if "timestep" in ds.variables else np.arange(ds.sizes["frame"])
    step = clock.create_dataset("step", data=np.asarray(steps, dtype=np.int64))
    time = None
    if "time" in ds.variables:
        time = clock.create_dataset("time", data=np.asarray(ds["time"].values, float) * time_factor)
        time.attrs["unit"] = time_units or "s"
    return step, time


def _element(pg, name, step, time, shape, dtype, fill, units, kw):
    grp = pg.create_group(name)
    grp["step"] = step
    if time is not None:
        grp["time"] = time
    value = grp.create_dataset("value", shape=shape, dtype=dtype, fillvalue=fill, **kw)
    if units is not None:
        value.attrs["unit"] = units
    return value


def _write_block(ds, block, start, plan, values) -> None:
    present = ex.presence(block)
    stop = start + present.shape[0]
    ids = np.where(present, ex.particle_ids(ds, block), values["id"].fillvalue)
    values["id"][start:stop] = ids
    for element, comps, dtype, _fill, _units, factor in plan:
        data = np.stack([block[c].transpose("frame", "particle").values for c in comps], axis=-1)
        if factor != 1.0:
            data = data * factor
        data = data.astype(dtype, copy=False)
        values[element][start:stop] = data if len(comps) == 3 else data[..., 0]


def _write_box(pg, ds, step, time, factor: float, units: str | None) -> None:
    box = pg.create_group("box")
    box.attrs["dimension"] = np.int32(3)
    letters = str(ds.attrs.get("boundary", "ff ff ff")).split()
    kinds = [b"periodic" if b.startswith("p") else b"none" for b in (letters + ["ff"] * 3)[:3]]
    box.attrs["boundary"] = np.array(kinds, dtype="S8")
    if "box_lo" not in ds.variables or "box_hi" not in ds.variables:
        return
    lo = np.asarray(ds["box_lo"].transpose("frame", "spatial").values, float) * factor
    hi = np.asarray(ds["box_hi"].transpose("frame", "spatial").values, float) * factor
    edges = hi - lo
    if "box_tilt" in ds.variables:
        xy, xz, yz = (np.asarray(ds["box_tilt"].transpose("frame", ...).values, float) * factor).T
        lx, ly, lz = edges.T
        zero = np.zeros_like(lx)
        edges = np.stack(
            [np.stack([lx, zero, zero], 1), np.stack([xy, ly, zero], 1), np.stack([xz, yz, lz], 1)],
            axis=1,
        )
    for name, data in (("edges", edges), ("offset", lo)):
        grp = box.create_group(name)
        grp["step"] = step
        if time is not None:
            grp["time"] = time
        value = grp.create_dataset("value", data=data)
        if units is not None:
            value.attrs["unit"] = units


def _write_meta(meta, ds: xr.Dataset, units: str | None, box_factor: float, box_units) -> None:
    """Everything a granxr round trip needs beyond the H5MD elements: attributes,
    encodings, order, the particle coordinate and the exact box arrays."""
    variables = {}
    for name, var in ds.variables.items():
        variables[str(name)] = {
            "dims": list(var.dims),
            "dtype": str(var.dtype),
            "attrs": {k: _json_safe(v) for k, v in var.attrs.items()},
            "fill": _json_safe(var.encoding.get("_FillValue")),
            "coord": name in ds.coords,
        }
    meta.attrs["layout"] = "column"  # value column j is particle j
    meta.attrs["units_conversion"] = units or "none"
    meta.attrs["json"] = json.dumps(
        {"attrs": {k: _json_safe(v) for k, v in ds.attrs.items()}, "variables": variables}
    )
    meta.create_dataset("particle", data=np.asarray(ds["particle"].values))
    for name in ("frame", "spatial", "tilt"):
        if name in ds.coords:
            values = ds[name].values
            meta.create_dataset(
                name, data=values.astype("S") if values.dtype.kind == "U" else values
            )
    for name in ("box_lo", "box_hi", "box_tilt"):
        if name in ds.variables:
            data = np.asarray(ds[name].values)
            dset = meta.create_dataset(name, data=data * box_factor if box_factor != 1.0 else data)
            if box_units is not None:
                dset.attrs["unit"] = box_units
