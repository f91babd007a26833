"""Shared pieces of the exporters (AMBER NetCDF, H5MD, VTK, CF NetCDF): frame-block
iteration over lazy Datasets, vector grouping and unit factors (their atomic
writes are :mod:`granxr._atomic`).

Private: the public writers are :func:`granxr.io.export.amber.write_amber`,
:func:`granxr.io.export.h5md.to_h5md` and :func:`granxr.io.vtk.write.to_vtk`.
"""

from __future__ import annotations

import os
import re
from collections.abc import Iterator, Sequence
from typing import NamedTuple

import numpy as np
import xarray as xr

from granxr.errors import ExportError
from granxr.options import progress_enabled

INT_FILL = -2147483647

# ------------------------------------------------------------- input checking


def require_particles(ds: xr.Dataset, path: str | os.PathLike) -> None:
    """Raise :class:`ExportError` unless ``ds`` is a particles Dataset with positions."""
    if not isinstance(ds, xr.Dataset):
        raise ExportError(f"{path}: expected an xarray.Dataset, got {type(ds).__name__}")
    missing = [c for c in ("x", "y", "z") if c not in ds.variables]
    if missing:
        raise ExportError(f"{path}: cannot export particles without positions (missing {missing})")
    for name in ("frame", "particle"):
        if name not in ds.dims:
            raise ExportError(f"{path}: Dataset has no {name!r} dimension (dims: {dict(ds.sizes)})")
    for c in ("x", "y", "z"):
        if set(ds[c].dims) != {"frame", "particle"}:
            raise ExportError(
                f"{path}: {c!r} must have dims ('frame', 'particle'), not {ds[c].dims}"
            )


def units_of(ds: xr.Dataset, name: str) -> str | None:
    """UDUNITS string of a variable: its ``units`` attribute, else what a variable
    without units means (:func:`granxr.units.conversion_of`, the one rule of
    ``to_units`` too): the column's SI units from :mod:`granxr.conventions` in the
    variable's own ``attrs["units_system"]``, else the Dataset's. None when unknown.

    Examples
    --------
    >>> import granxr
    >>> ds = granxr.testing.make_trajectory(n_particles=2, n_frames=1, seed=0)
    >>> cgs = ds.gran.to_units("cgs")
    >>> _ = cgs.vx.attrs.pop("units")
    >>> units_of(cgs, "vx")
    'cm s-1'
    >>> cgs["c_thing"] = cgs.x.copy(data=ds.x.values)  # values still in metres ...
    >>> cgs.c_thing.attrs = {"units_system": "si"}  # ... and marked so (as readers do)
    >>> units_of(cgs, "c_thing") is None, units_of(cgs, "box_lo")
    (True, 'cm')
    """
    units = ds[name].attrs.get("units")
    if isinstance(units, str):
        return units
    from granxr.units import SYSTEMS, conversion, conversion_of

    system = ds.attrs.get("units_system", "si")
    own = ds[name].attrs.get("units_system", system)
    known = {"box_lo": "m", "box_hi": "m", "box_tilt": "m", "time": "s"}
    if name in known and own in SYSTEMS:
        return conversion(known[name], own)[1]
    if own not in SYSTEMS:
        return None
    _, attrs, why = conversion_of(name, ds[name].attrs, own, system, kind=ds[name].dtype.kind)
    return attrs.get("units") if why is None else None


def per_particle_vars(ds: xr.Dataset, fmt: str = "this format") -> list[str]:
    """Names of the numeric ``(frame, particle)`` variables, in Dataset order.

    Other per-particle variables (strings such as ``element``, booleans) are
    left out with a warning naming them.
    """
    import warnings

    names, skipped = [], []
    for name, var in ds.data_vars.items():
        if set(var.dims) == {"frame", "particle"}:
            (names if var.dtype.kind in "fiu" else skipped).append(str(name))
    if skipped:
        warnings.warn(
            f"not written to {fmt} (not numeric): {', '.join(skipped)}", UserWarning, stacklevel=3
        )
    return names


class ParticleColumns(NamedTuple):
    """What a particle writer stores (:func:`particle_columns`)."""

    names: list[str]  #: the numeric ``(frame, particle)`` variables, ``id`` included
    groups: list[tuple[str, list[str], bool]]  #: ``(prefix, columns, is_int)`` without ``id``
    wanted: list[str]  #: the variables to load per block of frames


def particle_columns(ds: xr.Dataset, fmt: str) -> ParticleColumns:
    """The per-particle variables a writer stores, grouped into 3-vectors.

    The variables are those of :func:`per_particle_vars` (others are named in a
    warning); every one but ``id`` is grouped by :func:`group_vectors`.

    Examples
    --------
    >>> import granxr
    >>> ds = granxr.testing.make_trajectory(n_particles=2, n_frames=1, seed=0)
    >>> cols = particle_columns(ds[["x", "y", "z", "type"]], "this format")
    >>> cols.groups, cols.wanted
    ([('', ['x', 'y', 'z'], False), ('type', ['type'], True)], ['type', 'x', 'y', 'z'])
    """
    names = per_particle_vars(ds, fmt)
    groups = [
        (prefix, comps, ds[comps[0]].dtype.kind in "iu")
        for prefix, comps in group_vectors([n for n in names if n != "id"])
    ]
    wanted = sorted({c for _, comps, _ in groups for c in comps} | ({"id"} & set(names)))
    return ParticleColumns(names, groups, wanted)


# --------------------------------------------------------------- frame blocks


def frame_bounds(
    ds: xr.Dataset, names: Sequence[str], target_bytes: int, dim: str = "frame"
) -> list[tuple[int, int]]:
    """``(start, stop)`` blocks along ``dim`` (frames, or contact rows) of about
    ``target_bytes`` of the variables ``names`` each (dask-backed: their chunks).

    Examples
    --------
    >>> import granxr
    >>> ds = granxr.testing.make_trajectory(n_particles=4, n_frames=5, seed=0)
    >>> frame_bounds(ds, ["x"], target_bytes=2 * 4 * 8)
    [(0, 2), (2, 4), (4, 5)]
    """
    n = ds.sizes[dim]
    for name in names:  # dask-backed: follow the frame chunks (one compute per chunk)
        chunks = ds.variables[name].chunks
        if chunks is not None:
            sizes = chunks[ds.variables[name].dims.index(dim)]
            edges = np.concatenate([[0], np.cumsum(sizes)])
            return [(int(a), int(b)) for a, b in zip(edges[:-1], edges[1:], strict=True)]
    per_frame = (
        sum(ds.variables[v].dtype.itemsize * ds.variables[v].size // max(n, 1) for v in names) or 1
    )
    step = max(1, target_bytes // per_frame)
    return [(a, min(a + step, n)) for a in range(0, n, step)]


def iter_frame_blocks(
    ds: xr.Dataset,
    names: Sequence[str],
    *,
    progress: bool | None,
    desc: str,
    target_bytes: int = 64 << 20,
) -> Iterator[tuple[int, xr.Dataset]]:
    """Yield ``(first_frame, block)`` with the variables ``names`` loaded as numpy.

    Lazy and dask-backed Datasets are read block by block (dask: one block per
    frame chunk), so a whole trajectory is never held in memory.
    """
    sub = ds[list(names)]
    bounds = frame_bounds(ds, names, target_bytes)
    bar = None
    if progress_enabled(progress):
        from granxr.options import progress_bar as tqdm

        bar = tqdm(total=ds.sizes["frame"], desc=desc, unit="frame")
    try:
        for start, stop in bounds:
            yield start, sub.isel(frame=slice(start, stop)).compute()
            if bar is not None:
                bar.update(stop - start)
    finally:
        if bar is not None:
            bar.close()


def presence(block: xr.Dataset) -> np.ndarray:
    """Boolean ``(frame, particle)`` mask of the particles that exist (finite x)."""
    return np.isfinite(block["x"].transpose("frame", "particle").values)


def particle_ids(ds: xr.Dataset, block: xr.Dataset) -> np.ndarray:
    """``(frame, particle)`` int64 ids: the ``id`` variable (``align="row"``) or the coordinate."""
    if "id" in block.data_vars:
        return np.asarray(block["id"].transpose("frame", "particle").values, dtype=np.int64)
    ids = np.asarray(ds["particle"].values, dtype=np.int64)
    return np.broadcast_to(ids, (block.sizes["frame"], ids.size))


# ------------------------------------------------------------- vector grouping

_BRACKET = re.compile(r"^(?P<base>.+)\[(?P<i>[123])\]$")


def group_vectors(names: Sequence[str]) -> list[tuple[str, list[str]]]:
    """Group per-particle columns into 3-vectors where all three components exist.

    ``x y z`` -> ``""`` (positions), ``vx vy vz`` -> ``"v"``,
    ``omegax ...`` -> ``"omega"``, ``c_f[1] c_f[2] c_f[3]`` -> ``"c_f"``;
    every other name stays a scalar ``(name, [name])``.

    Examples
    --------
    >>> group_vectors(["type", "x", "y", "z", "vx", "vy", "vz", "c_a[1]", "c_a[2]", "c_a[3]"])
    ... # doctest: +NORMALIZE_WHITESPACE
    [('type', ['type']), ('', ['x', 'y', 'z']), ('v', ['vx', 'vy', 'vz']),
     ('c_a', ['c_a[1]', 'c_a[2]', 'c_a[3]'])]
    """
    present = set(names)
    used: set[str] = set()
    groups: list[tuple[str, list[str]]] = []
    for name in names:
        if name in used:
            continue
        comps = None
        m = _BRACKET.match(name)
        if m:
            base = m["base"]
            cand = [f"{base}[{i}]" for i in (1, 2, 3)]
            if all(c in present for c in cand):
                comps, prefix = cand, base
        elif name[-1:] in "xyz":
            prefix = name[:-1]
            cand = [prefix + c for c in "xyz"]
            if all(c in present for c in cand):
                comps = cand
        if comps is not None and not used.intersection(comps):
            groups.append((prefix, comps))
            used.update(comps)
        else:
            groups.append((name, [name]))
            used.add(name)
    return groups


# -------------------------------------------------------------------- units
# Unit strings are parsed by the one grammar of granxr.units (parse_units); these helpers
# move SI/micro/cgs/nano columns to the units other tools expect (angstrom, ps, kcal/mol).


def unit_dims(units: str) -> tuple[float, tuple[int, int, int]]:
    """``(factor to SI, (L, M, T) exponents)`` of a unit string whose every factor is known.

    Angles (``rad``, ``degree``) and ``mol`` count as dimensionless here (their
    factors are kept). Parsed by :func:`granxr.units.parse_units`.

    Raises
    ------
    ValueError
        If the string is malformed or has a unit granxr does not know.

    Examples
    --------
    >>> unit_dims("m s-1")
    (1.0, (1, 0, -1))
    >>> unit_dims("angstrom/picosecond")[1]
    (1, 0, -1)
    """
    from granxr.units import parse_units

    factor, dims, other = parse_units(units)
    if other:
        raise ValueError(f"unknown unit {other[0]!r} in {units!r}")
    return factor, (dims["L"], dims["M"], dims["T"])


def unit_factor(src: str, dst: str) -> float:
    """Multiplier that converts values in ``src`` units to ``dst`` units.

    Examples
    --------
    >>> round(unit_factor("m s-1", "angstrom/picosecond"), 12)
    0.01
    >>> unit_factor("um us-1", "m s-1")
    1.0
    """
    from granxr.units import round_factor

    f_src, d_src = unit_dims(src)
    f_dst, d_dst = unit_dims(dst)
    if d_src != d_dst:
        raise ValueError(f"cannot convert {src!r} to {dst!r}: different dimensions")
    return round_factor(f_src / f_dst)


def length_time_units(units: str | None, length: str, time: str) -> str | None:
    """Target unit string of ``units`` in the given length/time units, or None when
    ``units`` is not made of length and time only (mass, force... stay as they are).

    Examples
    --------
    >>> length_time_units("m s-1", "angstrom", "picosecond")
    'angstrom picosecond-1'
    >>> length_time_units("kg", "angstrom", "picosecond") is None
    True
    """
    if not units:
        return None
    try:
        _, (el, em, et) = unit_dims(units)
    except ValueError:
        return None
    if em != 0 or (el == 0 and et == 0):
        return None
    parts = []
    for sym, e in ((length, el), (time, et)):
        if e:
            parts.append(sym if e == 1 else f"{sym}{e}")
    return " ".join(parts)


_SI_NAMES = {(1, 1, -2): "N", (2, 1, -2): "J", (-1, 1, -2): "Pa"}


def si_units(units: str, prefer: str | None = None) -> tuple[float, str]:
    """``(factor, SI units string)`` of ``units``; ``prefer`` (e.g. the units a
    variable had before an export) is used as the SI spelling when it matches.

    Examples
    --------
    >>> si_units("nm ps-1")
    (1000.0, 'm s-1')
    >>> si_units("ps-1", prefer="rad s-1")
    (1000000000000.0, 'rad s-1')
    """
    from granxr.units import round_factor

    factor, dims = unit_dims(units)
    factor = round_factor(factor)
    if prefer is not None:
        try:
            f_p, d_p = unit_dims(prefer)
        except ValueError:
            f_p, d_p = None, None
        if d_p == dims and f_p == 1.0:
            return factor, prefer
    if factor == 1.0:
        return 1.0, units
    if dims in _SI_NAMES:
        return factor, _SI_NAMES[dims]
    parts = [
        sym if e == 1 else f"{sym}{e}"
        for sym, e in zip(("kg", "m", "s"), (dims[1], dims[0], dims[2]), strict=True)
        if e
    ]
    return factor, " ".join(parts) or "1"
