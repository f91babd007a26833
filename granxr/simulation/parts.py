"""The parts of a scene: the contact model, heat, outputs and stages (validated, frozen
dataclasses), and the species, insertion, meshes and walls of
:mod:`granxr.simulation.species` and :mod:`granxr.simulation.meshes` (re-exported here).

They are gathered by :class:`granxr.simulation.scene.Scene` (and importable from there).
Regions are :class:`granxr.regions.Box` and :class:`granxr.regions.Cylinder`; radius
distributions live in :mod:`granxr.simulation.distributions`.

Examples
--------
>>> from granxr.regions import Box
>>> from granxr.simulation.parts import Insertion, Output, Stage
>>> Insertion("pack", region=Box((0, 0, 0), (1, 1, 1)), count=10).region.volume
1.0
>>> Stage("settle", 100, outputs=(Output("particles", 50),)).outputs[0].columns[:4]
('id', 'type', 'x', 'y')
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping

from granxr.errors import SceneError
from granxr.simulation._validate import (
    check_column,
    check_command,
    check_identifier,
    choice,
    integer,
    number,
    set_field,
    vector,
)
from granxr.simulation.meshes import Mesh, Motion, Servo, Wall
from granxr.simulation.species import Clump, Insertion, Species

__all__ = [
    "Species",
    "Insertion",
    "Motion",
    "Servo",
    "Mesh",
    "Wall",
    "Contact",
    "Pair",
    "Heat",
    "HEAT_COLUMNS",
    "Output",
    "Stage",
    "Clump",
    "check_stage_actions",
    "wall_names",
    "PARTICLE_COLUMNS",
    "DEFAULT_PARTICLE_COLUMNS",
    "MESH_FIELDS",
]

# Per-atom columns a particles output may ask for (plain attributes, no computes).
PARTICLE_COLUMNS = (
    "id", "type", "x", "y", "z", "ix", "iy", "iz", "vx", "vy", "vz", "fx", "fy", "fz",
    "omegax", "omegay", "omegaz", "tqx", "tqy", "tqz", "radius", "diameter", "mass", "mol",
)  # fmt: skip
DEFAULT_PARTICLE_COLUMNS = (
    "id", "type", "x", "y", "z", "vx", "vy", "vz", "fx", "fy", "fz",
    "omegax", "omegay", "omegaz", "radius", "mass",
)  # fmt: skip
MESH_FIELDS = ("id", "area", "vel", "stress", "stresscomponents", "owner")
# what a ``bodies`` output writes: one compute multisphere per property (ids ms_<property>)
BODY_PROPERTIES = ("id_multisphere", "xcm", "vcm", "omega", "quat", "masstotal")


@dataclasses.dataclass(frozen=True)
class Contact:
    """The contact model: normal ``model`` (``hertz``, ``hooke``, ``hooke/hysteresis``,
    ``luding``, ``thornton_ning``, ``hooke/stiffness``, ``hertz/stiffness``), tangential
    ``history``/``no_history``, optional cohesion (``sjkr``, ``sjkr2``,
    ``easo/capillary/viscous``, ``washino/capillary/viscous``; the last two act between
    particles only, walls are written without them as LIGGGHTS refuses them there), rolling
    friction (``epsd``, ``epsd2``, ``epsd3``, ``cdt``, ``luding``) and LIGGGHTS'
    ``limitForce`` (particle pairs only; LIGGGHTS refuses it on walls).

    ``properties`` holds the values a chosen model reads beyond the species' materials,
    under LIGGGHTS' ``fix property/global`` names (one number, written for every atom type
    or pair; ``None`` when the model needs none), e.g. ``{"surfaceEnergy": 0.1,
    "coefficientYieldRatio": 0.02}`` for ``thornton_ning``; every needed name must be given
    and no other (see
    ``docs/simulation.md``, "The full contact-model set").

    ``pairs`` (:class:`Pair` values) replaces the mixing rule's value of a pair matrix
    (restitution, friction, ...) for the pairs it names (species, walls or meshes); the
    pairs it does not name keep the arithmetic mean of the two materials' values. A
    ``Pair``'s ``properties`` replace the ``properties`` value of a ``peratomtypepair``
    property (``surfaceEnergy``, ``kn``, ...) for its pair, checked like it; a
    ``peratomtype`` or ``scalar`` one has no pair entries and is refused there.

    Examples
    --------
    >>> Contact("hooke", cohesion="sjkr").cohesion
    'sjkr'
    >>> Contact(pairs=[Pair("grain", "floor", restitution=0.3)]).pairs[0].restitution
    0.3
    >>> Contact("hertz", rolling="epsd3", properties={"rollingStiffness": 5}).properties
    {'rollingStiffness': 5.0}
    >>> c = Contact("thornton_ning", properties={"surfaceEnergy": 0.1,
    ...             "coefficientYieldRatio": 0.02},
    ...             pairs=[Pair("grain", "grain", properties={"surfaceEnergy": 0.3})])
    >>> c.pairs[0].properties
    {'surfaceEnergy': 0.3}
    >>> Contact("thornton_ning", properties={"surfaceEnergy": 0.1,
    ...         "coefficientYieldRatio": 0.02},
    ...         pairs=[Pair("a", "b", properties={"coefficientYieldRatio": 0.1})])
    Traceback (most recent call last):
    ...
    granxr.errors.SceneError: Pair('a', 'b').properties['coefficientYieldRatio'] is a peratomtype property of thornton_ning: it has no per-pair values (give it in Contact.properties)
    """  # noqa: E501

    model: str = "hertz"
    tangential: str = "history"
    cohesion: str | None = None
    rolling: str | None = None
    limit_force: bool = False
    properties: dict[str, float] | None = None
    pairs: tuple[Pair, ...] | None = None

    def __post_init__(self) -> None:
        from granxr.simulation import _models

        if self.pairs is not None:
            pairs = tuple(Pair(**p) if isinstance(p, dict) else p for p in self.pairs)
            if not pairs or not all(isinstance(p, Pair) for p in pairs):
                raise SceneError(f"Contact.pairs must be Pair values, got {self.pairs!r}")
            named = [frozenset((p.a, p.b)) for p in pairs]
            if len(set(named)) != len(named):
                raise SceneError("Contact.pairs names a pair twice (a pair is symmetric: "
                                 "give (a, b) once, not also (b, a))")  # fmt: skip
            set_field(self, "pairs", pairs)

        choice(self.model, "Contact.model", _models.NORMAL_MODELS)
        choice(self.tangential, "Contact.tangential", ("history", "no_history"))
        choice(self.cohesion, "Contact.cohesion", _models.COHESION_MODELS)
        choice(self.rolling, "Contact.rolling", _models.ROLLING_MODELS)
        values = _models.check_properties(
            self.properties or {}, self.model, self.rolling, self.cohesion)  # fmt: skip
        set_field(self, "properties", values or None)
        choice(self.limit_force, "Contact.limit_force", (True, False))
        for pair in self.pairs or ():
            self._check_pair_properties(pair, values)

    def _check_pair_properties(self, pair: Pair, values: dict[str, float]) -> None:
        """A Pair's properties: ``peratomtypepair`` ones the models read, within their
        bounds (:func:`~granxr.simulation._models.check_properties` on the contact's values
        with the pair's in place)."""
        from granxr.simulation import _models

        if not pair.properties:
            return
        what = " + ".join(str(m) for m in (self.model, self.rolling, self.cohesion) if m)
        styles = {
            p.name: p.style
            for p in _models.required_properties(self.model, self.rolling, self.cohesion)
        }
        for name in pair.properties:
            if name not in styles:
                raise SceneError(
                    f"Pair({pair.a!r}, {pair.b!r}).properties[{name!r}]: contact model {what} "
                    f"does not read it; it reads {', '.join(styles) or 'none'}"
                )
            if styles[name] != "peratomtypepair":
                raise SceneError(
                    f"Pair({pair.a!r}, {pair.b!r}).properties[{name!r}] is a {styles[name]} "
                    f"property of {what}: it has no per-pair values (give it in "
                    "Contact.properties)"
                )
        try:
            _models.check_properties({**values, **pair.properties}, self.model, self.rolling,
                                     self.cohesion)  # fmt: skip
        except SceneError as exc:
            raise SceneError(f"Pair({pair.a!r}, {pair.b!r}).properties: {exc}") from None


#: the :class:`Pair` values, as the Material attributes of the ``peratomtypepair`` matrices
PAIR_VALUES = ("restitution", "friction", "rolling_friction", "rolling_damping",
               "cohesion_energy_density")  # fmt: skip


@dataclasses.dataclass(frozen=True)
class Pair:
    """Explicit values of one pair of atom types in the ``peratomtypepair`` matrices, in
    place of the mixing rule's mean: ``a`` and ``b`` name a species, a wall (its ``name``, or
    ``wall<i>``) or a wall mesh; ``a == b`` sets a species' contacts with its own kind. The
    values (``None``: the mean) are those of :class:`~granxr.params.Material`: restitution
    in (0, 1], the others >= 0; each must be one the scene's deck writes (rolling values
    need ``Contact.rolling``, the cohesion energy density ``Contact.cohesion``).
    ``properties`` gives the pair's values of the contact model's ``peratomtypepair``
    properties (:attr:`Contact.properties` names, e.g. ``{"surfaceEnergy": 0.3}`` or
    ``{"kn": 2e3}``) in place of the one :attr:`Contact.properties` value; the
    :class:`Contact` checks them against its models and their bounds.
    A pair is symmetric: (a, b) is (b, a).

    Examples
    --------
    >>> Pair("grain", "floor", restitution=0.3, friction=0.2).friction
    0.2
    >>> Pair("grain", "floor", properties={"kn": 2000}).properties
    {'kn': 2000.0}
    """

    a: str
    b: str
    restitution: float | None = None
    friction: float | None = None
    rolling_friction: float | None = None
    rolling_damping: float | None = None
    cohesion_energy_density: float | None = None
    properties: dict[str, float] | None = None

    def __post_init__(self) -> None:
        for end in ("a", "b"):
            check_identifier(getattr(self, end), f"Pair.{end}")
        if self.properties is not None:
            if not isinstance(self.properties, Mapping) or not self.properties:
                raise SceneError(f"Pair({self.a!r}, {self.b!r}).properties must be a non-empty "
                                 f"table of name = number, got {self.properties!r}")  # fmt: skip
            props = {}
            for name, value in self.properties.items():
                check_identifier(name, f"Pair({self.a!r}, {self.b!r}).properties name")
                props[name] = number(value, f"Pair({self.a!r}, {self.b!r}).properties[{name!r}]")
            set_field(self, "properties", props)
        given = [name for name in PAIR_VALUES if getattr(self, name) is not None]
        if not given and not self.properties:
            raise SceneError(f"Pair({self.a!r}, {self.b!r}) gives no value (one of "
                             f"{', '.join(PAIR_VALUES)}, or properties)")  # fmt: skip
        for name in given:
            value = number(getattr(self, name), f"Pair({self.a!r}, {self.b!r}).{name}",
                           nonneg=True)  # fmt: skip
            if name == "restitution" and not 0.0 < value <= 1.0:
                raise SceneError(f"Pair({self.a!r}, {self.b!r}).restitution must be in (0, 1], "
                                 f"got {value!r}")  # fmt: skip
            set_field(self, name, value)

    def values(self) -> dict[str, float]:
        """The values given (``{name: value}``, Material attribute names)."""
        return {n: getattr(self, n) for n in PAIR_VALUES if getattr(self, n) is not None}


#: per-atom heat columns a particles output may ask for when the Scene has :class:`Heat`
HEAT_COLUMNS = ("f_Temp", "f_heatFlux")


@dataclasses.dataclass(frozen=True)
class Heat:
    """Heat conduction between particles: LIGGGHTS ``fix heat/gran/conduction`` with the
    per-atom temperature ``Temp`` (K). ``conductivity`` (W m-1 K-1, LIGGGHTS
    ``thermalConductivity``), ``capacity`` (J kg-1 K-1, ``thermalCapacity``) and the initial
    ``temperature`` (K) are one number for every species or a table species name -> number.

    Walls and meshes exchange no heat unless they have a fixed ``temperature``
    (:class:`Wall`, :class:`Mesh`); an atom type that only a wall uses gets the
    ``conductivity`` its walls give (``Wall(..., conductivity=)``, ``Mesh(...)``) or else
    the first species' values (LIGGGHTS reads its conductivity for the contacts with such a
    wall, with the particle's). Different initial temperatures per species need a
    ``pack`` insertion: the deck sets them (``set type ... property/atom Temp``) right after
    the insertion step, before the particles can touch (they are inserted without overlap).
    Dumps can then write ``f_Temp`` (K) and ``f_heatFlux`` (W).

    Examples
    --------
    >>> h = Heat(conductivity=1.0, capacity=800.0, temperature={"hot": 400.0, "cold": 300.0})
    >>> h.values("temperature", ["hot", "cold"])
    [400.0, 300.0]
    """

    conductivity: float | dict[str, float]
    capacity: float | dict[str, float]
    temperature: float | dict[str, float] = 293.15

    def __post_init__(self) -> None:
        for name in ("conductivity", "capacity", "temperature"):
            value = getattr(self, name)
            what = f"Heat.{name}"
            if isinstance(value, dict):
                if not value:
                    raise SceneError(f"{what} must not be an empty table")
                clean = {check_identifier(k, f"{what} species"): number(v, f"{what}[{k!r}]",
                                                                           positive=True)
                         for k, v in value.items()}  # fmt: skip
                set_field(self, name, clean)
            else:
                set_field(self, name, number(value, what, positive=True))

    def values(self, name: str, species: list[str]) -> list[float]:
        """``name`` (``conductivity``, ``capacity``, ``temperature``) per species, in order.

        Raises
        ------
        SceneError
            When a table misses a species or names one the scene does not have.

        Examples
        --------
        >>> Heat(1.0, {"a": 500.0}).values("capacity", ["a", "b"])
        Traceback (most recent call last):
        ...
        granxr.errors.SceneError: Heat.capacity has no value for species 'b'
        """
        value = getattr(self, name)
        if not isinstance(value, dict):
            return [value] * len(species)
        unknown = sorted(set(value) - set(species))
        if unknown:
            raise SceneError(f"Heat.{name} names species {unknown} the scene does not have")
        missing = [s for s in species if s not in value]
        if missing:
            raise SceneError(f"Heat.{name} has no value for species {missing[0]!r}")
        return [value[s] for s in species]


@dataclasses.dataclass(frozen=True)
class Output:
    """One output of a stage, every ``every`` steps: ``particles`` (``dump custom``
    text with ``columns``, or ``vtk``), ``mesh`` (``dump mesh/vtk`` with ``fields`` of
    the wall meshes), ``contacts`` (``dump local`` of ``compute pair/gran/local``) or
    ``bodies`` (``dump local`` of ``compute multisphere``: per clump id, centre, velocity,
    angular velocity, quaternion and mass; read with :func:`granxr.open_bodies`).

    ``extra_columns`` adds compute, fix and variable columns (``c_ke``, ``f_myfix``,
    ``v_name``, ``c_ID[k]``) to a text particles output; what they name must be made by the
    ``extra_commands`` of this stage or an earlier one (the Scene checks it). Columns granxr
    itself defines, such as the heat columns ``f_Temp`` and ``f_heatFlux`` (with
    ``Scene.heat``), go in ``columns``: one way to ask for each column.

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
    extra_columns: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        choice(self.kind, "Output.kind", ("particles", "mesh", "contacts", "bodies"))
        extra = tuple(check_column(c, "Output extra column") for c in self.extra_columns)
        set_field(self, "extra_columns", extra)
        own = [c for c in extra if c in HEAT_COLUMNS]
        if own:
            raise SceneError(
                f"Output.extra_columns {own}: granxr defines these with Scene.heat; put them in "
                "Output.columns"
            )
        if extra and (self.kind != "particles" or self.format != "text"):
            raise SceneError(
                "Output.extra_columns (compute/fix columns) need a particles "
                "output of format 'text'"
            )
        every = (*self.columns, *extra)
        if len(set(every)) != len(every):
            raise SceneError(f"Output columns repeat a name: {every}")
        integer(self.every, "Output.every")
        choice(self.format, "Output.format", ("text", "vtk"))
        set_field(self, "columns", tuple(self.columns))
        set_field(self, "fields", tuple(self.fields))
        for c in self.columns:
            choice(c, "Output column", (*PARTICLE_COLUMNS, *HEAT_COLUMNS))
        if self.kind == "particles" and "id" not in self.columns:
            raise SceneError("a particles output needs the 'id' column")
        for f in self.fields:
            choice(f, "Output mesh field", MESH_FIELDS)


@dataclasses.dataclass(frozen=True)
class Stage:
    """A block of ``steps`` time steps. ``insert`` stages keep the insertion active (it is
    removed after the last one); ``settle`` and ``run`` just integrate. Each stage
    writes its own ``outputs``.

    ``extra_commands`` are LIGGGHTS command lines for what granxr does not model,
    written at the start of the stage (before its dumps): each is checked by
    :func:`~granxr.simulation._validate.check_command` (no ``shell``, ``include``,
    ``python``, no ``$`` expansion, no quotes or ``#``; no ``run``, ``jump``, ``log``,
    ``timestep``, ``thermo_style``, ...; variables of style ``equal`` or ``atom`` only).

    Staged actions, each applied just before the stage's ``run`` and kept by the later
    stages: ``dt`` (a new ``timestep``), ``gravity`` (a new gravity vector; all zeros
    switches gravity off), ``remove`` (names of walls and meshes to take out: ``unfix``,
    e.g. a hopper stopper after filling), ``add`` (names of walls and wall meshes that
    only appear with this stage, e.g. a lid), ``motion`` (mesh name -> :class:`Motion`:
    starts, or replaces, that wall mesh's motion) and ``stop_motion`` (mesh names whose
    motion stops), ``servo`` (servo mesh name -> a new target force in N, or ``"stop"`` /
    ``"start"``: ``fix_modify target_val`` / ``integrate``), ``insertion`` (an
    :class:`Insertion` of this stage only, besides the scene's: ``fix ins_<stage>``,
    removed after the stage's run; its ``species`` may pick some species).
    :class:`~granxr.simulation.scene.Scene` checks that the names exist.

    Examples
    --------
    >>> Stage("settle", 2000, outputs=(Output("particles", 500),)).steps
    2000
    >>> st = Stage("run", 100, motion={"piston": {"kind": "linear", "velocity": (0, 0, -0.1)}},
    ...            remove=("stopper",), gravity=(0, 0, -1.62), dt=2e-6)
    >>> st.motion["piston"].velocity, st.remove, st.dt
    ((0.0, 0.0, -0.1), ('stopper',), 2e-06)
    """

    kind: str
    steps: int
    outputs: tuple[Output, ...] = ()
    name: str | None = None
    dt: float | None = None
    gravity: tuple[float, float, float] | None = None
    remove: tuple[str, ...] | None = None
    add: tuple[str, ...] | None = None
    motion: dict[str, Motion] | None = None
    stop_motion: tuple[str, ...] | None = None
    servo: dict[str, float | str] | None = None
    insertion: Insertion | None = None
    extra_commands: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        choice(self.kind, "Stage.kind", ("insert", "settle", "run"))
        integer(self.steps, "Stage.steps")
        if self.dt is not None:
            set_field(self, "dt", number(self.dt, "Stage.dt", positive=True))
        if self.gravity is not None:
            set_field(self, "gravity", vector(self.gravity, "Stage.gravity"))
        for field in ("remove", "add", "stop_motion"):
            names = getattr(self, field)
            if names is not None:
                if isinstance(names, str):
                    raise SceneError(f"Stage.{field} must be a sequence of names, got {names!r}")
                names = tuple(check_identifier(n, f"Stage.{field} name") for n in names)
                if len(set(names)) != len(names):
                    raise SceneError(f"Stage.{field} names a part twice: {names}")
                set_field(self, field, names)
        if self.motion is not None:
            if not isinstance(self.motion, dict):
                raise SceneError("Stage.motion must map mesh names to Motion values")
            motion = {}
            for mesh, m in self.motion.items():
                check_identifier(mesh, "Stage.motion mesh name")
                motion[mesh] = Motion(**m) if isinstance(m, dict) else m
                if not isinstance(motion[mesh], Motion):
                    raise SceneError(f"Stage.motion[{mesh!r}] must be a Motion, got {m!r}")
            set_field(self, "motion", motion)
        if isinstance(self.insertion, dict):
            set_field(self, "insertion", Insertion(**self.insertion))
        if self.insertion is not None and not isinstance(self.insertion, Insertion):
            raise SceneError(f"Stage.insertion must be an Insertion, got {self.insertion!r}")
        if self.servo is not None:
            if not isinstance(self.servo, dict):
                raise SceneError("Stage.servo must map servo mesh names to a target force, "
                                 "'stop' or 'start'")  # fmt: skip
            servo = {}
            for mesh, value in self.servo.items():
                check_identifier(mesh, "Stage.servo mesh name")
                if value in ("stop", "start"):
                    servo[mesh] = value
                else:
                    servo[mesh] = number(value, f"Stage.servo[{mesh!r}] target force")
            set_field(self, "servo", servo)
        outputs = tuple(Output(**o) if isinstance(o, dict) else o for o in self.outputs)
        if not all(isinstance(o, Output) for o in outputs):
            raise SceneError("Stage.outputs must be Output values")
        kinds = [o.kind for o in outputs]
        if len(set(kinds)) != len(kinds):
            raise SceneError("a stage has at most one output of each kind")
        set_field(self, "outputs", outputs)
        if self.name is not None:
            check_identifier(self.name, "stage name")
        if isinstance(self.extra_commands, str):
            raise SceneError("Stage.extra_commands must be a sequence of command lines")
        set_field(self, "extra_commands", tuple(
            check_command(c, f"stage {self.name or self.kind!r} extra_commands[{k}]")
            for k, c in enumerate(self.extra_commands)))  # fmt: skip


def wall_names(scene) -> list[str]:
    """The name of each primitive wall of ``scene``: its ``name``, else ``wall<i>``.

    Examples
    --------
    >>> from granxr.simulation.scene import example_scene
    >>> wall_names(example_scene())[:2]
    ['wall0', 'wall1']
    """
    return [w.name or f"wall{i}" for i, w in enumerate(scene.walls)]


def check_stage_actions(scene) -> None:
    """Check the staged actions of ``scene`` (:class:`Stage` ``remove``, ``motion``,
    ``stop_motion``) against its walls and meshes, in stage order.

    Raises
    ------
    SceneError
        For a name that is no wall or wall mesh (or one already removed), motion for a
        removed mesh, stopping a mesh that does not move, or a mesh output once a mesh
        is removed (LIGGGHTS' mesh dump lists every wall mesh).

    Examples
    --------
    >>> from granxr.simulation.scene import example_scene
    >>> s = example_scene(stages=(Stage("insert", 10), Stage("run", 10, remove=("wall9",))))
    Traceback (most recent call last):
    ...
    granxr.errors.SceneError: stage 'stage1' removes 'wall9', which is no wall or wall mesh of the scene (or was removed before)
    """  # noqa: E501
    walls = wall_names(scene)
    meshes = [m.name for m in scene.meshes if m.wall]
    taken = walls + [m.name for m in scene.meshes]
    if len(set(taken)) != len(taken):
        raise SceneError(f"wall and mesh names must differ from each other: {taken}")
    added = [n for st in scene.stages for n in (st.add or ())]
    if len(set(added)) != len(added):
        raise SceneError(f"a wall or mesh can be added by one stage only: {added}")
    present = (set(walls) | set(meshes)) - set(added)
    moving = {m.name for m in scene.meshes if m.motion is not None and m.name not in added}
    servos = {m.name for m in scene.meshes if getattr(m, "servo", None) is not None}
    for name, stage in zip(scene.stage_names(), scene.stages, strict=True):
        for part in stage.remove or ():
            if part not in present:
                raise SceneError(
                    f"stage {name!r} removes {part!r}, which is no wall or wall "
                    "mesh of the scene (or was removed before)"
                )
            present.discard(part)
            moving.discard(part)
        for part in stage.add or ():
            if part not in walls and part not in meshes:
                raise SceneError(f"stage {name!r} adds {part!r}, which is no wall or wall "
                                 "mesh of the scene")  # fmt: skip
            if part in (stage.remove or ()):
                raise SceneError(f"stage {name!r} both removes and adds {part!r}")
            present.add(part)
            if any(m.name == part and m.motion is not None for m in scene.meshes):
                moving.add(part)
        for mesh in (*(stage.stop_motion or ()), *(stage.motion or {})):
            if mesh not in meshes or mesh not in present or mesh in servos:
                raise SceneError(
                    f"stage {name!r} moves or stops {mesh!r}, which is no wall "
                    "mesh of the scene at that stage (or a servo wall)"
                )
        for mesh in getattr(stage, "servo", None) or {}:
            if mesh not in servos or mesh not in present:
                raise SceneError(
                    f"stage {name!r} changes the servo {mesh!r}, which is no "
                    "servo wall of the scene at that stage"
                )
        for mesh in stage.stop_motion or ():
            if mesh not in moving:
                raise SceneError(
                    f"stage {name!r} stops the motion of {mesh!r}, which does not move then"
                )
            moving.discard(mesh)
        moving |= set(stage.motion or {})
        ins = stage.insertion
        if ins is not None and ins.kind == "stream":
            faces = [m.name for m in scene.meshes if not m.wall]
            if ins.face not in faces:
                raise SceneError(f"stage {name!r}: insertion face {ins.face!r} is no mesh of "
                                 "the scene with wall=False")  # fmt: skip
        if ins is not None and ins.species is not None:
            unknown = sorted(set(ins.species) - {sp.name for sp in scene.species})
            if unknown:
                raise SceneError(f"stage {name!r}: insertion species {unknown} are no species "
                                 "of the scene")  # fmt: skip
        missing = [m for m in meshes if m not in present]
        if missing and any(o.kind == "mesh" for o in stage.outputs):
            raise SceneError(
                f"stage {name!r} has a mesh output while the wall mesh(es) "
                f"{missing} are not there (removed before, or added later); "
                "LIGGGHTS' mesh dump needs every wall mesh"
            )
