"""The one unit grammar of granxr: the symbol table and the parser of unit strings.

:func:`parse_units` (public as :func:`granxr.units.parse_units`) splits a UDUNITS-style
string into its factor to SI, its dimensions and its unknown factors; :func:`_tokens` checks
the form and :func:`_system_part` restricts it to what the unit systems of
:mod:`granxr.units` convert. Unit-system conversion and the exporters' units both use it.

Examples
--------
>>> parse_units("N")[0], parse_units("N")[1]["T"]
(1.0, -2)
"""

from __future__ import annotations

import math
import re

# base dimensions tracked: mass, length, angle (kept so 'rad s-1' stays readable), time
_DIMS = ("M", "L", "rad", "T")

_AVOGADRO = 6.02214076e23

# symbol -> (factor to SI, {dimension: power}). One table for the whole package: the four
# systems' units and the units other tools want (angstrom, ps, kcal/mol...). ``mol`` is a
# count (a factor of N_A, so "kcal mol-1" is per particle); its "mol" dimension and the
# non-radian angles are carried through unchanged by :func:`conversion`. Symbols not in
# the table (A, C, K, ...) are "other" tokens.
_SYMBOLS: dict[str, tuple[float, dict[str, int]]] = {
    "m": (1.0, {"L": 1}),
    "cm": (1e-2, {"L": 1}),
    "mm": (1e-3, {"L": 1}),
    "um": (1e-6, {"L": 1}),
    "\u00b5m": (1e-6, {"L": 1}),
    "nm": (1e-9, {"L": 1}),
    "angstrom": (1e-10, {"L": 1}),
    "Angstrom": (1e-10, {"L": 1}),
    "s": (1.0, {"T": 1}),
    "ms": (1e-3, {"T": 1}),
    "us": (1e-6, {"T": 1}),
    "\u00b5s": (1e-6, {"T": 1}),
    "ns": (1e-9, {"T": 1}),
    "ps": (1e-12, {"T": 1}),
    "picosecond": (1e-12, {"T": 1}),
    "fs": (1e-15, {"T": 1}),
    "kg": (1.0, {"M": 1}),
    "g": (1e-3, {"M": 1}),
    "mg": (1e-6, {"M": 1}),
    "ug": (1e-9, {"M": 1}),
    "ng": (1e-12, {"M": 1}),
    "pg": (1e-15, {"M": 1}),
    "fg": (1e-18, {"M": 1}),
    "ag": (1e-21, {"M": 1}),
    "N": (1.0, {"M": 1, "L": 1, "T": -2}),
    "nN": (1e-9, {"M": 1, "L": 1, "T": -2}),
    "pN": (1e-12, {"M": 1, "L": 1, "T": -2}),
    "dyn": (1e-5, {"M": 1, "L": 1, "T": -2}),
    "dyne": (1e-5, {"M": 1, "L": 1, "T": -2}),
    "Pa": (1.0, {"M": 1, "L": -1, "T": -2}),
    "J": (1.0, {"M": 1, "L": 2, "T": -2}),
    "kJ": (1000.0, {"M": 1, "L": 2, "T": -2}),
    "erg": (1e-7, {"M": 1, "L": 2, "T": -2}),
    "kcal": (4184.0, {"M": 1, "L": 2, "T": -2}),
    "kilocalorie": (4184.0, {"M": 1, "L": 2, "T": -2}),
    "W": (1.0, {"M": 1, "L": 2, "T": -3}),
    "rad": (1.0, {"rad": 1}),
    "radian": (1.0, {"rad": 1}),
    "degree": (math.pi / 180, {"rad": 1}),
    "mol": (_AVOGADRO, {"mol": 1}),
    "mole": (_AVOGADRO, {"mol": 1}),
}

# one factor: a symbol (letters, so "µm" too) and an optional integer power ("m2",
# "s-1", "m^2", "s^-1"); "1" alone is the dimensionless unit
_TOKEN = re.compile(r"^(?P<sym>[^\W\d_]+)\^?(?P<exp>[-+]?\d+)?$")


def _tokens(units: str) -> list[tuple[str, str, int]]:
    """Split a unit string into its factors: ``(token, symbol, power)``.

    The one unit grammar of granxr (every reader, writer and converter uses it):
    a product of factors separated by spaces, each a symbol with an optional
    integer power (``m2``, ``s-1``, ``m^2``); a ``/`` divides by everything after
    it (``angstrom/picosecond``, ``m/s/s``); the factor ``1`` is dimensionless.
    Which symbols are known is :func:`parse_units`' business; this only checks
    the form.

    Parameters
    ----------
    units : str
        A UDUNITS-style string.

    Returns
    -------
    list of (str, str, int)
        Each factor as written, its symbol and its power (negative after ``/``).

    Raises
    ------
    ValueError
        If the string is empty or a factor is malformed (``"2m"``, ``"m/"``).

    Examples
    --------
    >>> _tokens("kg m2 s-1")
    [('kg', 'kg', 1), ('m2', 'm', 2), ('s-1', 's', -1)]
    >>> _tokens("angstrom/picosecond")
    [('angstrom', 'angstrom', 1), ('picosecond', 'picosecond', -1)]
    >>> _tokens("1")
    []
    >>> _tokens("m s--1")
    Traceback (most recent call last):
    ...
    ValueError: malformed unit 's--1' in 'm s--1'
    """
    if not isinstance(units, str) or not units.strip():
        raise ValueError(f"empty unit string {units!r}")
    out = []
    for k, part in enumerate(units.split("/")):
        words = part.split()
        if not words:
            raise ValueError(f"nothing {'after' if k else 'before'} '/' in {units!r}")
        sign = 1 if k == 0 else -1
        for word in words:
            if word == "1":
                continue
            match = _TOKEN.match(word)
            if match is None:
                raise ValueError(f"malformed unit {word!r} in {units!r}")
            out.append((word, match["sym"], sign * int(match["exp"] or 1)))
    return out


def parse_units(units: str) -> tuple[float, dict[str, int], list[str]]:
    """Factor to SI, dimensions and unknown factors of a unit string.

    Parameters
    ----------
    units : str
        A UDUNITS-style string: a product of factors separated by spaces, each
        a symbol with an optional integer power (``m2``, ``s-1``, ``m^2``); a
        ``/`` divides by everything after it (``angstrom/picosecond``); the
        factor ``1`` is dimensionless. This is the one unit grammar of granxr:
        unit-system conversion and the exporters' units both use it.

    Returns
    -------
    factor : float
        Multiply values by this to get SI (angles in radians, ``mol`` counted
        as N_A particles).
    dims : dict
        Powers of ``"M"``, ``"L"``, ``"rad"``, ``"T"`` and ``"mol"``.
    other : list of str
        The factors whose symbol is unknown, as written (not in ``factor`` or
        ``dims``).

    Raises
    ------
    ValueError
        If the string is empty or a factor is malformed (``"2m"``, ``"m/"``).

    Examples
    --------
    >>> parse_units("m s-1")
    (1.0, {'M': 0, 'L': 1, 'rad': 0, 'T': -1, 'mol': 0}, [])
    >>> factor, dims, other = parse_units("um K-1")
    >>> factor, dims["L"], other
    (1e-06, 1, ['K-1'])
    """
    factor, dims, other = 1.0, dict.fromkeys((*_DIMS, "mol"), 0), []
    for word, symbol, power in _tokens(units):
        if symbol not in _SYMBOLS:
            other.append(word)
            continue
        f, d = _SYMBOLS[symbol]
        factor *= f**power
        for k, v in d.items():
            dims[k] += v * power
    return factor, dims, other


def _system_part(units: str) -> tuple[float, dict[str, int], list[str]] | None:
    """:func:`parse_units` restricted to what the four systems convert: mass, length,
    time and radians. Other factors (unknown, ``degree``, ``mol``) are carried through
    as written. None when the string is malformed."""
    try:
        words = _tokens(units)
    except ValueError:
        return None
    factor, dims, other = 1.0, dict.fromkeys(_DIMS, 0), []
    for word, symbol, power in words:
        f, d = _SYMBOLS.get(symbol, (None, {"?": 1}))
        if not set(d) <= set(_DIMS) or ("rad" in d and f != 1.0):
            other.append(word)
            continue
        factor *= f**power
        for k, v in d.items():
            dims[k] += v * power
    return factor, dims, other
