"""The one builder of particle Datasets (DESIGN §2.1), shared by every particle reader.

The dump backend (:mod:`granxr.io.backend`), the VTK series reader
(:mod:`granxr.io.vtk.particles`) and the H5MD reader for files of other programs
(:mod:`granxr.io.export.h5md_read`) each find their per-frame arrays (lazy
``(frame, particle)`` arrays in SI, ids, timesteps, counts, box) and hand them to
:func:`particle_dataset`, which makes the Dataset: the ``particle``, ``frame``,
``timestep``, ``natoms``, ``spatial`` (and ``tilt``) coordinates, ``time`` from
``dt`` or the LIGGGHTS log, ``box_lo``/``box_hi``/``box_tilt``, the variable
attributes of :mod:`granxr.conventions`, the CF ``_FillValue`` of integer
variables, the unit conversion (lazy: values are scaled when read) and the
global attributes. :func:`check_options` and :func:`select_columns` are the
checks of ``units``, ``align`` and ``columns`` that every reader makes the same way.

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

__all__ = ["particle_dataset", "check_options", "select_columns", "timestep_near"]

ALIGNS = ("id", "row")


def check_options(units: str, align: str) -> None:
    """Refuse an unknown unit system or alignment (``ValueError``), as every reader does.

    Examples
    --------
    >>> check_options("si", "id")
    >>> check_options("si", "rows")
    Traceback (most recent call last):
    ...
    ValueError: align must be 'id' or 'row', not 'rows'
    """
    from granxr.units import SYSTEMS

    if align not in ALIGNS:
        raise ValueError(f"align must be 'id' or 'row', not {align!r}")
    if units not in SYSTEMS:
        raise ValueError(f"unknown unit system {units!r}; choose from {sorted(SYSTEMS)}")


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


def timestep_near(files: Sequence[str]) -> float | None:
    """The timestep size from the run's log beside the files or one folder up.

    ``log.liggghts`` and ``log.lammps`` are looked for first; otherwise the log is found by
    content (:func:`granxr.io.sniff.sniff`) among the other files of those two folders, names
    with ``log`` in them first, at most :data:`LOG_SEARCH_FILES` files per folder, so a run
    logged with ``-log run.txt`` (or its screen saved as ``liggghts.out``) still gives time.
    A log that cannot be read gives no time (None), as a missing one does.

    Examples
    --------
    >>> import tempfile
    >>> timestep_near([tempfile.mkdtemp() + "/dump.x"]) is None
    True
    """
    from granxr.io.log import timestep_from_log
    from granxr.io.sniff import sniff

    def dt_of(log: str) -> float | None:
        try:
            dt = timestep_from_log(log)
        except Exception:  # a log we cannot read just gives no time
            return None
        return float(dt) if dt else None

    inputs = {os.path.abspath(f) for f in files}
    folder = os.path.dirname(os.path.abspath(files[0]))
    folders = (folder, os.path.dirname(folder))
    for candidate in folders:
        for name in ("log.liggghts", "log.lammps"):
            log = os.path.join(candidate, name)
            if os.path.isfile(log) and (dt := dt_of(log)):
                return dt
    for candidate in folders:
        try:
            names = sorted(os.listdir(candidate), key=lambda n: ("log" not in n.lower(), n))
        except OSError:
            continue
        for name in names[:LOG_SEARCH_FILES]:
            path = os.path.join(candidate, name)
            if path in inputs or not os.path.isfile(path):
                continue
            if sniff(path).kind == "log" and (dt := dt_of(path)):
                return dt
    return None


#: Files per folder that :func:`timestep_near` sniffs for a log by content (bounded, so a
#: folder of many dump files costs little).
LOG_SEARCH_FILES = 64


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


def _variable(name: str, data, units: str, extra: Mapping | None) -> xr.Variable:
    """One ``(frame, particle)`` variable in ``units``: attrs, fill and (lazy) conversion."""
    from granxr.units import conversion

    dtype = np.dtype(data.dtype)
    attrs = variable_attrs(name)
    factor = 1.0
    if "units" in attrs:
        factor, attrs["units"] = conversion(attrs["units"], units)
    if dtype.kind in "iu":
        factor = 1.0  # counts, flags and ids have no unit to convert
        attrs.setdefault("comment", f"absent particles hold the fill value {INT_FILL}")
    attrs.update(extra or {})
    if isinstance(data, np.ndarray):
        values = data * factor if factor != 1.0 else data
        array = values.astype(dtype, copy=False)
    else:
        array = indexing.LazilyIndexedArray(data if factor == 1.0 else ScaledArray(data, factor))
    encoding = {"preferred_chunks": {"frame": 1}}
    if dtype.kind in "iu":
        encoding["_FillValue"] = INT_FILL
    return xr.Variable(("frame", "particle"), array, attrs, encoding)


def particle_dataset(
    variables: Mapping[str, BackendArray | np.ndarray],
    *,
    particle: np.ndarray,
    align: str,
    timesteps: np.ndarray,
    natoms: np.ndarray,
    box_lo: np.ndarray,
    box_hi: np.ndarray,
    box_tilt: np.ndarray | None = None,
    units: str = "si",
    dt: float | None = None,
    files: Sequence[str],
    format: str,
    boundary: str = "",
    label: str | None = None,
    extra_attrs: Mapping[str, Mapping[str, str]] | None = None,
) -> xr.Dataset:
    """Build a particles Dataset (DESIGN §2.1) from per-frame arrays in SI.

    Parameters
    ----------
    variables : mapping
        Variable name -> ``(frame, particle)`` array in SI: a lazy
        :class:`xarray.backends.BackendArray` (read when indexed) or a numpy
        array. Integer arrays hold :data:`granxr.conventions.INT_FILL` for
        absent particles, float arrays NaN.
    particle : numpy.ndarray
        The ``particle`` coordinate: sorted atom ids (``align="id"``) or rows.
    align : {"id", "row"}
        Only names the ``particle`` coordinate (``long_name``).
    timesteps, natoms : numpy.ndarray
        Per frame: the LIGGGHTS timestep and the number of atoms.
    box_lo, box_hi : numpy.ndarray
        ``(frame, 3)`` box bounds in m (NaN when unknown).
    box_tilt : numpy.ndarray, optional
        ``(frame, 3)`` tilt factors xy, xz, yz in m (triclinic boxes only).
    units : {"si", "micro", "cgs", "nano"}
        Unit system of the result; float variables with units are scaled when read.
    dt : float, optional
        Timestep size in seconds; default: from a LIGGGHTS log near ``files``
        (:func:`timestep_near`). Gives the ``time`` coordinate when known.
    files : sequence of str
        The files read (attribute ``source``).
    format : str
        Attribute ``format`` (``"liggghts-dump"``, ``"vtk-legacy"``, ...).
    boundary : str
        Attribute ``boundary`` (``"pp pp fm"``).
    label : str, optional
        Attribute ``label`` (a dump's ``ITEM:`` label), when there is one.
    extra_attrs : mapping, optional
        Variable name -> attributes added to those of :mod:`granxr.conventions`.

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
    """
    from granxr.units import conversion

    extra_attrs = extra_attrs or {}
    data_vars = {
        name: _variable(name, data, units, extra_attrs.get(name))
        for name, data in variables.items()
    }
    length_factor, length_units = conversion("m", units)
    lo = np.asarray(box_lo, float) * length_factor
    hi = np.asarray(box_hi, float) * length_factor
    data_vars["box_lo"] = xr.Variable(
        ("frame", "spatial"), lo, {"units": length_units, "long_name": "box lower bound"}
    )
    data_vars["box_hi"] = xr.Variable(
        ("frame", "spatial"), hi, {"units": length_units, "long_name": "box upper bound"}
    )
    long_name = "LIGGGHTS atom id" if align == "id" else "row in frame"
    timesteps = np.asarray(timesteps).astype(np.int64)
    coords = {
        "particle": (
            "particle",
            np.asarray(particle).astype(np.int64),
            {"cf_role": "trajectory_id", "long_name": long_name},
        ),
        "frame": ("frame", np.arange(timesteps.size)),
        "timestep": ("frame", timesteps, {"long_name": "LIGGGHTS timestep"}),
        "natoms": ("frame", np.asarray(natoms).astype(np.int64), {"long_name": "atoms in frame"}),
        "spatial": ("spatial", np.array(["x", "y", "z"])),
    }
    if dt is None:
        dt = timestep_near(files)
    if dt is not None:
        time_factor, time_units = conversion("s", units)
        coords["time"] = (
            "frame",
            timesteps * float(dt) * time_factor,
            {"units": time_units, "long_name": "simulation time"},
        )
    if box_tilt is not None:
        data_vars["box_tilt"] = xr.Variable(
            ("frame", "tilt"),
            np.asarray(box_tilt, float) * length_factor,
            {"units": length_units, "long_name": "box tilt factors"},
        )
        coords["tilt"] = ("tilt", np.array(["xy", "xz", "yz"]))
    attrs = {
        "source": ", ".join(dict.fromkeys(os.fspath(f) for f in files)),
        "format": format,
        "units_system": units,
        "boundary": boundary,
        "Conventions": "CF-1.11",
        "featureType": "trajectory",
    }
    if label:
        attrs["label"] = label
    return xr.Dataset(data_vars, coords=coords, attrs=attrs)
