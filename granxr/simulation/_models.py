"""The LIGGGHTS 3.8 contact-model set a Scene can select, and the ``fix property/global``
values each sub-model reads (private to :mod:`granxr.simulation`).

Values that every scene has come from the species' :class:`~granxr.params.Material`
(``youngsModulus``, ``coefficientRestitution``, ``coefficientRollingFriction``...); the
model-specific ones below are given in :attr:`Contact.properties
<granxr.simulation.parts.Contact.properties>` under the name LIGGGHTS expects, one number
that the deck writes for every atom type (``peratomtype``) or type pair (``peratomtypepair``).
Each name, its style and the bounds were checked against the installed LIGGGHTS 3.8 with a
tiny run (``tests/test_sim_models.py`` runs every model).

Examples
--------
>>> [p.name for p in required_properties("luding", None, None)][:2]
['LoadingStiffness', 'UnloadingStiffness']
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any, NamedTuple

from granxr.errors import SceneError

__all__ = [
    "NORMAL_MODELS",
    "ROLLING_MODELS",
    "COHESION_MODELS",
    "WALL_FREE_COHESION",
    "DT_GIVEN_MODELS",
    "Property",
    "required_properties",
    "check_properties",
    "property_lines",
]


class Property(NamedTuple):
    """One model-specific ``fix property/global``: LIGGGHTS name, style, bounds, meaning."""

    name: str
    style: str  # "scalar", "peratomtype" or "peratomtypepair"
    lo: float  # inclusive lower bound
    hi: float  # inclusive upper bound
    lo_open: bool  # lo itself excluded
    meaning: str


def _p(name, style, meaning, lo=0.0, hi=math.inf, lo_open=False):
    return Property(name, style, lo, hi, lo_open, meaning)


_PAIR, _TYPE, _SCALAR = "peratomtypepair", "peratomtype", "scalar"

# sub-model -> the extra properties it reads (those from Material are written anyway)
_NORMAL: dict[str, tuple[Property, ...]] = {
    "hertz": (),
    "hooke": (),
    "hooke/hysteresis": (
        _p(
            "coefficientMaxElasticStiffness",
            _PAIR,
            "k_max / k_1 (unloading stiffness ratio)",
            lo=1.0,
        ),
        _p("coefficientAdhesionStiffness", _PAIR, "k_c / k_1 (adhesion stiffness ratio)"),
        _p("coefficientPlasticityDepth", _PAIR, "plasticity depth phi_f (fraction of R*)"),
    ),
    "luding": (
        _p("LoadingStiffness", _PAIR, "k_1 (N m-1)", lo_open=True),
        _p(
            "UnloadingStiffness",
            _PAIR,
            "k_2max / k_1 (unloading stiffness ratio)",
            lo=1.0,
            lo_open=True,
        ),
        _p("coefficientAdhesionStiffness", _PAIR, "k_c / k_1 (adhesion stiffness ratio)"),
        _p("coefficientPlasticityDepth", _PAIR, "plasticity depth phi_f (fraction of R*)"),
        _p("pullOffForce", _PAIR, "pull-off force f_0 (N)"),
    ),
    "thornton_ning": (
        _p("surfaceEnergy", _PAIR, "work of adhesion w (J m-2)"),
        _p("coefficientYieldRatio", _TYPE, "yield contact radius a_y / R", lo_open=True),
    ),
    "hooke/stiffness": (
        _p("kn", _PAIR, "normal stiffness (N m-1)", lo_open=True),
        _p("kt", _PAIR, "tangential stiffness (N m-1)", lo_open=True),
        _p("gamman", _PAIR, "normal damping (s-1, times m*)"),
        _p("gammat", _PAIR, "tangential damping (s-1, times m*)"),
    ),
    "hertz/stiffness": (
        _p("kn", _PAIR, "normal stiffness (Pa: F = kn sqrt(R* delta) delta)", lo_open=True),
        _p("kt", _PAIR, "tangential stiffness (Pa, times sqrt(R* delta))", lo_open=True),
        _p("gamman", _PAIR, "normal damping (s-1 m-1, times m* sqrt(R* delta))"),
        _p("gammat", _PAIR, "tangential damping (s-1 m-1, times m* sqrt(R* delta))"),
    ),
}
_ROLLING: dict[str | None, tuple[Property, ...]] = {
    None: (),
    "cdt": (),
    "epsd": (),
    "epsd2": (),
    "epsd3": (
        _p("rollingStiffness", _SCALAR, "rolling stiffness factor (LIGGGHTS: >= 1 in SI)", lo=1.0),
    ),
    "luding": (_p("coeffRollingStiffness", _PAIR, "rolling stiffness coefficient"),),
}
_CAPILLARY = (
    _p(
        "surfaceLiquidContentInitial",
        _SCALAR,
        "initial surface liquid content (LIGGGHTS: per cent of the particle volume)",
    ),
    _p("surfaceTension", _SCALAR, "liquid surface tension (N m-1)"),
    _p("fluidViscosity", _SCALAR, "liquid viscosity (Pa s)"),
    _p("contactAngle", _TYPE, "contact angle (rad)", hi=math.pi),
    _p(
        "minSeparationDistanceRatio",
        _SCALAR,
        "minimum separation / R* (viscous cut-off)",
        lo_open=True,
    ),
    _p(
        "maxSeparationDistanceRatio",
        _SCALAR,
        "rupture distance factor (neighbor contact_distance_factor)",
        lo=1.0,
        lo_open=True,
    ),
)
_COHESION: dict[str | None, tuple[Property, ...]] = {
    None: (),
    "sjkr": (),
    "sjkr2": (),
    "easo/capillary/viscous": _CAPILLARY,
    "washino/capillary/viscous": _CAPILLARY,
}

NORMAL_MODELS = tuple(_NORMAL)
ROLLING_MODELS = tuple(_ROLLING)
COHESION_MODELS = tuple(_COHESION)
#: cohesion models LIGGGHTS refuses on walls: walls are written without them
WALL_FREE_COHESION = ("easo/capillary/viscous", "washino/capillary/viscous")
#: normal models whose contact time granxr's time-step rule does not cover: Scene.dt is required
DT_GIVEN_MODELS = ("hooke/hysteresis", "luding", "hooke/stiffness", "hertz/stiffness")


def required_properties(model: str, rolling: str | None, cohesion: str | None
                        ) -> tuple[Property, ...]:  # fmt: skip
    """The model-specific properties of a normal/rolling/cohesion choice (no repeats).

    Examples
    --------
    >>> [p.name for p in required_properties("hertz", "epsd3", None)]
    ['rollingStiffness']
    """
    out: dict[str, Property] = {}
    for prop in (*_NORMAL[model], *_ROLLING[rolling], *_COHESION[cohesion]):
        out.setdefault(prop.name, prop)
    return tuple(out.values())


def check_properties(values: Mapping[str, Any], model: str, rolling: str | None,
                     cohesion: str | None) -> dict[str, float]:  # fmt: skip
    """Validate ``Contact.properties`` against the chosen models.

    Every property the models read must be given, none other, each a finite number within
    the bounds LIGGGHTS checks (and the physical ones: >= 0 unless said otherwise).

    Raises
    ------
    SceneError
        Naming the missing, unknown or out-of-range property.

    Examples
    --------
    >>> check_properties({"rollingStiffness": 2}, "hertz", "epsd3", None)
    {'rollingStiffness': 2.0}
    >>> check_properties({}, "thornton_ning", None, None)
    Traceback (most recent call last):
    ...
    granxr.errors.SceneError: Contact model thornton_ning needs properties surfaceEnergy, coefficientYieldRatio (LIGGGHTS fix property/global names)
    """  # noqa: E501
    if not isinstance(values, Mapping):
        raise SceneError(f"Contact.properties must be a table of name = number, got {values!r}")
    need = required_properties(model, rolling, cohesion)
    names = [p.name for p in need]
    what = " + ".join(str(m) for m in (model, rolling, cohesion) if m)
    missing = [n for n in names if n not in values]
    if missing:
        raise SceneError(f"Contact model {what} needs properties {', '.join(missing)} "
                         "(LIGGGHTS fix property/global names)")  # fmt: skip
    unknown = sorted(set(values) - set(names))
    if unknown:
        raise SceneError(f"Contact model {what} does not read properties {', '.join(unknown)}; "
                         f"it reads {', '.join(names) or 'none'}")  # fmt: skip
    out = {}
    for p in need:
        value = values[p.name]
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise SceneError(f"Contact.properties[{p.name!r}] must be a number, got {value!r}")
        value = float(value)
        low_ok = value > p.lo if p.lo_open else value >= p.lo
        if not math.isfinite(value) or not low_ok or value > p.hi:
            bound = f"{'>' if p.lo_open else '>='} {p.lo:g}"
            if math.isfinite(p.hi):
                bound += f" and <= {p.hi:g}"
            raise SceneError(f"Contact.properties[{p.name!r}] ({p.meaning}) must be {bound}, "
                             f"got {value!r}")  # fmt: skip
        out[p.name] = value
    if "maxSeparationDistanceRatio" in out and (
        out["maxSeparationDistanceRatio"] <= out["minSeparationDistanceRatio"]
    ):
        raise SceneError("Contact.properties: maxSeparationDistanceRatio must exceed "
                         "minSeparationDistanceRatio")  # fmt: skip
    return out


def property_lines(contact, ntypes: int, num, pairs=None) -> list[str]:
    """The deck's ``fix property/global`` lines of ``contact.properties`` (none without).

    ``num`` formats a number as the deck writes it; ``pairs`` (property name ->
    ``{(i, j): value}``, 0-based types, i <= j: the ``properties`` of ``Contact.pairs``)
    replaces the entries of a ``peratomtypepair`` matrix it names.

    Examples
    --------
    >>> from granxr.simulation.parts import Contact
    >>> c = Contact("thornton_ning", properties={"surfaceEnergy": 0.1,
    ...                                          "coefficientYieldRatio": 0.02})
    >>> lines = property_lines(c, 2, repr)
    >>> lines[0]
    'fix m_surfaceEnergy all property/global surfaceEnergy peratomtypepair 2 0.1 0.1 0.1 0.1'
    >>> lines[1]
    'fix m_coefficientYieldRatio all property/global coefficientYieldRatio peratomtype 0.02 0.02'
    """
    out = []
    for p in required_properties(contact.model, contact.rolling, contact.cohesion):
        v = num(contact.properties[p.name])
        if p.style == _SCALAR:
            values = f"scalar {v}"
        elif p.style == _TYPE:
            values = "peratomtype " + " ".join([v] * ntypes)
        else:
            given = (pairs or {}).get(p.name, {})
            values = f"peratomtypepair {ntypes} " + " ".join(
                num(given[(min(i, j), max(i, j))]) if (min(i, j), max(i, j)) in given else v
                for i in range(ntypes) for j in range(ntypes))  # fmt: skip
        out.append(f"fix m_{p.name} all property/global {p.name} {values}")
    return out
