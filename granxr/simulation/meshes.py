"""Boundaries of a scene: STL :class:`Mesh` walls with prescribed :class:`Motion` or a
force-controlled :class:`Servo`, and primary :class:`Wall` planes and cylinders. Validated,
frozen dataclasses, re-exported by :mod:`granxr.simulation.parts` and
:mod:`granxr.simulation.scene`.

Examples
--------
>>> from granxr.simulation.meshes import Motion
>>> Motion("linear", velocity=(0, 0, -0.1)).velocity
(0.0, 0.0, -0.1)
"""

from __future__ import annotations

import dataclasses
import os

from granxr.errors import SceneError
from granxr.params import Material
from granxr.simulation._validate import (
    check_identifier,
    check_text,
    choice,
    material,
    number,
    set_field,
    vector,
)

__all__ = ["Motion", "Servo", "Mesh", "Wall"]


@dataclasses.dataclass(frozen=True)
class Motion:
    """Prescribed mesh motion: ``linear`` (``velocity``), ``rotate`` (``origin``,
    ``axis``, ``period`` s), ``wiggle`` (``amplitude`` vector, ``period`` s), or a
    vibration: ``viblin`` (along ``axis``, ``amplitude`` m, ``period`` s, ``phase`` rad)
    or ``vibrot`` (about ``axis`` through ``origin``, ``amplitude`` rad, ``period`` s,
    ``phase`` rad): LIGGGHTS' ``fix move/mesh ... viblin/vibrot ... order 1``.

    Examples
    --------
    >>> Motion("rotate", origin=(0, 0, 0), axis=(0, 0, 1), period=2.0).period
    2.0
    >>> Motion("viblin", axis=(0, 0, 1), amplitude=1e-3, period=0.01).amplitude
    0.001
    """

    kind: str
    velocity: tuple[float, float, float] | None = None
    origin: tuple[float, float, float] | None = None
    axis: tuple[float, float, float] | None = None
    amplitude: tuple[float, float, float] | float | None = None
    period: float | None = None
    phase: float | None = None

    def __post_init__(self) -> None:
        choice(self.kind, "Motion.kind", ("linear", "rotate", "wiggle", "viblin", "vibrot"))
        need = {
            "linear": ("velocity",),
            "rotate": ("origin", "axis", "period"),
            "wiggle": ("amplitude", "period"),
            "viblin": ("axis", "amplitude", "period"),
            "vibrot": ("origin", "axis", "amplitude", "period"),
        }[self.kind]
        optional = ("phase",) if self.kind in ("viblin", "vibrot") else ()
        for name in ("velocity", "origin", "axis", "amplitude", "period", "phase"):
            value = getattr(self, name)
            if name in need and value is None:
                raise SceneError(f"Motion {self.kind!r} needs {name}")
            if name not in need + optional and value is not None:
                raise SceneError(f"Motion {self.kind!r} does not take {name}")
            if value is None:
                continue
            if name == "period":
                set_field(self, name, number(value, "Motion.period", positive=True))
            elif name == "phase" or (name == "amplitude" and self.kind != "wiggle"):
                set_field(self, name, number(value, f"Motion.{name}"))
            else:
                set_field(self, name, vector(value, f"Motion.{name}"))
        if self.axis is not None and not any(self.axis):
            raise SceneError(f"Motion {self.kind!r} axis must not be zero")


@dataclasses.dataclass(frozen=True)
class Servo:
    """A servo wall: LIGGGHTS' ``fix mesh/surface/stress/servo`` moves the mesh along
    ``axis`` (at most ``vel_max`` m/s) until the particles' force on it is ``target_force``
    (N; LIGGGHTS' ``target_val``: a negative value moves the wall towards ``-axis`` and
    presses with ``|target_force|``), by a PID controller (``kp``, ``ki``, ``kd``; LIGGGHTS'
    defaults 0.01, 0, 0). ``com`` is the mesh's centre after its scale/move/rotate (m).
    A stage can change the target or stop and restart the servo (:attr:`Stage.servo`).

    Examples
    --------
    >>> Servo(target_force=-0.05, axis=(0, 0, 1), com=(0, 0, 0.029), vel_max=0.2).kp
    0.01
    """

    target_force: float
    axis: tuple[float, float, float]
    com: tuple[float, float, float]
    vel_max: float
    kp: float = 0.01
    ki: float = 0.0
    kd: float = 0.0

    def __post_init__(self) -> None:
        set_field(self, "target_force", number(self.target_force, "Servo.target_force"))
        set_field(self, "axis", vector(self.axis, "Servo.axis"))
        if not any(self.axis):
            raise SceneError("Servo.axis must not be zero")
        set_field(self, "com", vector(self.com, "Servo.com"))
        set_field(self, "vel_max", number(self.vel_max, "Servo.vel_max", positive=True))
        for name in ("kp", "ki", "kd"):
            set_field(self, name, number(getattr(self, name), f"Servo.{name}", nonneg=True))


@dataclasses.dataclass(frozen=True)
class Mesh:
    """An STL surface: a granular wall (``wall=True``) or an insertion face.

    ``path`` is kept absolute: a relative one is taken relative to the current
    directory when the Mesh is made (in a TOML scene, relative to the TOML file's
    folder, see :func:`~granxr.simulation.scene.load_scene`). It must exist when the
    deck is written. ``scale``, ``translate`` (m) and ``rotate`` (axis vector,
    angle in degrees) are applied by LIGGGHTS on import. ``material=None`` uses the
    first species' material. ``stress=True`` makes it a ``mesh/surface/stress`` so
    mesh outputs can write wall stresses. ``servo`` (a :class:`Servo`) makes it a servo
    wall (``mesh/surface/stress/servo``): LIGGGHTS moves it to hold a target force.
    ``temperature`` (K, needs :attr:`Scene.heat <granxr.simulation.scene.Scene.heat>`) holds
    a wall mesh at that fixed temperature: it exchanges heat with the particles touching it
    (LIGGGHTS' ``fix mesh/surface ... temperature``); without it the mesh is adiabatic.
    ``conductivity`` (W m-1 K-1, needs ``temperature`` and a ``material`` no species has) is
    the thermal conductivity of its atom type, which LIGGGHTS combines with the particle's
    for the heat flow through a contact (without it: the first species' conductivity).

    Examples
    --------
    >>> import os
    >>> m = Mesh("hopper", "hopper.stl", scale=1e-3, stress=True)
    >>> m.scale, m.path == os.path.join(os.getcwd(), "hopper.stl")
    (0.001, True)
    >>> from granxr import params
    >>> Mesh("plate", "plate.stl", material=params.steel, temperature=350.0,
    ...      conductivity=50.0).conductivity
    50.0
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
    servo: Servo | None = None
    temperature: float | None = None
    conductivity: float | None = None

    def __post_init__(self) -> None:
        check_identifier(self.name, "mesh name")
        path = os.fspath(self.path)
        check_text(path, f"mesh {self.name!r} path")
        set_field(self, "path", os.path.abspath(path))
        set_field(self, "scale", number(self.scale, "Mesh.scale", positive=True))
        set_field(self, "translate", vector(self.translate, "Mesh.translate"))
        if self.rotate is not None:
            if len(self.rotate) != 2:
                raise SceneError("Mesh.rotate must be (axis vector, angle in degrees)")
            axis = vector(self.rotate[0], "Mesh.rotate axis")
            set_field(self, "rotate", (axis, number(self.rotate[1], "Mesh.rotate angle")))
        if self.material is not None:
            set_field(self, "material", material(self.material, f"mesh {self.name!r} material"))
        if isinstance(self.motion, dict):
            set_field(self, "motion", Motion(**self.motion))
        if self.motion is not None and not isinstance(self.motion, Motion):
            raise SceneError(f"Mesh.motion must be a Motion, got {self.motion!r}")
        if self.motion is not None and not self.wall:
            raise SceneError("only wall meshes can move")
        if isinstance(self.servo, dict):
            set_field(self, "servo", Servo(**self.servo))
        if self.servo is not None:
            if not isinstance(self.servo, Servo):
                raise SceneError(f"Mesh.servo must be a Servo, got {self.servo!r}")
            if self.motion is not None or not self.wall:
                raise SceneError(
                    f"mesh {self.name!r}: a servo wall is a wall mesh without "
                    "motion (LIGGGHTS moves it; no fix move/mesh with it)"
                )
        if self.temperature is not None:
            if not self.wall:
                raise SceneError(f"mesh {self.name!r}: only a wall mesh can have a temperature")
            set_field(self, "temperature", _temperature(self.temperature, f"mesh {self.name!r}"))
        _check_conductivity(self, f"mesh {self.name!r}")


@dataclasses.dataclass(frozen=True)
class Wall:
    """A primitive wall: ``plane`` normal to ``axis`` at ``position``, or a
    ``cylinder`` along ``axis`` with ``radius`` and ``center`` (the other two coords).

    Examples
    --------
    >>> Wall("plane", "z", position=0.0).axis
    'z'
    >>> Wall("plane", "z", position=0.0, temperature=400.0).temperature
    400.0
    >>> from granxr import params
    >>> Wall("plane", "z", position=0.0, temperature=400.0, conductivity=50.0,
    ...      material=params.steel).conductivity
    50.0

    A ``name`` lets a stage remove the wall (:attr:`Stage.remove`); the deck's fix
    stays ``wall<i>`` (its index in :attr:`Scene.walls`). ``temperature`` (K, needs
    :attr:`Scene.heat <granxr.simulation.scene.Scene.heat>`) holds the wall at that fixed
    temperature: it exchanges heat with the particles touching it (LIGGGHTS' ``fix wall/gran
    ... temperature``); without it the wall is adiabatic. ``conductivity`` (W m-1 K-1, needs
    ``temperature`` and a ``material`` no species has) is the thermal conductivity of its atom
    type, which LIGGGHTS combines with the particle's for the heat flow through a contact
    (without it: the first species' conductivity).
    """

    kind: str
    axis: str
    position: float | None = None
    radius: float | None = None
    center: tuple[float, float] = (0.0, 0.0)
    material: Material | None = None
    name: str | None = None
    temperature: float | None = None
    conductivity: float | None = None

    def __post_init__(self) -> None:
        if self.name is not None:
            check_identifier(self.name, "wall name")
        what = f"wall {self.name!r}" if self.name else "wall"
        if self.temperature is not None:
            set_field(self, "temperature", _temperature(self.temperature, what))
        _check_conductivity(self, what)
        choice(self.kind, "Wall.kind", ("plane", "cylinder"))
        choice(self.axis, "Wall.axis", ("x", "y", "z"))
        set_field(self, "center", vector(self.center, "Wall.center", 2))
        if self.kind == "plane":
            if self.position is None or self.radius is not None:
                raise SceneError("a plane Wall needs position (and no radius)")
            set_field(self, "position", number(self.position, "Wall.position"))
        else:
            if self.radius is None or self.position is not None:
                raise SceneError("a cylinder Wall needs radius (and no position)")
            set_field(self, "radius", number(self.radius, "Wall.radius", positive=True))
        if self.material is not None:
            set_field(self, "material", material(self.material, "wall material"))


def _temperature(value, what: str) -> float:
    """A wall's fixed temperature: a finite number of kelvin above 0."""
    return number(value, f"{what} temperature (K)", positive=True)


def _check_conductivity(part, what: str) -> None:
    """A wall's or mesh's thermal conductivity: > 0, only with a fixed temperature (an
    adiabatic part exchanges no heat) and a material of its own (the scene checks that no
    species has it: :func:`~granxr.simulation._scene_checks.wall_conductivities`)."""
    if part.conductivity is None:
        return
    value = number(part.conductivity, f"{what} conductivity (W m-1 K-1)", positive=True)
    if part.temperature is None:
        raise SceneError(f"{what}: a conductivity needs a temperature (without one it is "
                         "adiabatic and exchanges no heat)")  # fmt: skip
    if part.material is None:
        raise SceneError(
            f"{what}: a conductivity needs a material (the conductivity is its atom type's; "
            "without a material it has the first species' type)"
        )
    set_field(part, "conductivity", value)
