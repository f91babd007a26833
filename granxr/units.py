"""The unit systems of granxr and conversion between them.

==================  ======  ======  ======
system              length  time    mass
==================  ======  ======  ======
``si``              m       s       kg
``micro``           um      us      ug
``cgs``             cm      s       g
``nano``            nm      ns      ng
``micro_pygran``    um      s       ug
``nano_pygran``     nm      s       ng
``micro_liggghts``  um      us      pg
``nano_liggghts``   nm      ns      ag
==================  ======  ======  ======

**"micro" and "nano" mean different things in different tools.** granxr's ``micro``
is um/us/ug and ``nano`` nm/ns/ng (time scaled with length, so a velocity in
``um us-1`` has the same number as in ``m s-1``). PyGran's ``units('micro')`` keeps
seconds: um/s/ug (velocities 1e6 times granxr's micro, forces 1e12 times), and its
``nano`` is nm/s/ng; ``micro_pygran`` and ``nano_pygran`` are
those systems, for numbers that match PyGran's. LIGGGHTS' (LAMMPS') ``units micro``
is um/us/**pg** and ``units nano`` nm/ns/**ag** (attograms): granxr's micro and nano
differ from them in mass (by 1e6 and 1e9); ``micro_liggghts`` and ``nano_liggghts`` are
LIGGGHTS' systems. :data:`LIGGGHTS_UNITS` maps a deck's ``units`` style to the system its
output is in; the readers find it in the run's log (``source_units``, see
:func:`granxr.open_trajectory`) and label the values with it.

Conversion works on the UDUNITS ``units`` string of each variable: the string is
split into powers of base units (``"m s-1"`` is length / time, ``"N"`` is
mass length / time²), so derived quantities (force, velocity, angular velocity,
density, stress, energy...) convert consistently.

**A variable without a ``units`` attribute** holds its values in the unit system its own
``attrs["units_system"]`` names, else in its Dataset's ``attrs["units_system"]`` (a
DataArray: its own attrs; SI when neither says). That is the one rule of
:func:`to_units`, the readers and the exporters (:func:`conversion_of`): such a variable
is converted when the column table knows its SI units
(:func:`granxr.conventions.register_column`, by ``units=`` or by ``dimension=``), and
otherwise left as it is, marked with its own ``units_system`` and named in a
:class:`granxr.errors.UnitsWarning`. Everything here is pure: no global state, inputs are
never modified.

Examples
--------
>>> from granxr.units import conversion
>>> conversion("m s-1", "micro")
(1.0, 'um us-1')
>>> conversion("m s-1", "micro_pygran")
(1000000.0, 'um s-1')
>>> conversion("N", "cgs")
(100000.0, 'g cm s-2')
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import TypeVar

import xarray as xr

# the one unit grammar (symbol table, parser); parse_units is public here, _SYMBOLS is the
# one symbol table (extended through granxr.units._SYMBOLS)
from granxr._unit_grammar import _DIMS, _SYMBOLS, _system_part, parse_units  # noqa: F401

__all__ = [
    "DIMENSIONS",
    "LIGGGHTS_UNITS",
    "SYSTEMS",
    "conversion",
    "conversion_of",
    "dimension_units",
    "parse_units",
    "round_factor",
    "to_units",
]


#: system -> base unit symbols and their size in SI
SYSTEMS: dict[str, dict[str, tuple[str, float]]] = {
    "si": {"M": ("kg", 1.0), "L": ("m", 1.0), "T": ("s", 1.0)},
    "micro": {"M": ("ug", 1e-9), "L": ("um", 1e-6), "T": ("us", 1e-6)},
    "cgs": {"M": ("g", 1e-3), "L": ("cm", 1e-2), "T": ("s", 1.0)},
    "nano": {"M": ("ng", 1e-12), "L": ("nm", 1e-9), "T": ("ns", 1e-9)},
    # PyGran's own "micro" and "nano" (pygran_analysis.tools.conversion): seconds kept
    "micro_pygran": {"M": ("ug", 1e-9), "L": ("um", 1e-6), "T": ("s", 1.0)},
    "nano_pygran": {"M": ("ng", 1e-12), "L": ("nm", 1e-9), "T": ("s", 1.0)},
    # LIGGGHTS' (LAMMPS') own "units micro" and "units nano": picograms, attograms
    "micro_liggghts": {"M": ("pg", 1e-15), "L": ("um", 1e-6), "T": ("us", 1e-6)},
    "nano_liggghts": {"M": ("ag", 1e-21), "L": ("nm", 1e-9), "T": ("ns", 1e-9)},
}

#: a LIGGGHTS deck's ``units`` style -> the system of :data:`SYSTEMS` its output is in
#: (``lj``, ``real``, ``metal``, ``electron`` are not physical systems granxr reads)
LIGGGHTS_UNITS: dict[str, str] = {
    "si": "si",
    "cgs": "cgs",
    "micro": "micro_liggghts",
    "nano": "nano_liggghts",
}

#: physical quantity -> its SI units: what ``register_column(name, dimension=...)`` accepts
DIMENSIONS: dict[str, str] = {
    "dimensionless": "1",
    "length": "m",
    "area": "m2",
    "volume": "m3",
    "time": "s",
    "frequency": "s-1",
    "mass": "kg",
    "velocity": "m s-1",
    "acceleration": "m s-2",
    "angular velocity": "rad s-1",
    "force": "N",
    "torque": "N m",
    "energy": "J",
    "power": "W",
    "pressure": "Pa",
    "stress": "Pa",
    "density": "kg m-3",
    "momentum": "kg m s-1",
    "angular momentum": "kg m2 s-1",
    "moment of inertia": "kg m2",
    "temperature": "K",
}

# SI names used when a result has exactly these dimensions
_SI_NAMES = {
    (("L", 1), ("M", 1), ("T", -2)): "N",
    (("L", -1), ("M", 1), ("T", -2)): "Pa",
    (("L", 2), ("M", 1), ("T", -3)): "W",
}


def _check_system(system: str) -> None:
    if system not in SYSTEMS:
        raise ValueError(f"unknown unit system {system!r}; choose from {sorted(SYSTEMS)}")


def round_factor(factor: float) -> float:
    """Drop binary noise from a conversion factor (``1e-6 / 1e-6`` is exactly 1.0).

    Conversion factors are rounded to 15 significant digits, so converting there and
    back returns the same numbers.

    Examples
    --------
    >>> 1e-9 / 1e-12, round_factor(1e-9 / 1e-12)
    (1000.0000000000001, 1000.0)
    """
    return float(f"{factor:.15g}")


def _format(dims: dict[str, int], other: list[str], system: str) -> str:
    base = SYSTEMS[system]
    if system == "si" and not other and dims["rad"] == 0:
        key = tuple(sorted((k, v) for k, v in dims.items() if v))
        if key in _SI_NAMES:
            return _SI_NAMES[key]
    parts = []
    for dim in _DIMS:
        power = dims[dim]
        if power == 0:
            continue
        symbol = "rad" if dim == "rad" else base[dim][0]
        parts.append(symbol if power == 1 else f"{symbol}{power}")
    parts.extend(other)
    return " ".join(parts) if parts else "1"


def conversion(units: str, system: str) -> tuple[float, str]:
    """Factor and new units string to express a quantity in another system.

    Parameters
    ----------
    units : str
        UDUNITS string of the quantity (in any of the four systems).
    system : {"si", "micro", "cgs", "nano"}
        Target system.

    Returns
    -------
    factor : float
        Multiply values by this.
    units : str
        UDUNITS string in the target system (unchanged when it cannot be parsed).

    Examples
    --------
    >>> conversion("kg m-3", "micro")
    (1e-09, 'ug um-3')
    >>> conversion("um", "si")
    (1e-06, 'm')
    >>> conversion("rad s-1", "nano")
    (1e-09, 'rad ns-1')
    """
    _check_system(system)
    parsed = _system_part(units)
    if parsed is None:
        return 1.0, units
    to_si, dims, other = parsed
    if system == "si" and math.isclose(to_si, 1.0, rel_tol=0, abs_tol=0):
        return 1.0, units  # already SI: keep the author's spelling ("N m", "J")
    base = SYSTEMS[system]
    size = 1.0
    for dim in ("M", "L", "T"):
        size *= base[dim][1] ** dims[dim]
    # round away binary noise (1e-6/1e-6 -> 1.0) so a round trip returns the same numbers
    return round_factor(to_si / size), _format(dims, other, system)


def dimension_units(dimension: str) -> str:
    """SI units of a physical quantity named in :data:`DIMENSIONS`.

    Parameters
    ----------
    dimension : str
        A key of :data:`DIMENSIONS` (``"energy"``, ``"force"``, ``"velocity"``...).

    Returns
    -------
    str
        Its UDUNITS string in SI.

    Raises
    ------
    ValueError
        If the quantity is not in :data:`DIMENSIONS` (the message lists them).

    Examples
    --------
    >>> dimension_units("energy"), dimension_units("angular velocity")
    ('J', 'rad s-1')
    >>> conversion(dimension_units("energy"), "micro")
    (1000000000.0, 'ug um2 us-2')
    """
    if dimension not in DIMENSIONS:
        raise ValueError(f"unknown dimension {dimension!r}; choose from {sorted(DIMENSIONS)}")
    return DIMENSIONS[dimension]


def conversion_of(
    name, attrs: Mapping, target: str, system: str = "si", *, kind: str = "f"
) -> tuple[float, dict, str | None]:
    """How one variable converts to ``target``: factor, new attributes, and why not.

    The one rule for what a variable means (module docstring): its ``units``
    attribute; without one, the column table's SI units of ``name`` in the
    system its own ``attrs["units_system"]`` names, else in ``system`` (its
    Dataset's). :func:`to_units`, the particle readers and the exporters all ask here.

    Parameters
    ----------
    name : hashable
        The variable's name (looked up in :mod:`granxr.conventions` when it has no units).
    attrs : mapping
        Its attributes (not modified).
    target : str
        The system to express it in, a key of :data:`SYSTEMS`.
    system : str
        The system of its Dataset (``attrs["units_system"]`` there; SI by default).
    kind : str
        Its dtype kind: integers without units (counts, ids, flags) have nothing to scale.

    Returns
    -------
    factor : float
        Multiply the values by this (1.0 when left as they are).
    attrs : dict
        The attributes after conversion (``units`` in ``target``), or, for a variable
        left as it is, its attributes with its own ``units_system`` recorded.
    why : str or None
        Why it is left as it is (``"no units"``, ``"units '...' not understood"``),
        None when it converts or has nothing to convert.

    Examples
    --------
    >>> conversion_of("x", {"units": "cm"}, "si")
    (0.01, {'units': 'm'}, None)
    >>> conversion_of("vx", {}, "si", "cgs")  # no units: the column's, in the Dataset's system
    (0.01, {'units': 'm s-1'}, None)
    >>> conversion_of("c_thing", {}, "micro", "cgs")
    (1.0, {'units_system': 'cgs'}, 'no units')
    >>> conversion_of("c_thing", {}, "si", "si")
    (1.0, {}, None)
    """
    attrs = dict(attrs)
    own = attrs.get("units_system", system)
    units = attrs.get("units")
    if not isinstance(units, str):
        if kind not in "fc":
            return 1.0, attrs, None  # counts, flags, indices, strings: nothing to scale
        from granxr.conventions import column_info

        known = column_info(str(name)).units
        if known is None or own not in SYSTEMS:
            if own == target:
                return 1.0, attrs, None
            return 1.0, {**attrs, "units_system": own}, "no units"
        units = conversion(known, own)[1]
    if _system_part(units) is None:
        return 1.0, attrs, f"units {units!r} not understood"
    factor, new_units = conversion(units, target)
    attrs.pop("units_system", None)  # the units string says it all now
    attrs["units"] = new_units
    return factor, attrs, None


def _convert_variable(
    var: xr.Variable, target: str, name, system: str
) -> tuple[xr.Variable, str | None]:
    """One variable in ``target`` (:func:`conversion_of`), and why it was left as it is."""
    kind = getattr(var.dtype, "kind", "")
    factor, attrs, why = conversion_of(name, var.attrs, target, system, kind=kind)
    if factor == 1.0:
        out = var.copy(deep=False)
    else:
        data = var.data
        if kind in "iu":
            data = data.astype("float64")
        out = var.copy(deep=False, data=data * factor)
    out.attrs = attrs
    return out, why


def warn_unconverted(problems: Mapping[str, str], who: str, *, stacklevel: int = 3) -> None:
    """Warn (:class:`granxr.errors.UnitsWarning`) that the variables in ``problems``
    (name -> why) were left as they were; ``who`` names the call (``"to_units('cgs')"``,
    ``"units='micro'"``). The one wording for :func:`to_units` and every reader.

    Examples
    --------
    >>> import warnings
    >>> with warnings.catch_warnings(record=True) as caught:
    ...     warnings.simplefilter("always")
    ...     warn_unconverted({"c_ke": "no units"}, "to_units('cgs')")
    >>> "c_ke (no units)" in str(caught[0].message)
    True
    """
    if not problems:
        return
    import warnings

    from granxr.errors import UnitsWarning

    listed = "; ".join(f"{name} ({why})" for name, why in problems.items())
    warnings.warn(
        UnitsWarning(
            f"{who}: {len(problems)} variable(s) left as they were, not converted: {listed}. "
            "Declare a column with granxr.conventions.register_column(name, dimension=...) "
            "or units=..., or set the variable's attrs['units']"
        ),
        stacklevel=stacklevel,
    )


T = TypeVar("T", xr.Dataset, xr.DataArray)


def to_units(obj: T, system: str) -> T:
    """Express a Dataset or DataArray in one of granxr's unit systems.

    Every variable with a ``units`` attribute is scaled and gets the units
    string of the target system; ``attrs["units_system"]`` records the system.
    A float variable without units (a dump column such as ``c_ke``) holds its
    values in its own ``attrs["units_system"]``, else in the object's
    (``obj.attrs["units_system"]``, SI when absent; the one rule of
    :func:`conversion_of`): it is converted when the column table knows its
    units (:func:`granxr.conventions.register_column`, by ``units=`` or
    ``dimension=``), and otherwise left as it is, its own ``units_system``
    recorded, with a :class:`granxr.errors.UnitsWarning` naming it (none when
    it is already in ``system``). Integer and string variables without units
    (counts, ids, flags) are left alone.

    Parameters
    ----------
    obj : xarray.Dataset or xarray.DataArray
        Data with UDUNITS ``units`` attributes (as granxr writes them).
    system : str
        Target unit system, a key of :data:`SYSTEMS`: ``"si"``, ``"micro"``
        (um us ug), ``"cgs"``, ``"nano"`` (nm ns ng), ``"micro_pygran"``
        (um s ug) or ``"nano_pygran"`` (nm s ng).

    Returns
    -------
    same type as ``obj``
        A new object; ``obj`` is not modified. Dask-backed data stays lazy.

    Warns
    -----
    granxr.errors.UnitsWarning
        Naming the float variables left unconverted: no units and no column-table
        entry, or a ``units`` string that cannot be read.

    Examples
    --------
    >>> import granxr
    >>> ds = granxr.testing.make_trajectory(n_particles=3, n_frames=1, seed=0)
    >>> micro = to_units(ds, "micro")
    >>> micro.vx.attrs["units"], micro.attrs["units_system"]
    ('um us-1', 'micro')
    >>> bool(abs(float(micro.x[0, 0]) - 1e6 * float(ds.x[0, 0])) < 1e-6)
    True
    >>> back = to_units(micro, "si")
    >>> bool(abs(back.fx - ds.fx).max() < 1e-15)
    True

    A column without units is named in a warning, or converted once declared:

    >>> import warnings
    >>> ke = ds.assign(c_ke=0.5 * ds.mass * ds.vx**2)
    >>> with warnings.catch_warnings(record=True) as caught:
    ...     warnings.simplefilter("always")
    ...     _ = to_units(ke, "micro")
    >>> type(caught[0].message).__name__, "c_ke (no units)" in str(caught[0].message)
    ('UnitsWarning', True)
    >>> from granxr.conventions import COLUMNS, register_column
    >>> _ = register_column("c_ke", dimension="energy")
    >>> to_units(ke, "micro").c_ke.attrs["units"]
    'ug um2 us-2'
    >>> _ = COLUMNS.pop("c_ke")
    """
    _check_system(system)
    problems: dict = {}
    own = obj.attrs.get("units_system", "si") if isinstance(obj, (xr.Dataset, xr.DataArray)) else ""

    def convert(name, variable):
        out, why = _convert_variable(variable, system, name, own)
        if why is not None:
            problems[str(name)] = why
        return out

    if isinstance(obj, xr.DataArray):
        variable = convert(obj.name, obj.variable)
        coords = {name: convert(name, c.variable) for name, c in obj.coords.items()}
        out = xr.DataArray(variable, coords=coords, name=obj.name)
        if str(obj.name) not in problems:  # else its values are still in its own system
            out.attrs["units_system"] = system
        warn_unconverted(problems, f"to_units({system!r})")
        return out
    if not isinstance(obj, xr.Dataset):
        raise TypeError(
            f"to_units expects an xarray Dataset or DataArray, not {type(obj).__name__}"
        )
    coords = {name: convert(name, obj[name].variable) for name in obj.coords}
    data_vars = {name: convert(name, obj[name].variable) for name in obj.data_vars}
    out = obj.assign_coords(coords).assign(data_vars)
    out.attrs = {**obj.attrs, "units_system": system}
    warn_unconverted(problems, f"to_units({system!r})")
    return out
