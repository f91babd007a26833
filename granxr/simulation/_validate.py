"""Value checks shared by the scene dataclasses (private to :mod:`granxr.simulation`).

Each check returns the cleaned value (``float``, ``int``, tuple) or raises
:class:`granxr.errors.SceneError` (:class:`granxr.errors.DeckValueError` for text that
could smuggle a LIGGGHTS command into a deck) with a message naming the field.

Examples
--------
>>> number(2, "Scene.dt", positive=True), vector([0, 0, 1], "Scene.gravity")
(2.0, (0.0, 0.0, 1.0))
"""

from __future__ import annotations

import math
import re
from collections.abc import Sequence
from typing import Any

from granxr.analysis.regions import Box, Cylinder
from granxr.errors import DeckValueError, SceneError
from granxr.params import MATERIALS, Material

Region = Box | Cylinder  # the regions a scene (and its deck) can use

__all__ = [
    "check_text",
    "check_identifier",
    "number",
    "integer",
    "vector",
    "choice",
    "set_field",
    "material",
    "tuple_of",
    "unique",
    "scene_region",
    "region_table",
    "Region",
    "check_command",
    "check_column",
    "THERMO_KEYWORDS",
]

# Anything that could smuggle a LIGGGHTS command into a deck line: these words as whole
# tokens (LIGGGHTS splits a line at whitespace; "seashell" or "include_fines" is no command),
# and these characters anywhere.
_FORBIDDEN_WORDS = ("shell", "python", "include")
_FORBIDDEN_CHARS = ("\n", "\r", "\x00", "#", "&", "$", '"', "'")
_IDENTIFIER = re.compile(r"[A-Za-z0-9_]+")


def check_text(value: str, what: str) -> str:
    """Refuse a string that could inject LIGGGHTS commands into a deck.

    The deck writer writes identifiers as they are (they must match ``[A-Za-z0-9_]+``,
    :func:`check_identifier`) and paths quoted; on top of that, a whole token (text
    between whitespace) ``shell``, ``python`` or ``include`` (any case) is refused, as
    is a newline, ``#``, ``&``, ``$`` or a quote anywhere. Words that merely contain
    them (``seashell``, ``include_fines``, a folder ``include/`` in a path) are fine.

    Parameters
    ----------
    value : str
        The text to be written into a deck.
    what : str
        What it is (for the error message).

    Returns
    -------
    str
        ``value`` unchanged.

    Raises
    ------
    DeckValueError
        When it contains one of those tokens or characters.

    Examples
    --------
    >>> check_text("meshes/include/seashell.stl", "mesh path")
    'meshes/include/seashell.stl'
    >>> check_text("x.stl include evil.in", "mesh path")
    Traceback (most recent call last):
    ...
    granxr.errors.DeckValueError: mesh path 'x.stl include evil.in' contains the LIGGGHTS command 'include', which is not allowed
    >>> check_text("x\\nshell rm -rf /", "mesh path")
    Traceback (most recent call last):
    ...
    granxr.errors.DeckValueError: mesh path 'x\\nshell rm -rf /' contains '\\n', which is not allowed
    """  # noqa: E501
    if not isinstance(value, str):
        raise DeckValueError(f"{what} must be a string, got {value!r}")
    for char in _FORBIDDEN_CHARS:
        if char in value:
            raise DeckValueError(f"{what} {value!r} contains {char!r}, which is not allowed")
    for token in value.lower().split():
        if token in _FORBIDDEN_WORDS:
            raise DeckValueError(
                f"{what} {value!r} contains the LIGGGHTS command {token!r}, which is not allowed"
            )
    return value


def check_identifier(value: str, what: str) -> str:
    """Check a name used as a LIGGGHTS ID (``[A-Za-z0-9_]+``, not a command word itself).

    Examples
    --------
    >>> check_identifier("include_fines", "species name")
    'include_fines'
    >>> check_identifier("python", "species name")
    Traceback (most recent call last):
    ...
    granxr.errors.DeckValueError: species name 'python' contains the LIGGGHTS command 'python', which is not allowed
    """  # noqa: E501
    check_text(value, what)
    if not _IDENTIFIER.fullmatch(value):
        raise DeckValueError(f"{what} {value!r} must match [A-Za-z0-9_]+")
    return value


def number(value: Any, what: str, *, positive: bool = False, nonneg: bool = False) -> float:
    """A finite number as ``float`` (``> 0`` with ``positive``, ``>= 0`` with ``nonneg``).

    Examples
    --------
    >>> number(3, "Stage.x")
    3.0
    >>> number(float("nan"), "Box.lo[2]")
    Traceback (most recent call last):
    ...
    granxr.errors.SceneError: Box.lo[2] must be finite, got nan
    """
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise SceneError(f"{what} must be a number, got {value!r}")
    value = float(value)
    if not math.isfinite(value):
        raise SceneError(f"{what} must be finite, got {value!r}")
    if positive and value <= 0:
        raise SceneError(f"{what} must be > 0, got {value!r}")
    if nonneg and value < 0:
        raise SceneError(f"{what} must be >= 0, got {value!r}")
    return value


def integer(value: Any, what: str, *, minimum: int = 1) -> int:
    """An ``int`` of at least ``minimum`` (``bool`` is refused).

    Examples
    --------
    >>> integer(10, "Stage.steps")
    10
    """
    if isinstance(value, bool) or not isinstance(value, int) or value < minimum:
        raise SceneError(f"{what} must be an integer >= {minimum}, got {value!r}")
    return int(value)


def vector(value: Any, what: str, n: int = 3) -> tuple[float, ...]:
    """A tuple of ``n`` finite floats.

    Examples
    --------
    >>> vector((0, 1), "Wall.center", 2)
    (0.0, 1.0)
    """
    if isinstance(value, (str, bytes)) or not isinstance(value, Sequence) or len(value) != n:
        raise SceneError(f"{what} must be a sequence of {n} numbers, got {value!r}")
    return tuple(number(v, f"{what}[{i}]") for i, v in enumerate(value))


def choice(value: Any, what: str, choices: Sequence[Any]) -> Any:
    """``value`` if it is one of ``choices``.

    Examples
    --------
    >>> choice("z", "Wall.axis", ("x", "y", "z"))
    'z'
    """
    if value not in choices:
        raise SceneError(f"{what} must be one of {list(choices)}, got {value!r}")
    return value


def set_field(obj: Any, name: str, value: Any) -> None:
    """Set a field of a frozen dataclass from its ``__post_init__``.

    Examples
    --------
    >>> import dataclasses
    >>> @dataclasses.dataclass(frozen=True)
    ... class A:
    ...     x: float
    ...     def __post_init__(self):
    ...         set_field(self, "x", float(self.x))
    >>> A(1).x
    1.0
    """
    object.__setattr__(obj, name, value)


def material(value: Any, what: str) -> Material:
    """A :class:`~granxr.params.Material` from itself, a built-in name or a table.

    A table may name a ``base`` material and change some of its fields.

    Examples
    --------
    >>> material({"base": "glass", "friction": 0.3}, "species material").friction
    0.3
    """
    if isinstance(value, Material):
        return value
    if isinstance(value, str):
        if value not in MATERIALS:
            raise SceneError(f"{what}: unknown material {value!r}; known: {sorted(MATERIALS)}")
        return MATERIALS[value]
    if isinstance(value, dict):
        data = dict(value)
        base = data.pop("base", None)
        if base is not None:
            return material(base, what).replace(**data)
        try:
            return Material(**data)
        except TypeError as exc:
            raise SceneError(f"{what}: {exc}") from None
    raise SceneError(f"{what} must be a Material, a material name or a table, got {value!r}")


def tuple_of(values: Any, cls: type, what: str) -> tuple:
    """A tuple of ``cls`` values (tables are turned into ``cls(**table)``).

    Examples
    --------
    >>> from fractions import Fraction
    >>> tuple_of([Fraction(1, 2)], Fraction, "values")
    (Fraction(1, 2),)
    """
    if isinstance(values, (str, bytes)) or not isinstance(values, Sequence):
        raise SceneError(f"{what} must be a sequence of {cls.__name__}")
    out = tuple(cls(**v) if isinstance(v, dict) else v for v in values)
    for v in out:
        if not isinstance(v, cls):
            raise SceneError(f"{what} must contain {cls.__name__} values, got {v!r}")
    return out


def unique(names: Sequence[str], what: str) -> None:
    """Refuse a repeated name.

    Examples
    --------
    >>> unique(["a", "a"], "species name")
    Traceback (most recent call last):
    ...
    granxr.errors.SceneError: duplicate species name 'a'
    """
    seen = set()
    for n in names:
        if n in seen:
            raise SceneError(f"duplicate {what} {n!r}")
        seen.add(n)


# --------------------------------------------------------------------------- regions


def scene_region(value: Any, what: str) -> Region:
    """A region a deck can write: a :class:`granxr.regions.Box` with ``hi > lo`` on every
    axis, or a :class:`granxr.regions.Cylinder` along x, y or z of finite height and
    radius > 0; or a table as :func:`region_table` writes it.

    Raises
    ------
    SceneError
        For any other region or value.

    Examples
    --------
    >>> scene_region({"kind": "cylinder", "axis": "z", "center": [0, 0], "radius": 0.1,
    ...               "lo": 0.0, "hi": 0.2}, "domain").axis_bounds()
    ('z', (0.0, 0.0), 0.0, 0.2)
    >>> scene_region(Box([0, 0, 1], [1, 1, 1]), "Scene.domain")
    Traceback (most recent call last):
    ...
    granxr.errors.SceneError: Scene.domain: Box.hi [1.0, 1.0, 1.0] must exceed Box.lo [0.0, 0.0, 1.0] on every axis
    """  # noqa: E501
    if isinstance(value, dict):
        value = _region_from_table(value, what)
    if isinstance(value, Box):
        if any(h <= lo for lo, h in zip(value.lo, value.hi, strict=True)):
            raise SceneError(f"{what}: Box.hi {value.hi.tolist()} must exceed Box.lo "
                             f"{value.lo.tolist()} on every axis")  # fmt: skip
        return value
    if isinstance(value, Cylinder):
        try:
            _, _, lo, hi = value.axis_bounds()
        except ValueError:
            raise SceneError(f"{what}: a scene cylinder must lie along x, y or z and have a "
                             f"finite height, got {value!r}") from None  # fmt: skip
        if not value.radius > 0 or not hi > lo:
            raise SceneError(f"{what}: a scene cylinder needs radius > 0 and hi > lo, "
                             f"got {value!r}")  # fmt: skip
        return value
    raise SceneError(f"{what} must be a granxr.regions.Box or Cylinder, got {value!r}")


def region_table(region: Region) -> dict[str, Any]:
    """The TOML table of a scene region (``kind`` first; a cylinder as LIGGGHTS bounds).

    Examples
    --------
    >>> region_table(Box([0, 0, 0], [1, 1, 2]))
    {'kind': 'box', 'lo': [0.0, 0.0, 0.0], 'hi': [1.0, 1.0, 2.0]}
    >>> region_table(Cylinder.from_bounds("z", (0, 0), 0.05, 0.0, 0.2))
    {'kind': 'cylinder', 'axis': 'z', 'center': [0.0, 0.0], 'radius': 0.05, 'lo': 0.0, 'hi': 0.2}
    """
    if isinstance(region, Box):
        return {"kind": "box", "lo": region.lo.tolist(), "hi": region.hi.tolist()}
    dim, center, lo, hi = region.axis_bounds()
    return {"kind": "cylinder", "axis": dim, "center": list(center),
            "radius": region.radius, "lo": lo, "hi": hi}  # fmt: skip


_REGION_KEYS = {"box": ("lo", "hi"), "cylinder": ("axis", "center", "radius", "lo", "hi")}


def _region_from_table(table: dict[str, Any], what: str) -> Region:
    data = dict(table)
    kind = data.pop("kind", "box")
    keys = _REGION_KEYS.get(kind)
    if keys is None:
        raise SceneError(f"{what}: unknown region kind {kind!r} (box, cylinder)")
    if set(data) != set(keys):
        raise SceneError(f"{what}: a {kind} region needs exactly {', '.join(keys)}; "
                         f"got {', '.join(data) or 'nothing'}")  # fmt: skip
    try:
        if kind == "box":
            return Box(data["lo"], data["hi"])
        if isinstance(data["radius"], bool) or not isinstance(data["radius"], (int, float)):
            raise ValueError(f"radius must be a number, got {data['radius']!r}")
        lo, hi = (number(data[k], f"cylinder {k}") for k in ("lo", "hi"))
        center = vector(data["center"], "cylinder center", 2)
        return Cylinder.from_bounds(data["axis"], center, data["radius"], lo, hi)
    except (TypeError, ValueError) as exc:
        if isinstance(exc, SceneError):
            raise type(exc)(f"{what}: {exc}") from None
        raise SceneError(f"{what}: {exc}") from None


# -- the escape hatch: extra LIGGGHTS commands and compute/fix/variable columns ------------

# commands that would take the run out of granxr's hands (control flow, the log read_log
# reads, what granxr itself writes: units, box, time step via Stage.dt, thermo via
# Scene.thermo_columns, runs via Stage.steps)
_REFUSED_COMMANDS = (
    "run", "rerun", "jump", "label", "next", "clear", "quit", "log", "units", "atom_style",
    "create_box", "read_data", "read_restart", "read_dump", "timestep", "thermo_style",
    "thermo_modify", "thermo", "boundary", "processors", "partition",
)  # fmt: skip
# variable styles that only compute (equal, atom: evaluated by LIGGGHTS' parser, no
# file, environment or external code)
_VARIABLE_STYLES = ("equal", "atom")
_COLUMN = re.compile(r"[cfv]_[A-Za-z0-9_]+(\[[1-9][0-9]*\])?")
THERMO_KEYWORDS = (
    "step", "elapsed", "elaplong", "dt", "time", "cpu", "tpcpu", "spcpu", "cpuremain",
    "atoms", "temp", "press", "pe", "ke", "etotal", "enthalpy", "vol", "lx", "ly", "lz",
    "xlo", "xhi", "ylo", "yhi", "zlo", "zhi",
)  # fmt: skip


def check_command(value: str, what: str) -> str:
    """Check one extra LIGGGHTS command of a stage (the scene's escape hatch).

    On top of :func:`check_text` (no ``shell``, ``python``, ``include`` token, no ``$``
    so no ``${...}``/``$(...)`` expansion, no quotes, ``#``, ``&`` or newline), the
    command word must be a plain word and not one that takes the run out of granxr's
    hands (``run``, ``jump``, ``log``, ``timestep``: use ``Stage.dt``, ``thermo_style``:
    use ``Scene.thermo_columns``, ...), a ``variable`` must be of style ``equal`` or
    ``atom`` (no ``getenv``, ``file``, ``python``, ... styles), and a file a command
    names must lie in the run's folder (no token starting with ``/`` or ``~``, no ``..``).

    Parameters
    ----------
    value : str
        One command line (without newline).
    what : str
        Where it comes from (for the error message).

    Returns
    -------
    str
        The command with its whitespace normalised.

    Raises
    ------
    DeckValueError
        When the command is refused (naming it and why).

    Examples
    --------
    >>> check_command("compute  ke all ke/atom", "stage 'run' extra_commands[0]")
    'compute ke all ke/atom'
    >>> check_command("variable h getenv HOME", "extra")
    Traceback (most recent call last):
    ...
    granxr.errors.DeckValueError: extra 'variable h getenv HOME': variable style 'getenv' is not allowed (only equal, atom)
    """  # noqa: E501
    check_text(value, what)
    words = value.split()
    if not words:
        raise DeckValueError(f"{what} is empty")
    command = words[0]
    if not _IDENTIFIER.fullmatch(command):
        raise DeckValueError(f"{what} {value!r}: {command!r} is no LIGGGHTS command word")
    if command.lower() in _REFUSED_COMMANDS:
        raise DeckValueError(
            f"{what} {value!r}: the command {command!r} is not allowed in extra commands "
            "(granxr writes it, or it would change the run's control flow or log)"
        )
    outside = [w for w in words[1:] if w.startswith(("/", "~")) or ".." in w.split("/")]
    if outside:
        raise DeckValueError(
            f"{what} {value!r}: {outside[0]!r} points outside the run's folder; files of "
            "extra commands are relative paths inside it (e.g. post/ke.txt)"
        )
    if command == "variable" and (len(words) < 3 or words[2] not in _VARIABLE_STYLES):
        style = words[2] if len(words) >= 3 else "(none)"
        raise DeckValueError(
            f"{what} {value!r}: variable style {style!r} is not allowed "
            f"(only {', '.join(_VARIABLE_STYLES)})"
        )
    return " ".join(words)


def check_column(value: str, what: str, keywords: Sequence[str] = ()) -> str:
    """Check a compute, fix or variable column (``c_ke``, ``f_avg[2]``, ``v_h``) or one of
    ``keywords``.

    Examples
    --------
    >>> check_column("f_Temp", "Output extra column"), check_column("press", "thermo",
    ...                                                            THERMO_KEYWORDS)
    ('f_Temp', 'press')
    >>> check_column("c_ke[0]", "thermo")
    Traceback (most recent call last):
    ...
    granxr.errors.DeckValueError: thermo 'c_ke[0]' must be c_ID, f_ID or v_name (optionally [k], k >= 1)
    """  # noqa: E501
    check_text(value, what)
    if value in keywords:
        return value
    if not _COLUMN.fullmatch(value):
        extra = f" or one of {', '.join(keywords)}" if keywords else ""
        raise DeckValueError(
            f"{what} {value!r} must be c_ID, f_ID or v_name (optionally [k], k >= 1){extra}"
        )
    return value
