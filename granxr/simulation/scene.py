"""A LIGGGHTS simulation described as validated, frozen dataclasses.

A :class:`Scene` holds everything a deck needs: the domain and its boundaries,
gravity, particle species (material + radius distribution + number fraction), one
insertion, STL meshes and primitive walls, the contact model and the stages (insert,
settle, run) with their outputs. Every part checks its values on construction, so a
bad scene fails where it is built, not inside LIGGGHTS. Scenes load from and save
to TOML (:func:`load_scene`, :meth:`Scene.save`); :meth:`Scene.to_deck` writes the
LIGGGHTS input (see :mod:`granxr.simulation.deck`).

Examples
--------
>>> from granxr.simulation.scene import Scene, Box, Species, Constant, Insertion, Stage
>>> from granxr import params
>>> scene = Scene(
...     domain=Box((-0.01, -0.01, 0.0), (0.01, 0.01, 0.04)),
...     species=(Species("grain", params.glass, Constant(0.001)),),
...     insertion=Insertion("pack", region=Box((-0.008, -0.008, 0.005), (0.008, 0.008, 0.035)),
...                         count=50),
...     stages=(Stage("insert", 1000),),
...     dt=1e-6,
... )
>>> scene.species[0].material.density
2500.0
>>> scene.replace_path("species[0].material.restitution", 0.5).species[0].material.restitution
0.5
"""

from __future__ import annotations

import dataclasses
import math
import os
import re
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from granxr.errors import DeckValueError, SceneError
from granxr.params import MATERIALS, Material

__all__ = [
    "Box",
    "Cylinder",
    "Constant",
    "Discrete",
    "Gaussian",
    "Lognormal",
    "Species",
    "Insertion",
    "Motion",
    "Mesh",
    "Wall",
    "Contact",
    "Output",
    "Stage",
    "Scene",
    "load_scene",
    "check_text",
    "check_identifier",
    "write_atomic",
    "toml_dumps",
]

# Anything that could smuggle a LIGGGHTS command into a deck line.
_FORBIDDEN_WORDS = ("shell", "python", "include")
_FORBIDDEN_CHARS = ("\n", "\r", "\x00", "#", "&", "$", '"', "'")
_IDENTIFIER = re.compile(r"[A-Za-z0-9_]+")

# Per-atom columns a particles output may ask for (plain attributes, no computes).
PARTICLE_COLUMNS = (
    "id", "type", "x", "y", "z", "ix", "iy", "iz", "vx", "vy", "vz", "fx", "fy", "fz",
    "omegax", "omegay", "omegaz", "tqx", "tqy", "tqz", "radius", "diameter", "mass",
)  # fmt: skip
DEFAULT_PARTICLE_COLUMNS = (
    "id", "type", "x", "y", "z", "vx", "vy", "vz", "fx", "fy", "fz",
    "omegax", "omegay", "omegaz", "radius", "mass",
)  # fmt: skip
MESH_FIELDS = ("id", "area", "vel", "stress", "stresscomponents", "owner")


def check_text(value: str, what: str) -> str:
    """Refuse a string that could inject LIGGGHTS commands into a deck.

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
        When it contains ``shell``, ``python``, ``include``, a newline, ``#``, ``&``,
        ``$`` or a quote.

    Examples
    --------
    >>> check_text("hopper.stl", "mesh path")
    'hopper.stl'
    >>> check_text("x\\nshell rm -rf /", "mesh path")
    Traceback (most recent call last):
    ...
    granxr.errors.DeckValueError: mesh path 'x\\nshell rm -rf /' contains 'shell', ...
    """
    if not isinstance(value, str):
        raise DeckValueError(f"{what} must be a string, got {value!r}")
    lowered = value.lower()
    for word in _FORBIDDEN_WORDS:
        if word in lowered:
            raise DeckValueError(f"{what} {value!r} contains {word!r}, which is not allowed")
    for char in _FORBIDDEN_CHARS:
        if char in value:
            raise DeckValueError(f"{what} {value!r} contains {char!r}, which is not allowed")
    return value


def check_identifier(value: str, what: str) -> str:
    """Check a name used as a LIGGGHTS ID (``[A-Za-z0-9_]+``, no command words).

    Examples
    --------
    >>> check_identifier("hopper_1", "mesh name")
    'hopper_1'
    """
    check_text(value, what)
    if not _IDENTIFIER.fullmatch(value):
        raise DeckValueError(f"{what} {value!r} must match [A-Za-z0-9_]+")
    return value


def _number(value: Any, what: str, *, positive: bool = False, nonneg: bool = False) -> float:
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


def _integer(value: Any, what: str, *, minimum: int = 1) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or value < minimum:
        raise SceneError(f"{what} must be an integer >= {minimum}, got {value!r}")
    return int(value)


def _vector(value: Any, what: str, n: int = 3) -> tuple[float, ...]:
    if isinstance(value, (str, bytes)) or not isinstance(value, Sequence) or len(value) != n:
        raise SceneError(f"{what} must be a sequence of {n} numbers, got {value!r}")
    return tuple(_number(v, f"{what}[{i}]") for i, v in enumerate(value))


def _choice(value: Any, what: str, choices: Sequence[Any]) -> Any:
    if value not in choices:
        raise SceneError(f"{what} must be one of {list(choices)}, got {value!r}")
    return value


def _set(obj: Any, name: str, value: Any) -> None:
    object.__setattr__(obj, name, value)


def _material(value: Any, what: str) -> Material:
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
            return _material(base, what).replace(**data)
        try:
            return Material(**data)
        except TypeError as exc:
            raise SceneError(f"{what}: {exc}") from None
    raise SceneError(f"{what} must be a Material, a material name or a table, got {value!r}")


# --------------------------------------------------------------------------- geometry


@dataclasses.dataclass(frozen=True)
class Box:
    """An axis-aligned box ``lo`` .. ``hi`` (m).

    Examples
    --------
    >>> Box((0, 0, 0), (1, 1, 2)).hi
    (1.0, 1.0, 2.0)
    """

    lo: tuple[float, float, float]
    hi: tuple[float, float, float]
    kind = "box"

    def __post_init__(self) -> None:
        _set(self, "lo", _vector(self.lo, "Box.lo"))
        _set(self, "hi", _vector(self.hi, "Box.hi"))
        if any(h <= lo for lo, h in zip(self.lo, self.hi, strict=False)):
            raise SceneError(f"Box.hi {self.hi} must exceed Box.lo {self.lo} on every axis")

    @property
    def height(self) -> float:
        return self.hi[2] - self.lo[2]


@dataclasses.dataclass(frozen=True)
class Cylinder:
    """A cylinder along ``axis`` with ``center`` (the other two coordinates), ``radius``
    and extent ``lo`` .. ``hi`` along the axis (m).

    Examples
    --------
    >>> Cylinder("z", (0, 0), 0.05, 0.0, 0.2).radius
    0.05
    """

    axis: str
    center: tuple[float, float]
    radius: float
    lo: float
    hi: float
    kind = "cylinder"

    def __post_init__(self) -> None:
        _choice(self.axis, "Cylinder.axis", ("x", "y", "z"))
        _set(self, "center", _vector(self.center, "Cylinder.center", 2))
        _set(self, "radius", _number(self.radius, "Cylinder.radius", positive=True))
        _set(self, "lo", _number(self.lo, "Cylinder.lo"))
        _set(self, "hi", _number(self.hi, "Cylinder.hi"))
        if self.hi <= self.lo:
            raise SceneError(f"Cylinder.hi {self.hi} must exceed Cylinder.lo {self.lo}")

    @property
    def height(self) -> float:
        return self.hi - self.lo


Region = Box | Cylinder


def _region(value: Any, what: str) -> Region:
    if isinstance(value, (Box, Cylinder)):
        return value
    if isinstance(value, dict):
        data = dict(value)
        kind = data.pop("kind", "box")
        cls = {"box": Box, "cylinder": Cylinder}.get(kind)
        if cls is None:
            raise SceneError(f"{what}: unknown region kind {kind!r} (box, cylinder)")
        try:
            return cls(**data)
        except TypeError as exc:
            raise SceneError(f"{what}: {exc}") from None
    raise SceneError(f"{what} must be a Box or Cylinder, got {value!r}")


# --------------------------------------------------------------------------- radii


@dataclasses.dataclass(frozen=True)
class Constant:
    """One radius (m).

    Examples
    --------
    >>> Constant(0.001).bins()
    ((0.001,), (1.0,))
    """

    radius: float
    kind = "constant"

    def __post_init__(self) -> None:
        _set(self, "radius", _number(self.radius, "Constant.radius", positive=True))

    def bins(self) -> tuple[tuple[float, ...], tuple[float, ...]]:
        """Radii and number fractions written to the deck."""
        return (self.radius,), (1.0,)


@dataclasses.dataclass(frozen=True)
class Discrete:
    """Several radii (m) with number fractions ``weights`` (normalised to 1).

    Examples
    --------
    >>> Discrete((0.001, 0.002), (1, 3)).bins()
    ((0.001, 0.002), (0.25, 0.75))
    """

    radii: tuple[float, ...]
    weights: tuple[float, ...]
    kind = "discrete"

    def __post_init__(self) -> None:
        if len(self.radii) == 0 or len(self.radii) != len(self.weights):
            raise SceneError("Discrete needs as many weights as radii (at least one)")
        _set(self, "radii", _vector(self.radii, "Discrete.radii", len(self.radii)))
        _set(self, "weights", _vector(self.weights, "Discrete.weights", len(self.weights)))
        if any(r <= 0 for r in self.radii) or any(w < 0 for w in self.weights):
            raise SceneError("Discrete radii must be > 0 and weights >= 0")
        if sum(self.weights) <= 0:
            raise SceneError("Discrete weights must not all be zero")

    def bins(self) -> tuple[tuple[float, ...], tuple[float, ...]]:
        """Radii and number fractions written to the deck."""
        total = sum(self.weights)
        return self.radii, tuple(w / total for w in self.weights)


# LIGGGHTS-PUBLIC 3.8 templates only take constant radii, so continuous
# distributions are written as 5 discrete classes at mean + k*std, k = -2..2,
# with Gaussian number weights (clipped at 3 % of the mean, never <= 0).
_Z = (-2.0, -1.0, 0.0, 1.0, 2.0)
_ZW = tuple(math.exp(-0.5 * z * z) for z in _Z)


def _normal_bins(values: Sequence[float]) -> tuple[tuple[float, ...], tuple[float, ...]]:
    total = sum(_ZW)
    return tuple(values), tuple(w / total for w in _ZW)


@dataclasses.dataclass(frozen=True)
class Gaussian:
    """Normal radius distribution (number based), ``mean`` and ``std`` in m.

    Written as five radius classes at ``mean + k*std`` (k = -2..2) with normal weights.

    Examples
    --------
    >>> radii, weights = Gaussian(0.001, 0.0001).bins()
    >>> radii[2], round(sum(weights), 12)
    (0.001, 1.0)
    """

    mean: float
    std: float
    kind = "gaussian"

    def __post_init__(self) -> None:
        _set(self, "mean", _number(self.mean, "Gaussian.mean", positive=True))
        _set(self, "std", _number(self.std, "Gaussian.std", positive=True))
        if self.mean - 2 * self.std <= 0.03 * self.mean:
            raise SceneError("Gaussian.std too large: mean - 2*std must stay > 0")

    def bins(self) -> tuple[tuple[float, ...], tuple[float, ...]]:
        """Radii and number fractions written to the deck."""
        return _normal_bins([self.mean + z * self.std for z in _Z])


@dataclasses.dataclass(frozen=True)
class Lognormal:
    """Log-normal radius distribution: ``ln(r)`` has mean ``mu`` and std ``sigma``.

    Written as five radius classes at ``exp(mu + k*sigma)`` (k = -2..2).

    Examples
    --------
    >>> radii, _ = Lognormal(math.log(0.001), 0.1).bins()
    >>> round(radii[2], 9)
    0.001
    """

    mu: float
    sigma: float
    kind = "lognormal"

    def __post_init__(self) -> None:
        _set(self, "mu", _number(self.mu, "Lognormal.mu"))
        _set(self, "sigma", _number(self.sigma, "Lognormal.sigma", positive=True))

    def bins(self) -> tuple[tuple[float, ...], tuple[float, ...]]:
        """Radii and number fractions written to the deck."""
        return _normal_bins([math.exp(self.mu + z * self.sigma) for z in _Z])


RadiusDistribution = Constant | Discrete | Gaussian | Lognormal
_RADIUS_KINDS = {c.kind: c for c in (Constant, Discrete, Gaussian, Lognormal)}


def _radius(value: Any, what: str) -> RadiusDistribution:
    if isinstance(value, tuple(_RADIUS_KINDS.values())):
        return value
    if isinstance(value, (int, float)) and not isinstance(value, bool):
        return Constant(value)
    if isinstance(value, dict):
        data = dict(value)
        cls = _RADIUS_KINDS.get(data.pop("kind", "constant"))
        if cls is None:
            raise SceneError(f"{what}: unknown radius kind; known: {sorted(_RADIUS_KINDS)}")
        try:
            return cls(**data)
        except TypeError as exc:
            raise SceneError(f"{what}: {exc}") from None
    raise SceneError(f"{what} must be a radius distribution, got {value!r}")


# --------------------------------------------------------------------------- parts


@dataclasses.dataclass(frozen=True)
class Species:
    """A kind of particle: its material, radius distribution and number fraction.

    Examples
    --------
    >>> Species("grain", "stearic_acid", Constant(0.001)).material.density
    997.164
    """

    name: str
    material: Material
    radius: RadiusDistribution
    fraction: float = 1.0

    def __post_init__(self) -> None:
        check_identifier(self.name, "species name")
        _set(self, "material", _material(self.material, f"species {self.name!r} material"))
        _set(self, "radius", _radius(self.radius, f"species {self.name!r} radius"))
        _set(self, "fraction", _number(self.fraction, "Species.fraction", positive=True))


@dataclasses.dataclass(frozen=True)
class Insertion:
    """How particles enter: ``pack`` (fill a region once, by ``count`` or
    ``volume_fraction``), ``rate`` (``count`` particles at ``rate`` per second into a
    region) or ``stream`` (``count`` at ``rate`` per second through the STL ``face``
    named in :attr:`Scene.meshes`, extruded by ``extrude_length``).

    Examples
    --------
    >>> Insertion("pack", region=Box((0, 0, 0), (1, 1, 1)), volume_fraction=0.3).kind
    'pack'
    """

    kind: str
    region: Region | None = None
    count: int | None = None
    volume_fraction: float | None = None
    rate: float | None = None
    face: str | None = None
    extrude_length: float | None = None
    velocity: tuple[float, float, float] = (0.0, 0.0, 0.0)
    insert_every: int | None = None

    def __post_init__(self) -> None:
        _choice(self.kind, "Insertion.kind", ("pack", "rate", "stream"))
        _set(self, "velocity", _vector(self.velocity, "Insertion.velocity"))
        if self.count is not None:
            _integer(self.count, "Insertion.count")
        if self.insert_every is not None:
            _integer(self.insert_every, "Insertion.insert_every")
        if self.kind in ("pack", "rate"):
            if self.region is None:
                raise SceneError(f"Insertion {self.kind!r} needs a region")
            _set(self, "region", _region(self.region, "Insertion.region"))
        if self.kind == "pack":
            if (self.count is None) == (self.volume_fraction is None):
                raise SceneError("Insertion 'pack' needs exactly one of count, volume_fraction")
            if self.volume_fraction is not None:
                vf = _number(self.volume_fraction, "Insertion.volume_fraction", positive=True)
                if vf >= 0.74:
                    raise SceneError("Insertion.volume_fraction must be < 0.74")
                _set(self, "volume_fraction", vf)
        else:
            if self.count is None or self.rate is None:
                raise SceneError(f"Insertion {self.kind!r} needs count and rate")
            _set(self, "rate", _number(self.rate, "Insertion.rate", positive=True))
        if self.kind == "stream":
            if self.face is None:
                raise SceneError("Insertion 'stream' needs face (the name of an STL mesh)")
            check_identifier(self.face, "Insertion.face")
            if self.extrude_length is not None:
                _set(
                    self,
                    "extrude_length",
                    _number(self.extrude_length, "Insertion.extrude_length", positive=True),
                )


@dataclasses.dataclass(frozen=True)
class Motion:
    """Prescribed mesh motion: ``linear`` (``velocity``), ``rotate`` (``origin``,
    ``axis``, ``period`` s) or ``wiggle`` (``amplitude`` vector, ``period`` s).

    Examples
    --------
    >>> Motion("rotate", origin=(0, 0, 0), axis=(0, 0, 1), period=2.0).period
    2.0
    """

    kind: str
    velocity: tuple[float, float, float] | None = None
    origin: tuple[float, float, float] | None = None
    axis: tuple[float, float, float] | None = None
    amplitude: tuple[float, float, float] | None = None
    period: float | None = None

    def __post_init__(self) -> None:
        _choice(self.kind, "Motion.kind", ("linear", "rotate", "wiggle"))
        need = {
            "linear": ("velocity",),
            "rotate": ("origin", "axis", "period"),
            "wiggle": ("amplitude", "period"),
        }[self.kind]
        for name in ("velocity", "origin", "axis", "amplitude", "period"):
            value = getattr(self, name)
            if name in need and value is None:
                raise SceneError(f"Motion {self.kind!r} needs {name}")
            if name not in need and value is not None:
                raise SceneError(f"Motion {self.kind!r} does not take {name}")
            if value is not None:
                if name == "period":
                    _set(self, name, _number(value, "Motion.period", positive=True))
                else:
                    _set(self, name, _vector(value, f"Motion.{name}"))


@dataclasses.dataclass(frozen=True)
class Mesh:
    """An STL surface: a granular wall (``wall=True``) or an insertion face.

    ``path`` must exist; ``scale``, ``translate`` (m) and ``rotate`` (axis vector,
    angle in degrees) are applied by LIGGGHTS on import. ``material=None`` uses the
    first species' material. ``stress=True`` makes it a ``mesh/surface/stress`` so
    mesh outputs can write wall stresses.

    Examples
    --------
    >>> Mesh("hopper", "hopper.stl", scale=1e-3, stress=True).scale
    0.001
    """

    name: str
    path: str
    scale: float = 1.0
    translate: tuple[float, float, float] = (0.0, 0.0, 0.0)
    rotate: tuple[tuple[float, float, float], float] | None = None
    material: Material | None = None
    motion: Motion | None = None
    wall: bool = True
    stress: bool = False

    def __post_init__(self) -> None:
        check_identifier(self.name, "mesh name")
        path = os.fspath(self.path)
        check_text(path, f"mesh {self.name!r} path")
        _set(self, "path", path)
        _set(self, "scale", _number(self.scale, "Mesh.scale", positive=True))
        _set(self, "translate", _vector(self.translate, "Mesh.translate"))
        if self.rotate is not None:
            if len(self.rotate) != 2:
                raise SceneError("Mesh.rotate must be (axis vector, angle in degrees)")
            axis = _vector(self.rotate[0], "Mesh.rotate axis")
            _set(self, "rotate", (axis, _number(self.rotate[1], "Mesh.rotate angle")))
        if self.material is not None:
            _set(self, "material", _material(self.material, f"mesh {self.name!r} material"))
        if isinstance(self.motion, dict):
            _set(self, "motion", Motion(**self.motion))
        if self.motion is not None and not isinstance(self.motion, Motion):
            raise SceneError(f"Mesh.motion must be a Motion, got {self.motion!r}")
        if self.motion is not None and not self.wall:
            raise SceneError("only wall meshes can move")


@dataclasses.dataclass(frozen=True)
class Wall:
    """A primitive wall: ``plane`` normal to ``axis`` at ``position``, or a
    ``cylinder`` along ``axis`` with ``radius`` and ``center`` (the other two coords).

    Examples
    --------
    >>> Wall("plane", "z", position=0.0).axis
    'z'
    """

    kind: str
    axis: str
    position: float | None = None
    radius: float | None = None
    center: tuple[float, float] = (0.0, 0.0)
    material: Material | None = None

    def __post_init__(self) -> None:
        _choice(self.kind, "Wall.kind", ("plane", "cylinder"))
        _choice(self.axis, "Wall.axis", ("x", "y", "z"))
        _set(self, "center", _vector(self.center, "Wall.center", 2))
        if self.kind == "plane":
            if self.position is None or self.radius is not None:
                raise SceneError("a plane Wall needs position (and no radius)")
            _set(self, "position", _number(self.position, "Wall.position"))
        else:
            if self.radius is None or self.position is not None:
                raise SceneError("a cylinder Wall needs radius (and no position)")
            _set(self, "radius", _number(self.radius, "Wall.radius", positive=True))
        if self.material is not None:
            _set(self, "material", _material(self.material, "wall material"))


@dataclasses.dataclass(frozen=True)
class Contact:
    """The contact model: normal ``hertz``/``hooke``, tangential ``history``/``no_history``,
    optional cohesion (``sjkr``, ``sjkr2``), rolling friction (``epsd2``, ``cdt``) and
    LIGGGHTS' ``limitForce`` (particle pairs only; LIGGGHTS refuses it on walls).

    Examples
    --------
    >>> Contact("hooke", cohesion="sjkr").cohesion
    'sjkr'
    """

    model: str = "hertz"
    tangential: str = "history"
    cohesion: str | None = None
    rolling: str | None = None
    limit_force: bool = False

    def __post_init__(self) -> None:
        _choice(self.model, "Contact.model", ("hertz", "hooke"))
        _choice(self.tangential, "Contact.tangential", ("history", "no_history"))
        _choice(self.cohesion, "Contact.cohesion", (None, "sjkr", "sjkr2"))
        _choice(self.rolling, "Contact.rolling", (None, "epsd2", "cdt"))
        _choice(self.limit_force, "Contact.limit_force", (True, False))


@dataclasses.dataclass(frozen=True)
class Output:
    """One output of a stage, every ``every`` steps: ``particles`` (``dump custom``
    text with ``columns``, or ``vtk``), ``mesh`` (``dump mesh/vtk`` with ``fields`` of
    the wall meshes) or ``contacts`` (``dump local`` of ``compute pair/gran/local``).

    Examples
    --------
    >>> Output("particles", 100, columns=("id", "x", "y", "z")).columns
    ('id', 'x', 'y', 'z')
    """

    kind: str
    every: int
    columns: tuple[str, ...] = DEFAULT_PARTICLE_COLUMNS
    format: str = "text"
    fields: tuple[str, ...] = ("id", "area")

    def __post_init__(self) -> None:
        _choice(self.kind, "Output.kind", ("particles", "mesh", "contacts"))
        _integer(self.every, "Output.every")
        _choice(self.format, "Output.format", ("text", "vtk"))
        _set(self, "columns", tuple(self.columns))
        _set(self, "fields", tuple(self.fields))
        for c in self.columns:
            _choice(c, "Output column", PARTICLE_COLUMNS)
        if self.kind == "particles" and "id" not in self.columns:
            raise SceneError("a particles output needs the 'id' column")
        for f in self.fields:
            _choice(f, "Output mesh field", MESH_FIELDS)


@dataclasses.dataclass(frozen=True)
class Stage:
    """A block of ``steps`` time steps. ``insert`` stages keep the insertion active (it is
    removed after the last one); ``settle`` and ``run`` just integrate. Each stage
    writes its own ``outputs``.

    Examples
    --------
    >>> Stage("settle", 2000, outputs=(Output("particles", 500),)).steps
    2000
    """

    kind: str
    steps: int
    outputs: tuple[Output, ...] = ()
    name: str | None = None

    def __post_init__(self) -> None:
        _choice(self.kind, "Stage.kind", ("insert", "settle", "run"))
        _integer(self.steps, "Stage.steps")
        outputs = tuple(Output(**o) if isinstance(o, dict) else o for o in self.outputs)
        if not all(isinstance(o, Output) for o in outputs):
            raise SceneError("Stage.outputs must be Output values")
        kinds = [o.kind for o in outputs]
        if len(set(kinds)) != len(kinds):
            raise SceneError("a stage has at most one output of each kind")
        _set(self, "outputs", outputs)
        if self.name is not None:
            check_identifier(self.name, "stage name")


# --------------------------------------------------------------------------- scene


@dataclasses.dataclass(frozen=True)
class Scene:
    """A whole LIGGGHTS simulation (see the module docstring for an example).

    Parameters
    ----------
    domain : Box or Cylinder
        The simulation box (a cylinder gives its bounding box to ``create_box``).
    species : tuple of Species
        Particle kinds, one LIGGGHTS atom type each (in order).
    insertion : Insertion
        How the particles enter.
    stages : tuple of Stage
        What is run, in order.
    contact : Contact
        The contact model.
    meshes, walls : tuple
        STL meshes and primitive walls.
    boundary : str
        LIGGGHTS boundary letters per axis, e.g. ``"f f f"`` or ``"p p f"``.
    gravity : tuple of float
        Gravity vector (m s-2); all zeros writes no gravity fix.
    dt : float or "auto"
        Time step (s). ``"auto"`` uses
        :func:`granxr.simulation.timestep.recommend_timestep` at ``v_max``.
    v_max : float, optional
        Largest expected particle speed (m s-1), for ``dt="auto"`` and the dt check;
        by default the free-fall speed over the domain height plus the insertion speed.
    seed : int
        One seed; every LIGGGHTS seed (primes > 10000) is derived from it.
    thermo_every : int
        Thermo output interval (steps); it also feeds the progress bar.
    name : str
        A label (used for deck comments and run names).

    Examples
    --------
    >>> scene = example_scene()
    >>> scene.total_steps, [s.name for s in scene.species], scene.boundary
    (3000, ['grain'], 'f f f')
    """

    domain: Region
    species: tuple[Species, ...]
    insertion: Insertion
    stages: tuple[Stage, ...]
    contact: Contact = Contact()
    meshes: tuple[Mesh, ...] = ()
    walls: tuple[Wall, ...] = ()
    boundary: str = "f f f"
    gravity: tuple[float, float, float] = (0.0, 0.0, -9.81)
    dt: float | str = "auto"
    v_max: float | None = None
    seed: int = 1
    thermo_every: int = 1000
    name: str = "scene"

    def __post_init__(self) -> None:
        _set(self, "domain", _region(self.domain, "Scene.domain"))
        _set(self, "species", _tuple_of(self.species, Species, "Scene.species"))
        if not self.species:
            raise SceneError("a Scene needs at least one species")
        _unique([s.name for s in self.species], "species name")
        if isinstance(self.insertion, dict):
            _set(self, "insertion", Insertion(**self.insertion))
        if not isinstance(self.insertion, Insertion):
            raise SceneError("Scene.insertion must be an Insertion")
        _set(self, "stages", _tuple_of(self.stages, Stage, "Scene.stages"))
        if not self.stages:
            raise SceneError("a Scene needs at least one stage")
        if isinstance(self.contact, dict):
            _set(self, "contact", Contact(**self.contact))
        _set(self, "meshes", _tuple_of(self.meshes, Mesh, "Scene.meshes"))
        _unique([m.name for m in self.meshes], "mesh name")
        _set(self, "walls", _tuple_of(self.walls, Wall, "Scene.walls"))
        letters = str(self.boundary).split()
        if len(letters) != 3 or any(b not in ("f", "p", "m", "s") for b in letters):
            raise SceneError(f"Scene.boundary must be 3 of f/p/m/s, got {self.boundary!r}")
        _set(self, "boundary", " ".join(letters))
        _set(self, "gravity", _vector(self.gravity, "Scene.gravity"))
        if self.dt != "auto":
            _set(self, "dt", _number(self.dt, "Scene.dt", positive=True))
        if self.v_max is not None:
            _set(self, "v_max", _number(self.v_max, "Scene.v_max", positive=True))
        _integer(self.seed, "Scene.seed", minimum=0)
        _integer(self.thermo_every, "Scene.thermo_every")
        check_identifier(self.name, "Scene.name")
        if self.insertion.kind == "stream":
            faces = {m.name: m for m in self.meshes}
            if self.insertion.face not in faces:
                raise SceneError(f"insertion face {self.insertion.face!r} is not a Scene mesh")
            if faces[self.insertion.face].wall:
                raise SceneError(f"insertion face {self.insertion.face!r} must have wall=False")
        names = [s.name or f"stage{i}" for i, s in enumerate(self.stages)]
        _unique(names, "stage name")
        if any(o.kind == "mesh" for st in self.stages for o in st.outputs):
            if not any(m.wall for m in self.meshes):
                raise SceneError("a mesh output needs at least one wall mesh")

    # -- derived values used by the deck writer and the time-step estimate

    @property
    def total_steps(self) -> int:
        """Number of time steps over all stages (e.g. ``example_scene().total_steps == 3000``)."""
        return sum(s.steps for s in self.stages)

    def stage_names(self) -> list[str]:
        """Stage names (``stage<i>`` where a stage has none)."""
        return [s.name or f"stage{i}" for i, s in enumerate(self.stages)]

    def type_materials(self) -> list[Material]:
        """Materials by LIGGGHTS atom type (index 0 is type 1).

        Species get types 1..n in order; a wall or mesh material that is no species'
        material gets the next free type.

        Examples
        --------
        >>> from granxr import params
        >>> s = example_scene(walls=(Wall("plane", "z", position=0.0, material=params.steel),))
        >>> len(s.type_materials()), s.type_of(params.steel)
        (2, 2)
        """
        materials = [s.material for s in self.species]
        for part in (*self.meshes, *self.walls):
            if part.material is not None and part.material not in materials:
                materials.append(part.material)
        return materials

    def type_of(self, material: Material | None) -> int:
        """The atom type of a wall/mesh material (``None``: type 1)."""
        if material is None:
            return 1
        return self.type_materials().index(material) + 1

    def radii(self) -> list[float]:
        """Every radius any species can have (``example_scene().radii() == [0.001]``)."""
        return sorted({r for s in self.species for r in s.radius.bins()[0]})

    def estimated_v_max(self) -> float:
        """``v_max`` if given, else free fall over the domain height plus insertion speed.

        Examples
        --------
        >>> round(example_scene().estimated_v_max(), 3)
        0.767
        """
        if self.v_max is not None:
            return self.v_max
        g = math.sqrt(sum(c * c for c in self.gravity))
        v_in = math.sqrt(sum(c * c for c in self.insertion.velocity))
        for m in self.meshes:
            if m.motion is not None and m.motion.velocity is not None:
                v_in = max(v_in, math.sqrt(sum(c * c for c in m.motion.velocity)))
        return max(math.sqrt(2.0 * g * self.domain.height) + v_in, 0.1)

    # -- editing, decks, files

    def replace(self, **changes: Any) -> Scene:
        """A copy with top-level fields changed (validated again).

        Examples
        --------
        >>> example_scene().replace(seed=11).seed
        11
        """
        return dataclasses.replace(self, **changes)

    def replace_path(self, path: str, value: Any) -> Scene:
        """A copy with the field at a dotted ``path`` set to ``value``.

        Paths look like ``"species[0].material.restitution"``, ``"dt"`` or
        ``"stages[1].steps"``; materials may be given by name.

        Examples
        --------
        >>> from granxr.simulation.scene import example_scene
        >>> example_scene().replace_path("stages[0].steps", 10).stages[0].steps
        10
        """
        return _set_path(self, _parse_path(path), value, path)

    def get_path(self, path: str) -> Any:
        """The value at a dotted ``path`` (see :meth:`replace_path`).

        Examples
        --------
        >>> example_scene().get_path("species[0].material.friction")
        0.5
        """
        obj: Any = self
        for name, index in _parse_path(path):
            obj = _get_field(obj, name, path)
            if index is not None:
                obj = _index(obj, index, path)
        return obj

    def to_deck(self, **kwargs: Any) -> str:
        """The LIGGGHTS input deck (see :func:`granxr.simulation.deck.to_deck`).

        Examples
        --------
        >>> example_scene().to_deck().count("\\nrun ")
        1
        """
        from granxr.simulation.deck import to_deck

        return to_deck(self, **kwargs)

    def to_dict(self) -> dict[str, Any]:
        """A plain, TOML-ready ``dict`` (materials by name where they are built-in).

        Examples
        --------
        >>> example_scene().to_dict()["insertion"]["kind"]
        'pack'
        """
        return _to_plain(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any], *, base_dir: str | os.PathLike | None = None) -> Scene:
        """Build a Scene from :meth:`to_dict` output (or a parsed TOML file).

        Relative mesh paths are taken relative to ``base_dir`` when given.

        Examples
        --------
        >>> Scene.from_dict(example_scene().to_dict()) == example_scene()
        True
        """
        data = dict(data)
        try:
            data["domain"] = _region(data["domain"], "domain")
            data["species"] = tuple(Species(**s) for s in data.get("species", ()))
            data["insertion"] = Insertion(**_region_field(data["insertion"]))
            data["stages"] = tuple(Stage(**s) for s in data.get("stages", ()))
            meshes = []
            for m in data.get("meshes", ()):
                m = dict(m)
                if base_dir is not None and not os.path.isabs(m["path"]):
                    m["path"] = os.path.normpath(os.path.join(os.fspath(base_dir), m["path"]))
                if "rotate" in m:
                    m["rotate"] = (tuple(m["rotate"]["axis"]), m["rotate"]["angle"])
                meshes.append(Mesh(**m))
            data["meshes"] = tuple(meshes)
            data["walls"] = tuple(Wall(**w) for w in data.get("walls", ()))
            if "contact" in data:
                data["contact"] = Contact(**data["contact"])
            return cls(**data)
        except (TypeError, KeyError) as exc:
            raise SceneError(f"invalid scene description: {exc!r}") from None

    def save(self, path: str | os.PathLike) -> Path:
        """Write the scene as TOML (atomically).

        Examples
        --------
        >>> import tempfile, pathlib
        >>> from granxr.simulation.scene import example_scene, load_scene
        >>> p = pathlib.Path(tempfile.mkdtemp()) / "scene.toml"
        >>> s = example_scene()
        >>> load_scene(s.save(p)) == s
        True
        """
        return write_atomic(path, toml_dumps(self.to_dict()))


def load_scene(path: str | os.PathLike) -> Scene:
    """Read a scene from a TOML file; mesh paths are relative to the file.

    Raises
    ------
    SceneError
        If the file is not valid TOML or not a valid scene (the message names the file).

    Examples
    --------
    >>> import tempfile, pathlib
    >>> path = example_scene().save(pathlib.Path(tempfile.mkdtemp()) / "s.toml")
    >>> load_scene(path).name
    'scene'
    """
    import tomllib

    path = Path(path)
    try:
        with open(path, "rb") as f:
            data = tomllib.load(f)
        return Scene.from_dict(data, base_dir=path.parent)
    except tomllib.TOMLDecodeError as exc:
        raise SceneError(f"{path}: not valid TOML: {exc}") from None
    except SceneError as exc:
        raise type(exc)(f"{path}: {exc}") from None


def example_scene(**changes: Any) -> Scene:
    """A tiny valid scene (50 soft glass grains poured into a box, 3000 steps) for docs and tests.

    Examples
    --------
    >>> example_scene().total_steps
    3000
    """
    from granxr import params

    scene = Scene(
        domain=Box((-0.01, -0.01, 0.0), (0.01, 0.01, 0.03)),
        species=(Species("grain", params.glass.replace(youngs_modulus=5e6), Constant(0.001)),),
        insertion=Insertion("pack", region=Box((-0.008, -0.008, 0.002), (0.008, 0.008, 0.028)),
                            count=50),
        walls=(Wall("plane", "z", position=0.0),
               *(Wall("plane", axis, position=p) for axis in "xy" for p in (-0.01, 0.01))),
        stages=(Stage("insert", 3000, outputs=(Output("particles", 500),), name="fill"),),
        dt=1e-5,
        seed=7,
        thermo_every=100,
    )  # fmt: skip
    return scene.replace(**changes) if changes else scene


# --------------------------------------------------------------------------- helpers


def _tuple_of(values: Any, cls: type, what: str) -> tuple:
    if isinstance(values, (str, bytes)) or not isinstance(values, Sequence):
        raise SceneError(f"{what} must be a sequence of {cls.__name__}")
    out = tuple(cls(**v) if isinstance(v, dict) else v for v in values)
    for v in out:
        if not isinstance(v, cls):
            raise SceneError(f"{what} must contain {cls.__name__} values, got {v!r}")
    return out


def _unique(names: list[str], what: str) -> None:
    seen = set()
    for n in names:
        if n in seen:
            raise SceneError(f"duplicate {what} {n!r}")
        seen.add(n)


def _region_field(data: dict) -> dict:
    data = dict(data)
    if "region" in data:
        data["region"] = _region(data["region"], "insertion region")
    return data


_PATH_TOKEN = re.compile(r"([A-Za-z_][A-Za-z0-9_]*)(?:\[(\d+)\])?")


def _parse_path(path: str) -> list[tuple[str, int | None]]:
    tokens = []
    for part in str(path).split("."):
        m = _PATH_TOKEN.fullmatch(part)
        if not m:
            raise SceneError(f"invalid parameter path {path!r} (e.g. 'species[0].radius.radius')")
        tokens.append((m.group(1), None if m.group(2) is None else int(m.group(2))))
    return tokens


def _get_field(obj: Any, name: str, path: str) -> Any:
    if not dataclasses.is_dataclass(obj) or name not in {f.name for f in dataclasses.fields(obj)}:
        raise SceneError(f"parameter path {path!r}: {type(obj).__name__} has no field {name!r}")
    return getattr(obj, name)


def _index(seq: Any, index: int, path: str) -> Any:
    if not isinstance(seq, tuple) or index >= len(seq):
        raise SceneError(f"parameter path {path!r}: index {index} out of range")
    return seq[index]


def _set_path(obj: Any, tokens: list[tuple[str, int | None]], value: Any, path: str) -> Any:
    (name, index), rest = tokens[0], tokens[1:]
    child = _get_field(obj, name, path)
    if index is not None:
        items = list(child) if isinstance(child, tuple) else None
        _index(child, index, path)
        items[index] = _set_path(items[index], rest, value, path) if rest else value
        new = tuple(items)
    else:
        if rest and child is None:
            raise SceneError(f"parameter path {path!r}: {name!r} is not set")
        new = _set_path(child, rest, value, path) if rest else value
    if isinstance(obj, Material):
        return obj.replace(**{name: new})
    return dataclasses.replace(obj, **{name: new})


def _to_plain(obj: Any) -> Any:
    if isinstance(obj, Material):
        for name, m in MATERIALS.items():
            if m == obj:
                return name
        return obj.to_dict()
    if dataclasses.is_dataclass(obj):
        out: dict[str, Any] = {}
        kind = getattr(type(obj), "kind", None)
        if isinstance(kind, str) and "kind" not in {f.name for f in dataclasses.fields(obj)}:
            out["kind"] = kind
        for f in dataclasses.fields(obj):
            value = getattr(obj, f.name)
            if value is None:
                continue
            if isinstance(obj, Mesh) and f.name == "rotate":
                out["rotate"] = {"axis": list(value[0]), "angle": value[1]}
                continue
            out[f.name] = _to_plain(value)
        return out
    if isinstance(obj, tuple):
        return [_to_plain(v) for v in obj]
    return obj


def write_atomic(path: str | os.PathLike, text: str) -> Path:
    """Write ``text`` to ``path`` through a temporary file in the same folder and a rename.

    A reader (or a crash) never sees a half-written file under the final name.

    Examples
    --------
    >>> import tempfile, pathlib
    >>> p = write_atomic(pathlib.Path(tempfile.mkdtemp()) / "a.txt", "hello")
    >>> p.read_text()
    'hello'
    """
    from granxr._atomic import atomic_path

    path = Path(path)
    with atomic_path(path, overwrite=True) as tmp:  # decks and markers are rewritten
        with open(tmp, "w", encoding="utf-8") as f:
            f.write(text)
            f.flush()
            os.fsync(f.fileno())  # on disk before the rename makes it visible
    return path


_BARE_KEY = re.compile(r"[A-Za-z0-9_-]+")


def toml_dumps(data: dict[str, Any]) -> str:
    """Serialise nested dicts/lists of str, int, float and bool as TOML.

    Enough for scenes (tables, arrays of tables, arrays of scalars); written here to
    avoid a dependency, read back with :mod:`tomllib`.

    Examples
    --------
    >>> print(toml_dumps({"a": 1, "b": {"c": [1.5, 2.0]}, "d": [{"e": "x"}]}).strip())
    a = 1
    <BLANKLINE>
    [b]
    c = [1.5, 2.0]
    <BLANKLINE>
    [[d]]
    e = "x"
    """
    lines: list[str] = []
    _toml_table(data, [], lines)
    return "\n".join(lines).lstrip("\n") + "\n"


def _toml_key(key: str) -> str:
    return key if _BARE_KEY.fullmatch(key) else _toml_value(key)


def _is_table_array(value: Any) -> bool:
    return isinstance(value, list) and bool(value) and all(isinstance(v, dict) for v in value)


def _toml_table(data: dict[str, Any], prefix: list[str], lines: list[str]) -> None:
    tables = []
    for key, value in data.items():
        if isinstance(value, dict) or _is_table_array(value):
            tables.append((key, value))
        else:
            lines.append(f"{_toml_key(key)} = {_toml_value(value)}")
    for key, value in tables:
        name = ".".join(_toml_key(k) for k in [*prefix, key])
        if isinstance(value, dict):
            lines.extend(["", f"[{name}]"])
            _toml_table(value, [*prefix, key], lines)
        else:
            for item in value:
                lines.extend(["", f"[[{name}]]"])
                _toml_table(item, [*prefix, key], lines)


def _toml_value(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        if not math.isfinite(value):
            raise SceneError(f"cannot write non-finite number {value!r} to TOML")
        return repr(value)
    if isinstance(value, str):
        escaped = value.replace("\\", "\\\\").replace('"', '\\"')
        escaped = "".join(c if c >= " " else f"\\u{ord(c):04x}" for c in escaped)
        return f'"{escaped}"'
    if isinstance(value, list):
        if any(isinstance(v, dict) for v in value):
            return "[" + ", ".join(_inline_table(v) for v in value) + "]"
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    if isinstance(value, dict):
        return _inline_table(value)
    raise SceneError(f"cannot write {type(value).__name__} {value!r} to TOML")


def _inline_table(value: dict[str, Any]) -> str:
    return "{" + ", ".join(f"{_toml_key(k)} = {_toml_value(v)}" for k, v in value.items()) + "}"
