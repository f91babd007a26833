"""The one builder of particle Datasets (DESIGN §2.1), shared by every particle reader.

Every particle reader finds its per-frame arrays and hands them to
:func:`particle_dataset`: the dump backend (:mod:`granxr.io.backend`), the VTK
series reader (:mod:`granxr.io.vtk.particles`), the H5MD reader
(:mod:`granxr.io.export.h5md_read`) and the CF NetCDF reader
(:mod:`granxr.io.export.netcdf_read`). The arrays are lazy ``(frame, particle)``
arrays (or numpy), with ids, timesteps, counts, the box per frame and, for saved
files, the stored times and attributes. :func:`particle_dataset` makes the
Dataset: the ``particle``, ``frame``, ``timestep``, ``natoms``, ``spatial`` (and
``tilt``) coordinates, ``time`` (from ``dt``, the stored times or the LIGGGHTS
log), ``box_lo``/``box_hi``/``box_tilt``, the variable attributes (those of
:mod:`granxr.conventions`, or a saved file's own), the CF ``_FillValue`` of
integer variables, the unit conversion (lazy: values are scaled when read), the
global attributes and the dask chunks. :func:`check_options`,
:func:`select_columns` and :func:`saved_alignment` are the checks of ``units``,
``align`` and ``columns`` that every reader makes the same way.

Examples
--------
>>> import numpy as np
>>> x = np.array([[0.001, np.nan], [0.002, 0.003]])
>>> ds = particle_dataset(
...     {"x": x}, particle=np.array([1, 2]), align="id", timesteps=np.array([0, 10]),
...     natoms=np.array([1, 2]), box_lo=np.zeros((2, 3)), box_hi=np.ones((2, 3)),
...     units="micro", dt=1e-4, files=["mem"], format="example")
>>> ds.x.values.tolist()[1], ds.x.attrs["units"], ds.time.values.tolist()
([2000.0, 3000.0], 'um', [0.0, 1000.0])
"""

from __future__ import annotations

import os
from collections.abc import Iterable, Mapping, Sequence

import numpy as np
import xarray as xr
from xarray.backends import BackendArray
from xarray.core import indexing

from granxr.conventions import INT_FILL, variable_attrs
from granxr.io.run_logs import (  # re-exported: the readers' one rule for the run's files
    LogSearch,
    in_run_units,
    source_units_near,
    timestep_near,
)

__all__ = [
    "particle_dataset",
    "check_options",
    "select_columns",
    "saved_alignment",
    "source_units_near",
    "in_run_units",
    "timestep_near",
]

ALIGNS = ("id", "row")


def check_options(units: str, align: str, source_units: str | None = None) -> None:
    """Refuse an unknown unit system, alignment or ``source_units`` style (``ValueError``),
    as every reader does.

    Examples
    --------
    >>> check_options("si", "id", source_units="cgs")
    >>> check_options("si", "rows")
    Traceback (most recent call last):
    ...
    ValueError: align must be 'id' or 'row', not 'rows'
    """
    from granxr.units import LIGGGHTS_UNITS, SYSTEMS

    if align not in ALIGNS:
        raise ValueError(f"align must be 'id' or 'row', not {align!r}")
    if units not in SYSTEMS:
        raise ValueError(f"unknown unit system {units!r}; choose from {sorted(SYSTEMS)}")
    if source_units is not None and source_units not in LIGGGHTS_UNITS:
        raise ValueError(
            f"source_units must be the LIGGGHTS 'units' style of the run, one of "
            f"{sorted(LIGGGHTS_UNITS)}, not {source_units!r}"
        )


def select_columns(
    available: Sequence[str],
    columns: Iterable[str] | None,
    *,
    align: str,
    where: str,
    drop: Iterable[str] = (),
) -> list[str]:
    """The variables to make: ``columns`` (all by default) checked against ``available``.

    ``id`` is the ``particle`` coordinate with ``align="id"`` (never a variable)
    and, with ``align="row"``, always the first variable when the file has ids.

    Raises
    ------
    KeyError
        A column in ``columns`` is not in ``available``; the message names ``where``.

    Examples
    --------
    >>> select_columns(["id", "type", "x"], ["x"], align="row", where="f.dump")
    ['id', 'x']
    >>> select_columns(["id", "type", "x"], None, align="id", where="f.dump")
    ['type', 'x']
    """
    available = list(dict.fromkeys(available))
    if columns is None:
        names = list(available)
    else:
        columns = list(columns)
        missing = [c for c in columns if c not in available and not (c == "id" and align == "id")]
        if missing:
            raise KeyError(f"columns {missing} are not in {where} (columns: {' '.join(available)})")
        names = list(dict.fromkeys(columns))
    drop = set(drop)
    names = [n for n in names if n not in drop and not (n == "id" and align == "id")]
    if align == "row" and "id" in available and "id" not in names and "id" not in drop:
        names.insert(0, "id")
    return names


def saved_alignment(path, has_id_variable: bool, align: str | None) -> str:
    """The alignment a saved file (NetCDF, H5MD) holds; another one is refused.

    A file with an ``id`` variable was written with ``align="row"``, one without
    with ``align="id"``. granxr does not re-align saved files.

    Raises
    ------
    ValueError
        ``align`` is not None and not the file's alignment; the message names ``path``.

    Examples
    --------
    >>> saved_alignment("t.nc", False, None)
    'id'
    >>> saved_alignment("t.nc", False, "row")
    Traceback (most recent call last):
    ...
    ValueError: t.nc: the file holds particles aligned by 'id' (particle is the atom id); \
granxr does not re-align saved files: open it with align='id'
    """
    written = "row" if has_id_variable else "id"
    if align is not None and align != written:
        raise ValueError(
            f"{os.fspath(path)}: the file holds particles aligned by {written!r} "
            f"({'id is a variable' if written == 'row' else 'particle is the atom id'}); "
            f"granxr does not re-align saved files: open it with align={written!r}"
        )
    return written


class ScaledArray(BackendArray):
    """A lazy array multiplied by a unit factor when read (picklable, keeps its dtype)."""

    def __init__(self, array: BackendArray, factor: float):
        self.array = array
        self.factor = float(factor)
        self.shape = tuple(array.shape)
        self.dtype = np.dtype(array.dtype)

    def __getitem__(self, key: indexing.ExplicitIndexer) -> np.ndarray:
        values = np.asarray(self.array[key])
        return (values * self.factor).astype(self.dtype, copy=False)


def _in_units(attrs: dict, units: str | None) -> float:
    """Express ``attrs["units"]`` (the units the values are in) in ``units``; the factor."""
    from granxr.units import conversion

    if units is None or not isinstance(attrs.get("units"), str):
        return 1.0
    factor, attrs["units"] = conversion(attrs["units"], units)
    return factor


def _scaled(values, factor: float) -> np.ndarray:
    """A copy of small per-frame values (box, time) times ``factor`` (dtype kept if float)."""
    values = np.array(values, dtype=None if np.asarray(values).dtype.kind == "f" else float)
    return values * factor if factor != 1.0 else values


def _var(dims, values, attrs=None, encoding=None) -> xr.Variable:
    """A Variable of an ndarray or a lazily indexed array, built on xarray's fast path.

    xarray's general path tests every new Variable for a masked dask array, which
    imports ``dask.array`` (and scipy.sparse): ~0.45 s of a fresh process that only
    reads a dump. Our values are never masked, object or datetime arrays.
    """
    if not isinstance(values, indexing.LazilyIndexedArray):
        values = np.asarray(values)
    return xr.Variable(dims, values, attrs, encoding, fastpath=True)


def _integers(values) -> np.ndarray:
    """Integer coordinate values (ids, steps, counts): their own integer dtype, else int64."""
    values = np.asarray(values)
    return values if values.dtype.kind in "iu" else values.astype(np.int64)


def _variable(
    name: str,
    data,
    units: str | None,
    stored: Mapping | None,
    extra: Mapping | None,
    fill,
    source: str,
    plain: str,
) -> tuple[xr.Variable, str | None]:
    """One ``(frame, particle)`` variable in ``units``: attrs, fill and (lazy) conversion,
    and why it was left as read (None when it was converted or has nothing to convert).

    A column of a LIGGGHTS file is labelled with its units in ``source`` (the run's
    system); a variable without units is in ``plain`` (:func:`granxr.units.conversion_of`).
    """
    from granxr.units import conversion, conversion_of

    dtype = np.dtype(data.dtype)
    if stored is not None:  # a saved file's own attributes, exactly
        attrs = dict(stored)
    else:
        attrs = dict(variable_attrs(name))
        if source != "si" and isinstance(attrs.get("units"), str):
            attrs["units"] = conversion(attrs["units"], source)[1]  # what the run wrote
        attrs.update(extra or {})
        if dtype.kind in "iu":
            attrs.setdefault("comment", f"absent particles hold the fill value {fill}")
    why, factor = None, 1.0
    if dtype.kind == "f" and units is not None:  # counts, flags, ids, labels: no unit
        factor, attrs, why = conversion_of(name, attrs, units, plain)
    if isinstance(data, np.ndarray):
        values = data * factor if factor != 1.0 else data
        array = values.astype(dtype, copy=False)
    else:
        array = indexing.LazilyIndexedArray(data if factor == 1.0 else ScaledArray(data, factor))
    encoding = {"preferred_chunks": {"frame": 1}}
    if dtype.kind in "iu":
        encoding["_FillValue"] = fill
    return _var(("frame", "particle"), array, attrs, encoding), why


def particle_dataset(
    variables: Mapping[str, BackendArray | np.ndarray],
    *,
    particle: np.ndarray,
    align: str,
    timesteps: np.ndarray,
    natoms: np.ndarray | None,
    box_lo: np.ndarray | None,
    box_hi: np.ndarray | None,
    box_tilt: np.ndarray | None = None,
    units: str | None = "si",
    dt: float | None = None,
    files: Sequence[str],
    format: str,
    boundary: str = "",
    label: str | None = None,
    extra_attrs: Mapping[str, Mapping[str, str]] | None = None,
    time: np.ndarray | None = None,
    frame: np.ndarray | None = None,
    var_attrs: Mapping[str, Mapping] | None = None,
    fills: Mapping[str, int] | None = None,
    global_attrs: Mapping | None = None,
    order: Sequence[str] | None = None,
    others: xr.Dataset | None = None,
    chunks: Mapping[str, int] | int | str | None = None,
    log: bool = True,
    source_units: str | None = None,
) -> xr.Dataset:
    """Build a particles Dataset (DESIGN §2.1) from per-frame arrays.

    Every value handed in is in the units its attributes name: the units of
    :mod:`granxr.conventions` in the run's system (:func:`source_units_near`) for
    the variables of a dump or VTK file, a saved file's own units where
    ``var_attrs`` gives them. The result is in ``units``.

    Parameters
    ----------
    variables : mapping
        Variable name -> ``(frame, particle)`` array: a lazy
        :class:`xarray.backends.BackendArray` (read when indexed) or a numpy
        array. Integer arrays hold their fill (``fills``, default
        :data:`granxr.conventions.INT_FILL`) for absent particles, float arrays NaN.
    particle : numpy.ndarray
        The ``particle`` coordinate: sorted atom ids (``align="id"``) or rows.
    align : {"id", "row"}
        Only names the ``particle`` coordinate (``long_name``).
    timesteps : numpy.ndarray
        The LIGGGHTS timestep of each frame.
    natoms : numpy.ndarray or None
        The number of atoms of each frame (None: a saved file without counts).
    box_lo, box_hi : numpy.ndarray or None
        ``(frame, 3)`` box bounds, in m unless ``var_attrs`` names their units
        (NaN when unknown; None: a saved file without a box).
    box_tilt : numpy.ndarray, optional
        ``(frame, 3)`` tilt factors xy, xz, yz (triclinic boxes only).
    units : {"si", "micro", "cgs", "nano"} or None
        Unit system of the result; float variables with units are scaled when
        read. None keeps the units the values are in.
    dt : float, optional
        Timestep size in seconds: ``time = timestep * dt``. It wins over ``time``.
    files : sequence of str
        The files read (attribute ``source``; where the log is looked for).
    format : str
        Attribute ``format`` (``"liggghts-dump"``, ``"vtk-legacy"``, ...).
    boundary : str
        Attribute ``boundary`` (``"pp pp fm"``).
    label : str, optional
        Attribute ``label`` (a dump's ``ITEM:`` label), when there is one.
    extra_attrs : mapping, optional
        Variable name -> attributes added to those of :mod:`granxr.conventions`
        (a ``units`` entry names the units the values are in).
    time : numpy.ndarray, optional
        Stored time of each frame (in s, or the units ``var_attrs["time"]`` names).
    frame : numpy.ndarray, optional
        Stored ``frame`` coordinate (default ``0 .. F-1``).
    var_attrs : mapping, optional
        Name -> attributes of a variable or coordinate exactly as a saved file
        stores them; they replace the attributes the builder would make.
    fills : mapping, optional
        Name -> fill value of an integer variable (default ``INT_FILL``).
    global_attrs : mapping, optional
        A saved file's global attributes, kept instead of those made from
        ``files``, ``format``, ``boundary`` and ``label`` (``units_system``
        becomes ``units``).
    order : sequence of str, optional
        Order of the variables and coordinates (a saved file's).
    others : xarray.Dataset, optional
        Variables of a saved file the builder does not make (per-frame
        observables, per-particle constants), kept as stored (in ``units``).
    chunks : mapping, int or "auto", optional
        Dask chunks of the result (None: lazily indexed, not dask).
    log : bool
        The files are a LIGGGHTS run's own output: find its unit system
        (:func:`source_units_near`) and, with neither ``dt`` nor ``time``, its
        timestep size (:func:`timestep_near`) in its log. Saved files pass False:
        their units and time are what they store.
    source_units : {"si", "cgs", "micro", "nano"}, optional
        The LIGGGHTS ``units`` style of the run (checked against its log); only
        with ``log=True``.

    Returns
    -------
    xarray.Dataset

    Examples
    --------
    >>> import numpy as np
    >>> types = np.array([[1, INT_FILL]], np.int32)
    >>> ds = particle_dataset({"type": types}, particle=np.array([4, 7]), align="id",
    ...     timesteps=np.array([5]), natoms=np.array([1]), box_lo=np.zeros((1, 3)),
    ...     box_hi=np.ones((1, 3)), files=["mem"], format="example")
    >>> ds.type.encoding["_FillValue"] == INT_FILL, "time" in ds.coords
    (True, False)

    A saved file's own attributes and times, in its units (here micrometres):

    >>> x = np.array([[1.5, 4.0]])
    >>> ds = particle_dataset({"x": x}, particle=np.array([4, 7]), align="id",
    ...     timesteps=np.array([5]), natoms=None, box_lo=None, box_hi=None,
    ...     time=np.array([2.0]), var_attrs={"x": {"units": "um"}, "time": {"units": "us"}},
    ...     files=["t.nc"], format="netcdf", log=False)
    >>> ds.x.values.tolist(), ds.x.attrs, ds.time.values.tolist(), ds.time.attrs["units"]
    ([[1.5e-06, 4e-06]], {'units': 'm'}, [2e-06], 's')
    """
    from granxr.units import LIGGGHTS_UNITS, conversion

    var_attrs = var_attrs or {}
    extra_attrs = extra_attrs or {}
    fills = fills or {}
    style = origin = None
    logs = LogSearch(files) if log else None  # units and timestep: each candidate read once
    if log:  # a run's own files: the system LIGGGHTS wrote them in
        style, origin = source_units_near(files, source_units, logs=logs)
    elif source_units is not None:
        from granxr.errors import UnitsError

        raise UnitsError(
            f"{files[0]}: source_units= is for LIGGGHTS output; a saved file ({format}) "
            "carries its own units"
        )
    source = LIGGGHTS_UNITS[style] if style else "si"
    # the system of variables without units: a saved file's, else the run's
    plain = source if global_attrs is None else global_attrs.get("units_system", "si")
    length = conversion("m", source)[1]

    def made(name: str, default: dict) -> tuple[float, dict]:
        """Attributes of a variable the builder makes (stored ones win), and its factor."""
        attrs = dict(var_attrs[name]) if name in var_attrs else dict(default)
        return _in_units(attrs, units), attrs

    data_vars, problems = {}, {}
    for name, data in variables.items():
        fill = fills.get(name, INT_FILL)
        data_vars[name], why = _variable(
            name, data, units, var_attrs.get(name), extra_attrs.get(name), fill, source, plain
        )
        if why is not None:
            problems[name] = why
    if problems:
        from granxr.units import warn_unconverted

        warn_unconverted(problems, f"units={units!r}")
    coords: dict = {}
    if box_lo is not None and box_hi is not None:
        for name, values, text in (
            ("box_lo", box_lo, "box lower bound"),
            ("box_hi", box_hi, "box upper bound"),
        ):
            factor, attrs = made(name, {"units": length, "long_name": text})
            data_vars[name] = _var(("frame", "spatial"), _scaled(values, factor), attrs)
    if (box_lo is not None and box_hi is not None) or "spatial" in var_attrs:  # or stored
        coords["spatial"] = _var("spatial", np.array(["x", "y", "z"]), made("spatial", {})[1])
    if box_tilt is not None:
        factor, attrs = made("box_tilt", {"units": length, "long_name": "box tilt factors"})
        data_vars["box_tilt"] = _var(("frame", "tilt"), _scaled(box_tilt, factor), attrs)
    if box_tilt is not None or "tilt" in var_attrs:
        coords["tilt"] = _var("tilt", np.array(["xy", "xz", "yz"]), made("tilt", {})[1])
    long_name = "LIGGGHTS atom id" if align == "id" else "row in frame"
    timesteps = _integers(timesteps)
    coords["particle"] = _var(
        "particle",
        _integers(particle),
        made("particle", {"cf_role": "trajectory_id", "long_name": long_name})[1],
    )
    frames = np.arange(timesteps.size) if frame is None else np.asarray(frame)
    coords["frame"] = _var("frame", frames, made("frame", {})[1])
    coords["timestep"] = _var(
        "frame",
        timesteps,
        made("timestep", {"long_name": "LIGGGHTS timestep"})[1],
    )
    if natoms is not None:
        coords["natoms"] = _var(
            "frame",
            _integers(natoms),
            made("natoms", {"long_name": "atoms in frame"})[1],
        )
    dt_units = "s"  # dt= is in seconds; the log's timestep in the run's time unit
    if dt is None and time is None and log:
        dt = timestep_near(files, logs=logs)
        dt_units = conversion("s", source)[1]
    if dt is not None:
        time_factor, time_units = conversion(dt_units, units) if units else (1.0, dt_units)
        coords["time"] = _var(
            "frame",
            timesteps * float(dt) * time_factor,
            {"units": time_units, "long_name": "simulation time"},
        )
    elif time is not None:
        factor, attrs = made("time", {"units": "s", "long_name": "simulation time"})
        coords["time"] = _var("frame", _scaled(time, factor), attrs)
    if others is not None:
        if units is not None:
            from granxr.units import to_units

            others = to_units(others.assign_attrs(units_system=plain), units)
        for name, var in others.variables.items():
            (coords if name in others.coords else data_vars)[name] = var
    if global_attrs is not None:
        attrs = dict(global_attrs)
        if units is not None:
            attrs["units_system"] = units
    else:
        attrs = {
            "source": ", ".join(dict.fromkeys(os.fspath(f) for f in files)),
            "format": format,
            "units_system": units,
            "boundary": boundary,
            "Conventions": "CF-1.11",
            "featureType": "trajectory",
        }
        if units is None:  # the file's own units, whatever they are
            del attrs["units_system"]
        if style is not None:
            attrs["source_units"] = style
            attrs["source_units_from"] = origin
        if label:
            attrs["label"] = label
    if order:
        rank = {name: k for k, name in enumerate(order)}
        data_vars = dict(sorted(data_vars.items(), key=lambda kv: rank.get(kv[0], len(rank))))
        coords = dict(sorted(coords.items(), key=lambda kv: rank.get(kv[0], len(rank))))
    ds = xr.Dataset(data_vars, coords=coords, attrs=attrs)
    if chunks is not None:
        ds = ds.chunk(dict(chunks) if isinstance(chunks, Mapping) else chunks)
    return ds
