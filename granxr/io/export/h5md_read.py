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
    align: str | None = None,
    columns: list[str] | None = None,
    chunks: dict | int | str | None = None,
    dt: float | None = None,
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
    layout) is realigned in memory. The Dataset is built by
    :func:`granxr.io.particles.particle_dataset`, as for every particle reader.

    Parameters
    ----------
    path : str or path-like
        The H5MD file.
    units : {"si", "micro", "cgs", "nano"} or None
        Unit system of the result (see :mod:`granxr.units`); None keeps the
        file's units.
    align : {"id", "row"}, optional
        Checked against the file's alignment (granxr does not re-align saved files).
    columns : list of str, optional
        Per-particle columns to read (e.g. ``["x", "y", "z", "radius"]``); all
        by default.
    chunks : dict, int or "auto", optional
        Dask chunks, e.g. ``{"frame": 10}``.
    dt : float, optional
        Timestep size in seconds: ``time`` is recomputed as ``timestep * dt``.
    group : str, optional
        Particles group to read (default: the first one).

    Returns
    -------
    xarray.Dataset

    Raises
    ------
    FormatError
        The file is not H5MD or has no particles group with positions.
    KeyError
        A column in ``columns`` is not in the file.
    ValueError
        ``align`` is not the file's alignment, or ``units`` is unknown.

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

    from granxr.io.particles import check_options

    if units is not None:
        check_options(units, align or "id")
    elif align is not None:
        check_options("si", align)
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
        return _Reader(f, f["particles"][gname], path, units, columns).dataset(align, dt, chunks)


class _Reader:
    """One pass over an open H5MD file that finds the arrays the builder needs."""

    def __init__(self, f, pg, path: Path, system: str | None, columns) -> None:
        import h5py

        self.f, self.pg, self.path, self.system, self.columns = f, pg, path, system, columns
        self.meta = json.loads(f[META].attrs["json"]) if META in f else None
        self.stored = {} if self.meta is None else self.meta["variables"]
        # a granxr file in its own units is handed to the builder as it is (exact);
        # nm-ps files and other programs' files are first expressed in SI
        converted = f[META].attrs.get("units_conversion", "none") if META in f else None
        self.to_si = system is not None and converted != "none"
        self.converted = converted
        if not isinstance(pg.get("position"), h5py.Group) or "value" not in pg["position"]:
            raise FormatError(f"{pg.name} has no time-dependent position", path=str(path))
        self.n_frames, self.n_part = pg["position/value"].shape[:2]

    def _units(self, file_units: str | None, name: str) -> tuple[float, str | None]:
        """(factor, units): how to read values stored in ``file_units`` for the builder."""
        original = self.stored.get(name, {}).get("attrs", {}).get("units")
        if file_units is None:
            return 1.0, original
        if not self.to_si:
            return 1.0, file_units
        try:
            return ex.si_units(file_units, prefer=original)
        except ValueError:
            return 1.0, file_units

    def _attrs(self, name: str, units: str | None, default: dict) -> dict:
        """A granxr file's stored attributes of ``name`` (another file's: ``default``)."""
        attrs = dict(self.stored[name]["attrs"]) if name in self.stored else dict(default)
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

    def _found(self) -> dict:
        """Column -> (value dataset, component) of every per-particle element."""
        import h5py

        found = {}
        for name, node in self.pg.items():
            if name in ("box", "id") or not isinstance(node, h5py.Group) or "value" not in node:
                continue
            value = node["value"]
            if value.ndim not in (2, 3) or value.shape[:2] != (self.n_frames, self.n_part):
                continue  # not per particle and frame
            for k, col in enumerate(self._element_columns(name, node)):
                found[col] = (value, k if value.ndim == 3 else None)
        return found

    def dataset(self, align: str | None, dt: float | None, chunks) -> xr.Dataset:
        from granxr.conventions import variable_attrs
        from granxr.io.particles import particle_dataset, saved_alignment, select_columns

        pg, meta = self.pg, self.meta
        particle, realign = self._particles()
        shape = (self.n_frames, self.n_part)
        found = self._found()
        info = self.stored.get("id")
        id_variable = info is not None and not info["coord"] and "id" in pg
        written = saved_alignment(self.path, id_variable, align)
        available = (["id"] if id_variable else []) + list(found)
        rank = {name: k for k, name in enumerate(self.stored)}  # a granxr file: as written
        available.sort(key=lambda name: rank.get(name, len(rank)))
        names = select_columns(available, self.columns, align=written, where=str(self.path))
        variables, fills, attrs = {}, {}, {}
        for col in names:
            if col == "id":  # align="row": id is a variable, with its own fill
                value = pg["id/value"]
                variables["id"] = _H5Array(self.path, value.name, shape, value.dtype)
                fills["id"] = value.fillvalue.item()
                attrs["id"] = self._attrs("id", None, {})
                continue
            value, comp = found[col]
            factor, units = self._units(value.attrs.get("unit"), col)
            arr = _H5Array(self.path, value.name, shape, value.dtype, comp, factor)
            is_int = value.dtype.kind in "iu"
            if is_int:
                fills[col] = value.fillvalue.item()
            if realign is not None:  # absent: NaN for floats, the CF int fill for ints
                fills[col] = ex.INT_FILL if is_int else np.nan
                whole = arr[indexing.BasicIndexer((slice(None), slice(None)))]
                variables[col] = _realign(whole, realign, fills[col])
            else:
                variables[col] = arr
            attrs[col] = self._attrs(col, units, {"long_name": variable_attrs(col)["long_name"]})
        clock = self._clock(attrs)
        box = self._box(attrs)
        if meta is not None:
            global_attrs = dict(meta["attrs"])
            if self.system is None and self.converted != "none":
                global_attrs["units_system"] = self.converted
        else:
            global_attrs = None
        return particle_dataset(
            variables,
            particle=particle,
            align=written,
            **clock,
            **box,
            units=self.system,
            dt=dt,
            files=[str(self.path)],
            format="h5md",
            boundary=self._boundary(),
            var_attrs=attrs,
            fills=fills,
            global_attrs=global_attrs,
            order=names + [n for n in self.stored if n not in names],  # columns= order first
            chunks=chunks,
            log=False,
        )

    def _boundary(self) -> str:
        kinds = [
            b.decode() if isinstance(b, bytes) else str(b)
            for b in self.pg["box"].attrs.get("boundary", [])
        ]
        return " ".join("pp" if k == "periodic" else "ff" for k in kinds)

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

    def _clock(self, attrs: dict) -> dict:
        """Steps, times, counts (and a granxr file's frame numbers) for the builder."""
        pos = self.pg["position"]
        steps = pos["step"][()]
        if np.ndim(steps) == 0:  # H5MD fixed-interval step
            steps = steps * np.arange(self.n_frames)
        clock = {"timesteps": np.asarray(steps, dtype=np.int64), "time": None, "natoms": None}
        for name in ("particle", "frame", "timestep", "natoms"):
            if name in self.stored:
                attrs[name] = self._attrs(name, None, {})
        if self.meta is not None and "frame" in self.f[META]:
            clock["frame"] = self.f[META]["frame"][()]
        if "time" in pos:
            t = pos["time"]
            values = t[()] if t.ndim else t[()] * np.arange(self.n_frames)
            factor, units = self._units(t.attrs.get("unit"), "time")
            clock["time"] = np.asarray(values, float) * factor
            attrs["time"] = self._attrs("time", units, {"long_name": "simulation time"})
            attrs["time"].setdefault("units", "s")
        if "observables/natoms/value" in self.f:
            clock["natoms"] = np.asarray(self.f["observables/natoms/value"][()], dtype=np.int64)
        return clock

    def _box(self, attrs: dict) -> dict:
        """``box_lo``, ``box_hi``, ``box_tilt`` (None where the file has none)."""
        box = self.pg["box"]
        out = {"box_lo": None, "box_hi": None, "box_tilt": None}
        for name in ("spatial", "tilt"):
            if name in self.stored:
                attrs[name] = self._attrs(name, None, {})
        if self.meta is not None:  # the exact arrays granxr wrote (in file units)
            meta = self.f[META]
            for name in out:
                if name in meta:
                    factor, units = self._units(meta[name].attrs.get("unit"), name)
                    out[name] = meta[name][()] * factor if factor != 1.0 else meta[name][()]
                    attrs[name] = self._attrs(name, units, {})
            return out
        if "edges" not in box:
            return out

        def series(node, width):
            data = node["value"][()] if "value" in node else node[()]
            return np.broadcast_to(data, (self.n_frames, *width)).astype(float)

        edges_node = box["edges"]
        unit = (edges_node["value"] if "value" in edges_node else edges_node).attrs.get("unit")
        factor, units = self._units(unit, "box_lo")
        raw = edges_node["value"][()] if "value" in edges_node else edges_node[()]
        triclinic = raw.shape[-2:] == (3, 3)
        edges = series(edges_node, (3, 3) if triclinic else (3,)) * factor
        offset = (
            series(box["offset"], (3,)) * factor
            if "offset" in box
            else np.zeros((self.n_frames, 3))
        )
        for name, text in (
            ("box_lo", "box lower bound"),
            ("box_hi", "box upper bound"),
            ("box_tilt", "box tilt factors"),
        ):
            attrs[name] = {"long_name": text, **({"units": units} if units else {})}
        if triclinic:
            diag = np.stack([edges[:, 0, 0], edges[:, 1, 1], edges[:, 2, 2]], axis=1)
            out["box_tilt"] = np.stack([edges[:, 1, 0], edges[:, 2, 0], edges[:, 2, 1]], axis=1)
        else:
            diag = edges
        out["box_lo"], out["box_hi"] = offset, offset + diag
        return out


def _realign(values: np.ndarray, realign, fill) -> np.ndarray:
    """Move a compact ``(frame, slot)`` array to id alignment ``(frame, union of ids)``."""
    ids, valid, union = realign
    out = np.full((values.shape[0], union.size), fill, dtype=values.dtype)
    rows, cols = np.nonzero(valid)
    out[rows, np.searchsorted(union, ids[rows, cols])] = values[rows, cols]
    return out
