"""H5MD 1.1 import: :func:`open_h5md` (files of :func:`granxr.io.export.h5md.to_h5md` exactly,
and H5MD files of other programs).

``granxr.open_trajectory("t.h5md")`` reads through here; the layout is described in
:mod:`granxr.io.export.h5md`.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
import xarray as xr
from xarray.backends import BackendArray
from xarray.core import indexing

from granxr.errors import FormatError
from granxr.io.export import _common as ex

__all__ = ["open_h5md", "META"]

META = "parameters/granxr"  # the group to_h5md writes for an exact round trip
_COLUMNS_OF = {  # element -> columns, for files written by other programs
    "position": ["x", "y", "z"],
    "velocity": ["vx", "vy", "vz"],
    "force": ["fx", "fy", "fz"],
    "image": ["ix", "iy", "iz"],
    "species": ["type"],
    "charge": ["q"],
}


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
    >>> from granxr.io.export.h5md import to_h5md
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
        self.meta = json.loads(f[META].attrs["json"]) if META in f else None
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
            return self.f[META]["particle"][()], None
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
            converted = self.f[META].attrs.get("units_conversion", "none")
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
            meta = self.f[META]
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
