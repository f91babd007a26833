"""Strict AMBER NetCDF trajectory writer, for OVITO, VMD, MDAnalysis and ASE.

The file follows the AMBER trajectory convention 1.0 (NetCDF-3 64-bit
offset, ``Conventions = "AMBER"``, Å / ps / degree), plus the extensions the
LAMMPS ``dump netcdf`` style uses and OVITO reads (``cell_origin``, per-atom
``id``, ``type``, ``radius`` and any other column as extra variables).

Varying particle counts use the *compact* layout: the ``atom`` dimension is
the largest frame; frame ``t`` holds its particles (sorted by id) in slots
``0..n_t-1`` and the NetCDF default fill value after them, and ``natoms(frame)``
stores ``n_t``. OVITO drops the trailing fill and sees ``n_t`` particles per
frame; MDAnalysis, ASE and VMD see ``atom`` particles in every frame, the
missing ones at the fill value (about 9.97e36 Å). ``layout="aligned"`` keeps
particle ``j`` in slot ``j`` in every frame instead, for those fixed-count
readers.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import NamedTuple

import numpy as np
import xarray as xr

from granxr._atomic import atomic_path
from granxr.errors import ExportError
from granxr.io.export import _common as ex

__all__ = ["write_amber"]

# AMBER unit strings (MDAnalysis compares them literally)
_LENGTH, _TIME = "angstrom", "picosecond"
_FORCE_UNITS = "kilocalorie/mole/angstrom"
# vector prefixes -> AMBER variable names (position "" is "coordinates")
_VECTOR_NAMES = {"": "coordinates", "v": "velocities", "f": "forces", "i": "image"}
_AMBER_UNITS = {(1, 0, 0): "angstrom", (1, 0, -1): "angstrom/picosecond", (0, 0, 1): "picosecond"}


def _target_units(name: str, units: str | None) -> tuple[str | None, float]:
    """AMBER units and conversion factor of a variable (``None`` units: unchanged)."""
    if units is None:
        return None, 1.0
    if name == "forces":
        try:
            return _FORCE_UNITS, ex.unit_factor(units, "kcal mol-1 angstrom-1")
        except ValueError:
            pass
    target = ex.length_time_units(units, _LENGTH, _TIME)
    if target is None:
        return units, 1.0
    dims = ex.unit_dims(units)[1]
    target = _AMBER_UNITS.get(dims, target)
    return target, ex.unit_factor(units, target)


def _box_to_cell(lo: np.ndarray, hi: np.ndarray, tilt: np.ndarray | None):
    """LAMMPS box (lo, hi, xy xz yz) -> AMBER cell lengths a b c and angles (degree)."""
    lx, ly, lz = (hi - lo).T
    if tilt is None:
        n = lo.shape[0]
        return np.stack([lx, ly, lz], axis=1), np.full((n, 3), 90.0)
    xy, xz, yz = tilt.T
    a = lx
    b = np.sqrt(ly**2 + xy**2)
    c = np.sqrt(lz**2 + xz**2 + yz**2)
    alpha = np.degrees(np.arccos((xy * xz + ly * yz) / (b * c)))
    beta = np.degrees(np.arccos(xz / c))
    gamma = np.degrees(np.arccos(xy / b))
    return np.stack([a, b, c], axis=1), np.stack([alpha, beta, gamma], axis=1)


def _atom_counts(ds: xr.Dataset) -> np.ndarray:
    if "natoms" in ds.coords or "natoms" in ds.data_vars:
        return np.asarray(ds["natoms"].values, dtype=np.int64)
    return np.asarray(ds["x"].notnull().sum("particle").values, dtype=np.int64)


class _Variable(NamedTuple):
    """One AMBER variable made from one column or a 3-vector of columns."""

    name: str
    comps: list[str]
    dtype: object
    fill: float
    units: str | None
    factor: float
    long_name: str | None


def _plan_variable(ds, prefix, comps, is_int, ftype, ffill, ifill, path) -> _Variable:
    name = _VECTOR_NAMES.get(prefix, prefix) if len(comps) == 3 else prefix
    units = ex.units_of(ds, comps[0])
    target, factor = (None, 1.0) if is_int else _target_units(name, units)
    if name == "coordinates" and target != _LENGTH:
        raise ExportError(f"{path}: positions have units {units!r}, which are not a length")
    long_name = ds[comps[0]].attrs.get("long_name")
    if long_name and len(comps) == 3 and long_name[-2:] in (" x", " y", " z"):
        long_name = long_name[:-2]  # "velocity x" -> "velocity"
    dtype, fill = ("i4", ifill) if is_int else (ftype, ffill)
    return _Variable(name, comps, dtype, fill, target, factor, long_name)


def write_amber(
    ds: xr.Dataset,
    path: str | os.PathLike,
    *,
    overwrite: bool = False,
    float_type: str = "float32",
    layout: str = "compact",
    progress: bool | None = None,
) -> Path:
    """Write a particles Dataset as an AMBER NetCDF trajectory (OVITO, VMD, MDAnalysis).

    NetCDF-3 64-bit offset with ``Conventions = "AMBER"``, ``ConventionVersion =
    "1.0"``. ``coordinates`` are in Å, ``velocities`` in Å/ps, ``forces`` in
    kcal/mol/Å, ``time`` in ps, ``cell_lengths`` in Å and ``cell_angles`` in
    degree; ``cell_origin`` holds the box corner. Other per-particle columns are
    extra variables named like the columns (3-vectors grouped: ``omegax
    omegay omegaz`` -> ``omega``, ``ix iy iz`` -> ``image``); those whose units
    are made of length and time only are converted to Å and ps, the others keep
    their units. ``id``, ``natoms(frame)`` and ``timestep(frame)`` are always
    written. Particles use the compact layout (see the module docstring) so a
    varying count works in OVITO.

    Lazy (dask) Datasets are written frame chunk by frame chunk. The file is
    written to a temporary name in the same folder and renamed when complete.

    Parameters
    ----------
    ds : xarray.Dataset
        Particles Dataset (dims ``frame``, ``particle``; ``x``, ``y``, ``z`` required).
    path : str or path-like
        Output file (``.nc`` by convention).
    overwrite : bool
        Replace an existing file; otherwise :class:`FileExistsError`.
    float_type : {"float32", "float64"}
        Storage type of per-atom floats. AMBER specifies float32; float64 keeps
        full precision and is read by the same tools.
    layout : {"compact", "aligned"}
        ``"compact"`` (default, for OVITO): each frame's particles in the first
        ``natoms`` slots, sorted by id. ``"aligned"`` (for MDAnalysis, VMD, ASE,
        which see a fixed atom count): slot ``j`` is always particle ``j`` of
        the Dataset, so an atom index follows one grain through time; absent
        particles hold the fill value in their slot (OVITO would show those as
        particles far away).
    progress : bool, optional
        Show a progress bar (default: ``granxr.get_options()["progress"]``).

    Returns
    -------
    pathlib.Path
        The written file.

    Raises
    ------
    ExportError
        The Dataset has no positions, or its units cannot be converted.
    FileExistsError
        ``path`` exists and ``overwrite`` is false.

    Examples
    --------
    >>> import tempfile, os, netCDF4
    >>> from granxr.testing import make_trajectory
    >>> ds = make_trajectory(n_particles=6, n_frames=3, seed=0, insert_over_time=True)
    >>> out = write_amber(ds, os.path.join(tempfile.mkdtemp(), "traj.nc"), progress=False)
    >>> with netCDF4.Dataset(out) as f:
    ...     f.Conventions, f.data_model, f["coordinates"].units, f["natoms"][:].tolist()
    ('AMBER', 'NETCDF3_64BIT_OFFSET', 'angstrom', [2, 4, 6])
    """
    import netCDF4

    path = Path(path)
    ex.require_particles(ds, path)
    if float_type not in ("float32", "float64"):
        raise ExportError(f"{path}: float_type must be 'float32' or 'float64', not {float_type!r}")
    ftype = np.dtype(float_type)
    ffill = netCDF4.default_fillvals["f4" if ftype == np.float32 else "f8"]
    ifill = netCDF4.default_fillvals["i4"]

    columns = ex.particle_columns(ds, "AMBER NetCDF")
    names = columns.names
    counts = _atom_counts(ds)
    n_frames = ds.sizes["frame"]
    if layout not in ("compact", "aligned"):
        raise ExportError(f"{path}: layout must be 'compact' or 'aligned', not {layout!r}")
    if layout == "aligned" and "id" in names:
        raise ExportError(f"{path}: layout='aligned' needs particles aligned by id (align='id')")
    n_atom = ds.sizes["particle"] if layout == "aligned" else int(counts.max(initial=0))
    n_atom = max(n_atom, 1)

    plan = [
        _plan_variable(ds, prefix, comps, is_int, ftype, ffill, ifill, path)
        for prefix, comps, is_int in columns.groups
    ]

    with atomic_path(path, overwrite=overwrite) as tmp:
        with netCDF4.Dataset(tmp, "w", format="NETCDF3_64BIT_OFFSET") as nc:
            _write_header(nc, ds, n_atom)
            for col in plan:
                dims = ("frame", "atom", "spatial") if len(col.comps) == 3 else ("frame", "atom")
                try:
                    var = nc.createVariable(col.name, col.dtype, dims, fill_value=col.fill)
                except (RuntimeError, ValueError) as err:
                    raise ExportError(f"{path}: cannot store column {col.name!r}: {err}") from None
                if col.units is not None:
                    var.units = col.units
                if col.long_name:
                    var.long_name = col.long_name
            idvar = nc.createVariable("id", "i4", ("frame", "atom"), fill_value=ifill)
            idvar.long_name = "LIGGGHTS atom id"
            frame_vars = _create_frame_vars(nc, ds)

            blocks = ex.iter_frame_blocks(ds, columns.wanted, progress=progress, desc="AMBER")
            for start, block in blocks:
                _write_block(nc, ds, block, start, plan, n_atom, counts, path, layout)
            _fill_frame_vars(nc, ds, frame_vars, n_frames, counts)
            if nc.dimensions["frame"].size != n_frames:  # empty trailing frames
                raise ExportError(
                    f"{path}: wrote {nc.dimensions['frame'].size} of {n_frames} frames"
                )
    return path


def _write_header(nc, ds: xr.Dataset, n_atom: int) -> None:
    from granxr import __version__

    nc.Conventions = "AMBER"
    nc.ConventionVersion = "1.0"
    nc.program = "granxr"
    nc.programVersion = __version__
    nc.application = "granxr"
    nc.title = str(ds.attrs.get("title", ds.attrs.get("source", "granxr particles")))
    if "boundary" in ds.attrs:
        nc.boundary = str(ds.attrs["boundary"])
    nc.createDimension("frame", None)
    nc.createDimension("atom", n_atom)
    for dim in ("spatial", "cell_spatial", "cell_angular"):
        nc.createDimension(dim, 3)
    nc.createDimension("label", 5)
    nc.createVariable("spatial", "S1", ("spatial",))[:] = np.array(list("xyz"), "S1")
    nc.createVariable("cell_spatial", "S1", ("cell_spatial",))[:] = np.array(list("abc"), "S1")
    labels = np.array([list(s.ljust(5)) for s in ("alpha", "beta", "gamma")], "S1")
    nc.createVariable("cell_angular", "S1", ("cell_angular", "label"))[:] = labels


def _create_frame_vars(nc, ds: xr.Dataset) -> dict:
    made = {}
    if "time" in ds.coords or "time" in ds.data_vars:
        units = ex.units_of(ds, "time")
        try:
            factor = ex.unit_factor(units, _TIME)
        except ValueError as err:
            raise ExportError(f"time units {units!r} are not a time: {err}") from None
        var = nc.createVariable("time", "f8", ("frame",))
        var.units = _TIME
        var.long_name = "simulation time"
        made["time"] = (var, factor)
    ts = nc.createVariable("timestep", "f8", ("frame",))
    ts.long_name = "LIGGGHTS timestep"
    made["timestep"] = (ts, 1.0)
    na = nc.createVariable("natoms", "i4", ("frame",))
    na.long_name = "number of particles in the frame (the first natoms atom slots)"
    made["natoms"] = (na, 1.0)
    if "box_lo" in ds.variables and "box_hi" in ds.variables:
        units = ex.units_of(ds, "box_lo")
        factor = ex.unit_factor(units, _LENGTH)
        for name, dims, unit in (
            ("cell_origin", ("frame", "cell_spatial"), _LENGTH),
            ("cell_lengths", ("frame", "cell_spatial"), _LENGTH),
            ("cell_angles", ("frame", "cell_angular"), "degree"),
        ):
            var = nc.createVariable(name, "f8", dims)
            var.units = unit
            made[name] = (var, factor)
    return made


def _fill_frame_vars(nc, ds: xr.Dataset, made: dict, n_frames: int, counts: np.ndarray) -> None:
    if n_frames == 0:
        return
    if "time" in made:
        var, f = made["time"]
        var[:] = np.asarray(ds["time"].values, dtype=float) * f
    steps = ds["timestep"].values if "timestep" in ds.variables else np.arange(n_frames)
    made["timestep"][0][:] = np.asarray(steps, dtype=float)
    made["natoms"][0][:] = counts.astype(np.int32)
    if "cell_origin" in made:
        f = made["cell_origin"][1]
        lo = np.asarray(ds["box_lo"].transpose("frame", "spatial").values, float)
        hi = np.asarray(ds["box_hi"].transpose("frame", "spatial").values, float)
        tilt = None
        if "box_tilt" in ds.variables:
            tilt = np.asarray(ds["box_tilt"].transpose("frame", ...).values, float)
        lengths, angles = _box_to_cell(lo * f, hi * f, None if tilt is None else tilt * f)
        made["cell_origin"][0][:] = lo * f
        made["cell_lengths"][0][:] = lengths
        made["cell_angles"][0][:] = angles


def _write_block(nc, ds, block, start, plan, n_atom, counts, path, layout) -> None:
    present = ex.presence(block)
    ids = ex.particle_ids(ds, block)
    nb = present.shape[0]
    # per frame: (source columns, destination slots); compact = present sorted by id
    orders = []
    for k in range(nb):
        idx = np.flatnonzero(present[k])
        if idx.size != counts[start + k]:
            raise ExportError(
                f"{path} frame {start + k}: natoms says {counts[start + k]} but "
                f"{idx.size} particles have positions"
            )
        if layout == "compact":
            idx = idx[np.argsort(ids[k, idx], kind="stable")]
            orders.append((idx, np.arange(idx.size)))
        else:
            orders.append((idx, idx))
    sl = slice(start, start + nb)
    if ids.size and (ids[present].max(initial=0) > 2**31 - 1 or ids[present].min(initial=0) < 0):
        raise ExportError(f"{path} frame {start}: particle ids do not fit AMBER's 32-bit id")
    id_out = np.full((nb, n_atom), nc["id"]._FillValue, dtype=np.int32)
    for k, (src, dst) in enumerate(orders):
        id_out[k, dst] = ids[k, src]
    nc["id"][sl] = id_out
    for col in plan:
        values = np.stack([block[c].transpose("frame", "particle").values for c in col.comps], -1)
        out = np.full((nb, n_atom, len(col.comps)), col.fill, dtype=col.dtype)
        for k, (src, dst) in enumerate(orders):
            v = values[k, src]
            out[k, dst] = v * col.factor if col.factor != 1.0 else v
        nc[col.name][sl] = out if len(col.comps) == 3 else out[..., 0]
