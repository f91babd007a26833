"""H5MD 1.1 export and import (h5py).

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
from xarray.backends import BackendArray
from xarray.core import indexing

from granxr._atomic import atomic_path
from granxr.errors import ExportError, FormatError
from granxr.io.export import _common as ex

__all__ = ["to_h5md", "open_h5md"]

# vector prefix / scalar name -> H5MD element name
_ELEMENTS = {"": "position", "v": "velocity", "f": "force", "i": "image"}
_ELEMENTS_SCALAR = {"type": "species", "q": "charge", "mass": "mass"}
_COLUMNS_OF = {  # for files written by other programs
    "position": ["x", "y", "z"],
    "velocity": ["vx", "vy", "vz"],
    "force": ["fx", "fy", "fz"],
    "image": ["ix", "iy", "iz"],
    "species": ["type"],
    "charge": ["q"],
}
_UNIT_SYSTEMS = {"nm-ps": ("nm", "ps", "kJ mol-1 nm-1"), "angstrom-ps": ("angstrom", "ps", None)}
_ID_FILL = -1
_META = "parameters/granxr"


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
    names = ex.per_particle_vars(ds, "H5MD")
    n_frames, n_part = ds.sizes["frame"], ds.sizes["particle"]

    plan = []  # (element, columns, dtype, fill, units, factor)
    for prefix, comps in ex.group_vectors([n for n in names if n != "id"]):
        if len(comps) == 3:
            element = _ELEMENTS.get(prefix, prefix)
        else:
            element = _ELEMENTS_SCALAR.get(prefix, prefix)
        if "/" in element:
            raise ExportError(f"{path}: column name {element!r} cannot be an HDF5 name")
        var = ds[comps[0]]
        is_int = var.dtype.kind in "iub"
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
            meta = f.create_group(_META)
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
            wanted = sorted({c for _e, comps, *_ in plan for c in comps} | ({"id"} & set(names)))
            for start, block in ex.iter_frame_blocks(ds, wanted, progress=progress, desc="H5MD"):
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


# ---------------------------------------------------------------------- reading


class _H5Array(BackendArray):
    """Lazy view of one H5MD value dataset (or one component of a vector one).

    Holds only the path and the dataset name, so it pickles to dask workers;
    the file is opened for each read. ``factor`` converts units on the fly.
    """

    def __init__(self, path, name, shape, dtype, component=None, factor=1.0):
        self.path, self.name, self.component, self.factor = str(path), name, component, factor
        self.shape = tuple(shape)
        self.dtype = np.dtype("float64") if factor != 1.0 else np.dtype(dtype)

    def __getitem__(self, key):
        return indexing.explicit_indexing_adapter(
            key, self.shape, indexing.IndexingSupport.BASIC, self._raw
        )

    def _raw(self, key):
        import h5py

        with h5py.File(self.path, "r") as f:
            full = key + ((self.component,) if self.component is not None else ())
            data = f[self.name][full]
        if self.factor != 1.0:
            data = data * self.factor
        return np.asarray(data, dtype=self.dtype)


def open_h5md(
    path: str | os.PathLike,
    *,
    units: str | None = "si",
    columns: list[str] | None = None,
    chunks: dict | None = None,
    group: str | None = None,
) -> xr.Dataset:
    """Open an H5MD file as a particles Dataset (lazily).

    Files written by :func:`to_h5md` come back exactly (same variables, values,
    attributes and encodings). Other H5MD files are read too: ``position`` ->
    ``x, y, z``, ``velocity`` -> ``vx ...``, ``species`` -> ``type``, other
    elements by their name; with an ``id`` element the particles are aligned
    by id (the union of ids, NaN where absent), without one ``particle`` is
    ``1..N``. Per-particle values load on access (or as dask arrays with
    ``chunks``); a file whose columns are not one particle each (a compact
    layout) is realigned in memory.

    Parameters
    ----------
    path : str or path-like
        The H5MD file.
    units : {"si", "micro", "cgs", "nano"} or None
        Unit system of the result (see :mod:`granxr.units`); None keeps the
        file's units.
    columns : list of str, optional
        Per-particle columns to read (e.g. ``["x", "y", "z", "radius"]``); all
        by default.
    chunks : dict, optional
        Dask chunks, e.g. ``{"frame": 10}``.
    group : str, optional
        Particles group to read (default: the first one).

    Returns
    -------
    xarray.Dataset

    Raises
    ------
    FormatError
        The file is not H5MD or has no particles group with positions.

    Examples
    --------
    >>> import tempfile, os
    >>> from granxr.testing import make_trajectory
    >>> ds = make_trajectory(n_particles=4, n_frames=2, seed=0)
    >>> path = to_h5md(ds, os.path.join(tempfile.mkdtemp(), "t.h5md"), progress=False)
    >>> back = open_h5md(path, columns=["x", "y", "z"])
    >>> sorted(back.data_vars)
    ['box_hi', 'box_lo', 'x', 'y', 'z']
    >>> open_h5md(path, units="micro").x.attrs["units"]
    'um'
    """
    import h5py

    from granxr.units import SYSTEMS

    if units is not None and units not in SYSTEMS:
        raise ValueError(f"unknown unit system {units!r}; choose from {sorted(SYSTEMS)} or None")
    path = Path(path)
    try:
        f = h5py.File(path, "r")
    except OSError as err:
        raise FormatError(f"not an HDF5 file ({err})", path=str(path)) from None
    with f:
        if "h5md" not in f or "particles" not in f or not len(f["particles"]):
            raise FormatError("not an H5MD file with a particles group", path=str(path))
        gname = group or next(iter(f["particles"]))
        if gname not in f["particles"]:
            have = list(f["particles"])
            raise FormatError(f"no particles group {gname!r} (have {have})", path=str(path))
        ds = _Reader(f, f["particles"][gname], path, units, columns).dataset()
    if chunks is not None:
        ds = ds.chunk(chunks)
    return ds


class _Reader:
    """One pass over an open H5MD file that builds the Dataset."""

    def __init__(self, f, pg, path: Path, system: str | None, columns) -> None:
        import h5py

        self.f, self.pg, self.path, self.system, self.columns = f, pg, path, system, columns
        self.meta = json.loads(f[_META].attrs["json"]) if _META in f else None
        if not isinstance(pg.get("position"), h5py.Group) or "value" not in pg["position"]:
            raise FormatError(f"{pg.name} has no time-dependent position", path=str(path))
        self.n_frames, self.n_part = pg["position/value"].shape[:2]

    # units: file units -> (factor, units of the result)
    def _convert(self, file_units: str | None, name: str) -> tuple[float, str | None]:
        from granxr.units import conversion

        original = None
        if self.meta is not None and name in self.meta["variables"]:
            original = self.meta["variables"][name]["attrs"].get("units")
        if file_units is None:
            return 1.0, original
        if self.system is None:
            return 1.0, file_units
        try:
            f_si, si = ex.si_units(file_units, prefer=original)
        except ValueError:
            f_si, si = 1.0, file_units
        f_sys, new = conversion(si, self.system)
        return float(f"{f_si * f_sys:.15g}"), new

    def _attrs(self, name: str, units: str | None) -> dict:
        attrs = {}
        if self.meta is not None and name in self.meta["variables"]:
            attrs = dict(self.meta["variables"][name]["attrs"])
        if units is not None:
            attrs["units"] = units
        return attrs

    def _particles(self):
        """(particle coordinate, realignment or None)."""
        import h5py

        pg = self.pg
        if self.meta is not None:
            return self.f[_META]["particle"][()], None
        if "id" not in pg:
            return np.arange(1, self.n_part + 1, dtype=np.int64), None
        node = pg["id"]
        dset = node["value"] if isinstance(node, h5py.Group) else node
        ids = np.broadcast_to(dset[()], (self.n_frames, self.n_part))
        valid = ids != dset.fillvalue
        union = np.unique(ids[valid])
        per_col = [np.unique(ids[valid[:, j], j]) for j in range(self.n_part)]
        if all(c.size == 1 for c in per_col):
            particle = np.array([c[0] for c in per_col], dtype=np.int64)
            if particle.size == union.size and (np.diff(particle) > 0).all():
                return particle, None
        return union.astype(np.int64), (ids, valid, union)

    def dataset(self) -> xr.Dataset:
        import h5py

        pg, meta = self.pg, self.meta
        particle, realign = self._particles()
        data_vars, coords = {}, {}
        for name, node in pg.items():
            if name in ("box", "id") or not isinstance(node, h5py.Group) or "value" not in node:
                continue
            value = node["value"]
            if value.ndim not in (2, 3) or value.shape[:2] != (self.n_frames, self.n_part):
                continue  # not per particle and frame
            comps = self._element_columns(name, node)
            for k, col in enumerate(comps):
                if self.columns is not None and col not in self.columns:
                    continue
                factor, units = self._convert(value.attrs.get("unit"), col)
                comp = k if value.ndim == 3 else None
                arr = _H5Array(
                    self.path, value.name, (self.n_frames, self.n_part), value.dtype, comp, factor
                )
                is_int = value.dtype.kind in "iu"
                fill = value.fillvalue.item() if is_int else np.nan
                if realign is not None:  # absent: NaN for floats, the CF int fill for ints
                    fill = ex.INT_FILL if is_int else np.nan
                    whole = arr[indexing.BasicIndexer((slice(None), slice(None)))]
                    data = _realign(whole, realign, fill)
                else:
                    data = indexing.LazilyIndexedArray(arr)
                var = xr.Variable(("frame", "particle"), data, self._attrs(col, units))
                if is_int:
                    var.encoding["_FillValue"] = fill
                data_vars[col] = var
        info = (meta or {}).get("variables", {}).get("id")
        if info is not None and not info["coord"] and "id" in pg:  # align="row": id is a variable
            value = pg["id/value"]
            arr = _H5Array(self.path, value.name, (self.n_frames, self.n_part), value.dtype)
            var = xr.Variable(("frame", "particle"), indexing.LazilyIndexedArray(arr))
            var.attrs = self._attrs("id", None)
            var.encoding["_FillValue"] = value.fillvalue.item()
            data_vars["id"] = var
        coords.update(self._clock())
        coords["particle"] = xr.Variable("particle", particle, self._attrs("particle", None))
        self._box(data_vars, coords)
        ds = xr.Dataset(data_vars, coords=coords)
        if meta is not None:
            # the original variables, in the original order (extra coords dropped)
            order = [n for n in meta["variables"] if n in ds.variables]
            order += [n for n in ds.data_vars if n not in order]
            ds = xr.Dataset(
                {n: ds[n].variable for n in order if n in ds.data_vars},
                coords={n: ds[n].variable for n in order if n in ds.coords},
                attrs=dict(meta["attrs"]),
            )
            converted = self.f[_META].attrs.get("units_conversion", "none")
            if self.system is None and converted != "none":
                ds.attrs["units_system"] = converted
        else:
            kinds = [
                b.decode() if isinstance(b, bytes) else str(b)
                for b in pg["box"].attrs.get("boundary", [])
            ]
            if kinds:
                ds.attrs["boundary"] = " ".join("pp" if k == "periodic" else "ff" for k in kinds)
            ds.attrs["source"] = str(self.path)
            ds.attrs["format"] = "h5md"
        if self.system is not None:
            ds.attrs["units_system"] = self.system
        return ds

    def _element_columns(self, name: str, node) -> list[str]:
        if "granxr_columns" in node.attrs:
            return [
                c.decode() if isinstance(c, bytes) else str(c) for c in node.attrs["granxr_columns"]
            ]
        if name in _COLUMNS_OF:
            return _COLUMNS_OF[name]
        if node["value"].ndim == 3:
            return [f"{name}{c}" for c in "xyz"]
        return [name]

    def _clock(self) -> dict:
        pos = self.pg["position"]
        steps = pos["step"][()]
        if np.ndim(steps) == 0:  # H5MD fixed-interval step
            steps = steps * np.arange(self.n_frames)
        coords = {
            "frame": xr.Variable("frame", np.arange(self.n_frames), self._attrs("frame", None)),
            "timestep": xr.Variable(
                "frame", np.asarray(steps, dtype=np.int64), self._attrs("timestep", None)
            ),
        }
        if "time" in pos:
            t = pos["time"]
            values = t[()] if t.ndim else t[()] * np.arange(self.n_frames)
            factor, units = self._convert(t.attrs.get("unit"), "time")
            coords["time"] = xr.Variable(
                "frame", np.asarray(values, float) * factor, self._attrs("time", units)
            )
        if "observables/natoms/value" in self.f:
            counts = np.asarray(self.f["observables/natoms/value"][()], dtype=np.int64)
            coords["natoms"] = xr.Variable("frame", counts, self._attrs("natoms", None))
        return coords

    def _box(self, data_vars: dict, coords: dict) -> None:
        box = self.pg["box"]
        if self.meta is None or "spatial" in self.meta["variables"]:
            coords["spatial"] = xr.Variable(
                "spatial", np.array(["x", "y", "z"]), self._attrs("spatial", None)
            )
        if self.meta is not None:  # the exact arrays granxr wrote (in file units)
            meta = self.f[_META]
            for name in ("box_lo", "box_hi", "box_tilt"):
                if name in meta:
                    dims = ("frame", "tilt") if name == "box_tilt" else ("frame", "spatial")
                    factor, units = self._convert(meta[name].attrs.get("unit"), name)
                    data_vars[name] = xr.Variable(
                        dims,
                        meta[name][()] * factor if factor != 1.0 else meta[name][()],
                        self._attrs(name, units),
                    )
            if "tilt" in meta:
                coords["tilt"] = xr.Variable(
                    "tilt", meta["tilt"][()].astype("U"), self._attrs("tilt", None)
                )
            return
        if "edges" not in box:
            return

        def series(node, width):
            data = node["value"][()] if "value" in node else node[()]
            return np.broadcast_to(data, (self.n_frames, *width)).astype(float)

        edges_node = box["edges"]
        unit = (edges_node["value"] if "value" in edges_node else edges_node).attrs.get("unit")
        factor, units = self._convert(unit, "box_lo")
        raw = edges_node["value"][()] if "value" in edges_node else edges_node[()]
        triclinic = raw.shape[-2:] == (3, 3)
        edges = series(edges_node, (3, 3) if triclinic else (3,)) * factor
        offset = (
            series(box["offset"], (3,)) * factor
            if "offset" in box
            else np.zeros((self.n_frames, 3))
        )
        attrs = {"units": units} if units else {}
        if triclinic:
            diag = np.stack([edges[:, 0, 0], edges[:, 1, 1], edges[:, 2, 2]], axis=1)
            tilt = np.stack([edges[:, 1, 0], edges[:, 2, 0], edges[:, 2, 1]], axis=1)
            data_vars["box_tilt"] = xr.Variable(("frame", "tilt"), tilt, attrs)
            coords["tilt"] = ("tilt", np.array(["xy", "xz", "yz"]))
        else:
            diag = edges
        data_vars["box_lo"] = xr.Variable(("frame", "spatial"), offset, attrs)
        data_vars["box_hi"] = xr.Variable(("frame", "spatial"), offset + diag, attrs)


def _realign(values: np.ndarray, realign, fill) -> np.ndarray:
    """Move a compact ``(frame, slot)`` array to id alignment ``(frame, union of ids)``."""
    ids, valid, union = realign
    out = np.full((values.shape[0], union.size), fill, dtype=values.dtype)
    rows, cols = np.nonzero(valid)
    out[rows, np.searchsorted(union, ids[rows, cols])] = values[rows, cols]
    return out
