"""One table of known LIGGGHTS per-atom columns: units, dtype, fill and long name.

The table is data, not code: :data:`COLUMNS` maps a column name exactly as
LIGGGHTS writes it (``x``, ``vx``, ``radius``, ``type``...) to a
:class:`Column`. Columns that are not in the table (``c_ke``, ``f_avgv[1]``,
``v_foo``...) pass through as float64 with no ``units`` attribute (and
:func:`granxr.units.to_units` names them in a warning). Users may extend the
table with :func:`register_column` (``units=`` or ``dimension=``).

Units are UDUNITS strings in SI; :mod:`granxr.units` converts them.

Examples
--------
>>> from granxr.conventions import column_info
>>> column_info("vx").units, column_info("vx").dtype
('m s-1', 'float64')
>>> column_info("type").fill
-2147483647
>>> column_info("c_ke").units is None
True
"""

from __future__ import annotations

from dataclasses import dataclass

__all__ = ["Column", "COLUMNS", "INT_FILL", "column_info", "register_column", "variable_attrs"]

# CF/NetCDF default fill of 32-bit integers: marks absent particles in int variables.
INT_FILL = -2147483647


@dataclass(frozen=True)
class Column:
    """What granxr knows about one LIGGGHTS column.

    Attributes
    ----------
    name : str
        Column name as LIGGGHTS writes it.
    units : str or None
        UDUNITS string in SI (``"m"``, ``"m s-1"``, ``"1"``), None when unknown.
    dtype : str
        ``"float64"``, ``"int32"``, ``"int64"`` or ``"str"``.
    long_name : str
        Human-readable name (CF ``long_name``).
    fill : int or float or str
        Value for absent particles: NaN for floats, :data:`INT_FILL` for ints.
    """

    name: str
    units: str | None
    dtype: str
    long_name: str

    @property
    def fill(self):
        if self.dtype.startswith("int"):
            return INT_FILL
        if self.dtype == "str":
            return ""
        return float("nan")

    @property
    def is_int(self) -> bool:
        return self.dtype.startswith("int")


def _vector(prefix: str, units: str, what: str, dtype: str = "float64") -> list[Column]:
    return [Column(f"{prefix}{c}", units, dtype, f"{what} {c}") for c in "xyz"]


_TABLE: list[Column] = [
    Column("id", "1", "int64", "LIGGGHTS atom id"),
    Column("type", "1", "int32", "atom type"),
    Column("mol", "1", "int32", "molecule id"),
    Column("id_multisphere", "1", "int32", "multisphere body id"),
    Column("proc", "1", "int32", "owning MPI rank"),
    Column("element", None, "str", "element name"),
    *_vector("", "m", "position"),
    Column("xu", "m", "float64", "unwrapped position x"),
    Column("yu", "m", "float64", "unwrapped position y"),
    Column("zu", "m", "float64", "unwrapped position z"),
    Column("xs", "1", "float64", "scaled position x"),
    Column("ys", "1", "float64", "scaled position y"),
    Column("zs", "1", "float64", "scaled position z"),
    Column("xsu", "1", "float64", "scaled unwrapped position x"),
    Column("ysu", "1", "float64", "scaled unwrapped position y"),
    Column("zsu", "1", "float64", "scaled unwrapped position z"),
    *_vector("i", "1", "image flag", "int32"),
    *_vector("v", "m s-1", "velocity"),
    *_vector("f", "N", "force"),
    *_vector("omega", "rad s-1", "angular velocity"),
    *_vector("angmom", "kg m2 s-1", "angular momentum"),
    *_vector("tq", "N m", "torque"),
    *_vector("mu", "A m2", "dipole moment"),
    Column("radius", "m", "float64", "particle radius"),
    Column("diameter", "m", "float64", "particle diameter"),
    Column("mass", "kg", "float64", "particle mass"),
    Column("density", "kg m-3", "float64", "particle density"),
    Column("q", "C", "float64", "charge"),
    # fix heat/gran (LIGGGHTS): per-atom temperature and heat flow into the particle
    Column("f_Temp", "K", "float64", "particle temperature"),
    Column("f_heatFlux", "W", "float64", "heat flow into the particle"),
]

#: name -> :class:`Column` for every known LIGGGHTS per-atom column.
COLUMNS: dict[str, Column] = {c.name: c for c in _TABLE}


def register_column(
    name: str,
    units: str | None = None,
    dtype: str = "float64",
    long_name: str | None = None,
    *,
    dimension: str | None = None,
) -> Column:
    """Add (or replace) a column in the table, e.g. for a deck's own ``c_`` compute.

    A column with units (given, or from ``dimension``) is read with them and converted
    by ``units=`` of the openers and by :func:`granxr.units.to_units`; one without is
    read as it is, and ``to_units`` names it in a :class:`granxr.errors.UnitsWarning`.

    Parameters
    ----------
    name : str
        Column name as LIGGGHTS writes it.
    units : str or None
        UDUNITS string in SI (``"J"``, ``"N m"``, ``"kg m-3"``).
    dtype : {"float64", "int32", "int64", "str"}
        Storage type.
    long_name : str, optional
        Defaults to the name.
    dimension : str, optional
        The physical quantity instead of (or as well as) ``units``: a key of
        :data:`granxr.units.DIMENSIONS` (``"energy"``, ``"force"``, ``"velocity"``...),
        stored as its SI units.

    Returns
    -------
    Column
        The new entry.

    Raises
    ------
    ValueError
        For an unknown ``dtype`` or ``dimension``, a malformed ``units`` string, or
        ``units`` and ``dimension`` of different dimensions.

    Examples
    --------
    >>> col = register_column("c_ke", "J", long_name="kinetic energy per atom")
    >>> column_info("c_ke").units
    'J'
    >>> register_column("c_ke", dimension="energy").units
    'J'
    >>> register_column("c_ke", "N", dimension="energy")
    Traceback (most recent call last):
    ...
    ValueError: register_column('c_ke'): units 'N' are not those of dimension 'energy' ('J')
    >>> _ = COLUMNS.pop("c_ke")
    """
    from granxr.units import dimension_units, parse_units

    if dtype not in ("float64", "int32", "int64", "str"):
        raise ValueError(f"dtype must be float64, int32, int64 or str, not {dtype!r}")
    if units is not None:
        parse_units(units)  # a malformed string raises here, not at conversion
    if dimension is not None:
        si = dimension_units(dimension)
        if units is None:
            units = si
        elif parse_units(units)[1:] != parse_units(si)[1:]:
            raise ValueError(
                f"register_column({name!r}): units {units!r} are not those of dimension "
                f"{dimension!r} ({si!r})"
            )
    col = Column(name, units, dtype, long_name or name)
    COLUMNS[name] = col
    return col


def column_info(name: str) -> Column:
    """Return the table entry of a column; unknown names give a float column without units.

    ``f_X[0]`` (LIGGGHTS' index-0 alias of a scalar fix property) is looked up as ``f_X``.

    Parameters
    ----------
    name : str
        Column name as written in the dump header.

    Returns
    -------
    Column

    Examples
    --------
    >>> column_info("f_avgv[1]")
    Column(name='f_avgv[1]', units=None, dtype='float64', long_name='f_avgv[1]')
    """
    col = COLUMNS.get(name)
    if col is None and name.endswith("[0]"):
        base = COLUMNS.get(name[:-3])
        if base is not None:
            col = Column(name, base.units, base.dtype, base.long_name)
    return col if col is not None else Column(name, None, "float64", name)


def variable_attrs(name: str) -> dict[str, str]:
    """CF attributes (``units``, ``long_name``, fill note) of a column's variable.

    Examples
    --------
    >>> variable_attrs("x")
    {'units': 'm', 'long_name': 'position x'}
    """
    col = column_info(name)
    attrs = {}
    if col.units is not None:
        attrs["units"] = col.units
    attrs["long_name"] = col.long_name
    if col.is_int:
        attrs["comment"] = f"absent particles hold the fill value {INT_FILL}"
    return attrs
