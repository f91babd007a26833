"""The four unit systems of granxr and conversion between them.

=========  ======  ======  ======
system     length  time    mass
=========  ======  ======  ======
``si``     m       s       kg
``micro``  um      us      ug
``cgs``    cm      s       g
``nano``   nm      ns      ng
=========  ======  ======  ======

Conversion works on the UDUNITS ``units`` string of each variable: the string is
split into powers of base units (``"m s-1"`` is length / time, ``"N"`` is
mass length / time²), so derived quantities (force, velocity, angular velocity,
density, stress, energy...) convert consistently. Everything here is pure: no
global state, inputs are never modified.

Examples
--------
>>> from granxr.units import conversion
>>> conversion("m s-1", "micro")
(1.0, 'um us-1')
>>> conversion("N", "cgs")
(100000.0, 'g cm s-2')
"""

from __future__ import annotations

import math
import re
from typing import TypeVar

import xarray as xr

__all__ = ["SYSTEMS", "conversion", "to_units"]

# base dimensions tracked: mass, length, angle (kept so 'rad s-1' stays readable), time
_DIMS = ("M", "L", "rad", "T")

# symbol -> (factor to SI, {dimension: power}); dimensionless and unknown-to-us
# units (A, C, K, ...) are carried through unchanged as "other" tokens.
_SYMBOLS: dict[str, tuple[float, dict[str, int]]] = {
    "m": (1.0, {"L": 1}),
    "cm": (1e-2, {"L": 1}),
    "mm": (1e-3, {"L": 1}),
    "um": (1e-6, {"L": 1}),
    "nm": (1e-9, {"L": 1}),
    "s": (1.0, {"T": 1}),
    "ms": (1e-3, {"T": 1}),
    "us": (1e-6, {"T": 1}),
    "ns": (1e-9, {"T": 1}),
    "kg": (1.0, {"M": 1}),
    "g": (1e-3, {"M": 1}),
    "mg": (1e-6, {"M": 1}),
    "ug": (1e-9, {"M": 1}),
    "ng": (1e-12, {"M": 1}),
    "N": (1.0, {"M": 1, "L": 1, "T": -2}),
    "dyn": (1e-5, {"M": 1, "L": 1, "T": -2}),
    "Pa": (1.0, {"M": 1, "L": -1, "T": -2}),
    "J": (1.0, {"M": 1, "L": 2, "T": -2}),
    "W": (1.0, {"M": 1, "L": 2, "T": -3}),
    "rad": (1.0, {"rad": 1}),
}

#: system -> base unit symbols and their size in SI
SYSTEMS: dict[str, dict[str, tuple[str, float]]] = {
    "si": {"M": ("kg", 1.0), "L": ("m", 1.0), "T": ("s", 1.0)},
    "micro": {"M": ("ug", 1e-9), "L": ("um", 1e-6), "T": ("us", 1e-6)},
    "cgs": {"M": ("g", 1e-3), "L": ("cm", 1e-2), "T": ("s", 1.0)},
    "nano": {"M": ("ng", 1e-12), "L": ("nm", 1e-9), "T": ("ns", 1e-9)},
}

# SI names used when a result has exactly these dimensions
_SI_NAMES = {
    (("L", 1), ("M", 1), ("T", -2)): "N",
    (("L", -1), ("M", 1), ("T", -2)): "Pa",
    (("L", 2), ("M", 1), ("T", -3)): "W",
}

_TOKEN = re.compile(r"^([A-Za-z]+)(-?\d+)?$")


def _check_system(system: str) -> None:
    if system not in SYSTEMS:
        raise ValueError(f"unknown unit system {system!r}; choose from {sorted(SYSTEMS)}")


def _parse(units: str) -> tuple[float, dict[str, int], list[str]] | None:
    """Split a UDUNITS product string into (factor to SI, dimensions, other tokens)."""
    factor, dims, other = 1.0, dict.fromkeys(_DIMS, 0), []
    for token in units.split():
        if token == "1":
            continue
        match = _TOKEN.match(token)
        if match is None:
            return None
        symbol, power = match.group(1), int(match.group(2) or 1)
        if symbol not in _SYMBOLS:
            other.append(token)
            continue
        f, d = _SYMBOLS[symbol]
        factor *= f**power
        for k, v in d.items():
            dims[k] += v * power
    return factor, dims, other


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
    parsed = _parse(units)
    if parsed is None:
        return 1.0, units
    to_si, dims, other = parsed
    if system == "si" and math.isclose(to_si, 1.0, rel_tol=0, abs_tol=0):
        return 1.0, units  # already SI: keep the author's spelling ("N m", "J")
    base = SYSTEMS[system]
    size = 1.0
    for dim in ("M", "L", "T"):
        size *= base[dim][1] ** dims[dim]
    factor = to_si / size
    # round away binary noise (1e-6/1e-6 -> 1.0) so a round trip returns the same numbers
    factor = float(f"{factor:.15g}")
    return factor, _format(dims, other, system)


def _convert_variable(var: xr.Variable, system: str) -> xr.Variable:
    units = var.attrs.get("units")
    if not isinstance(units, str):
        return var
    factor, new_units = conversion(units, system)
    if factor == 1.0:
        out = var.copy(deep=False)
    else:
        data = var.data
        if getattr(var.dtype, "kind", "f") in "iu":
            data = data.astype("float64")
        out = var.copy(deep=False, data=data * factor)
    out.attrs = {**var.attrs, "units": new_units}
    return out


T = TypeVar("T", xr.Dataset, xr.DataArray)


def to_units(obj: T, system: str) -> T:
    """Express a Dataset or DataArray in one of the four unit systems.

    Every variable with a ``units`` attribute is scaled and gets the units
    string of the target system; ``attrs["units_system"]`` records the system.
    Variables without units (unknown dump columns) are left alone.

    Parameters
    ----------
    obj : xarray.Dataset or xarray.DataArray
        Data with UDUNITS ``units`` attributes (as granxr writes them).
    system : {"si", "micro", "cgs", "nano"}
        Target unit system.

    Returns
    -------
    same type as ``obj``
        A new object; ``obj`` is not modified. Dask-backed data stays lazy.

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
    """
    _check_system(system)
    if isinstance(obj, xr.DataArray):
        variable = _convert_variable(obj.variable, system)
        coords = {name: _convert_variable(c.variable, system) for name, c in obj.coords.items()}
        out = xr.DataArray(variable, coords=coords, name=obj.name)
        out.attrs["units_system"] = system
        return out
    if not isinstance(obj, xr.Dataset):
        raise TypeError(
            f"to_units expects an xarray Dataset or DataArray, not {type(obj).__name__}"
        )
    coords = {name: _convert_variable(obj[name].variable, system) for name in obj.coords}
    data_vars = {name: _convert_variable(obj[name].variable, system) for name in obj.data_vars}
    out = obj.assign_coords(coords).assign(data_vars)
    out.attrs = {**obj.attrs, "units_system": system}
    return out
