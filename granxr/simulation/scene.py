"""A LIGGGHTS simulation described as validated, frozen dataclasses.

A :class:`Scene` holds everything a deck needs: the domain and its boundaries,
gravity, particle species (material + radius distribution + number fraction), one
insertion, STL meshes and primitive walls, the contact model and the stages (insert,
settle, run) with their outputs. Every part checks its values on construction, so a
bad scene fails where it is built, not inside LIGGGHTS. Scenes load from and save
to TOML (:func:`load_scene`, :meth:`Scene.save`); :meth:`Scene.to_deck` writes the
LIGGGHTS input (see :mod:`granxr.simulation.deck`).

The domain and insertion regions are the :mod:`granxr.regions` classes used for
analysis (:class:`~granxr.regions.Box`, and :class:`~granxr.regions.Cylinder` along x,
y or z; ``Cylinder.from_bounds(dim, (c1, c2), radius, lo, hi)`` is LIGGGHTS' form).
The parts live in :mod:`granxr.simulation.parts`, the radius distributions in
:mod:`granxr.simulation.distributions`; all are importable from here.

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
from pathlib import Path
from typing import Any

from granxr._atomic import write_atomic
from granxr.analysis.regions import Box, Cylinder
from granxr.errors import SceneError
from granxr.params import Material
from granxr.simulation._scene_checks import _check_heat, _check_monitoring_and_clumps
from granxr.simulation._scene_data import (
    _get_field,
    _height,
    _index,
    _parse_path,
    _region_field,
    _set_path,
    _to_plain,
    toml_dumps,
)
from granxr.simulation._validate import (
    Region,
    check_identifier,
    check_text,
    integer,
    number,
    scene_region,
    set_field,
    tuple_of,
    unique,
    vector,
)
from granxr.simulation.distributions import (
    Constant,
    Discrete,
    Gaussian,
    Lognormal,
    RadiusDistribution,
)
from granxr.simulation.parts import (
    DEFAULT_PARTICLE_COLUMNS,
    MESH_FIELDS,
    PARTICLE_COLUMNS,
    Contact,
    Heat,
    Insertion,
    Mesh,
    Motion,
    Output,
    Servo,
    Species,
    Stage,
    Wall,
    check_stage_actions,
)
from granxr.simulation.start import StartState, check_start

__all__ = [
    "Box",
    "Cylinder",
    "Region",
    "Constant",
    "Discrete",
    "Gaussian",
    "Lognormal",
    "RadiusDistribution",
    "Species",
    "Insertion",
    "Motion",
    "Servo",
    "Mesh",
    "Wall",
    "Contact",
    "Heat",
    "Output",
    "Stage",
    "StartState",
    "Scene",
    "load_scene",
    "example_scene",
    "check_text",
    "check_identifier",
    "write_atomic",
    "toml_dumps",
    "PARTICLE_COLUMNS",
    "DEFAULT_PARTICLE_COLUMNS",
    "MESH_FIELDS",
]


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
    insertion : Insertion or None
        How the particles enter (``None`` only with a ``start`` state: no insertion).
    stages : tuple of Stage
        What is run, in order.
    contact : Contact
        The contact model.
    heat : Heat, optional
        Heat conduction between particles (per-atom temperature ``f_Temp``, K).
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
    thermo_columns : tuple of str
        Extra thermo columns after ``step atoms ke c_rke``: LIGGGHTS keywords (``press``,
        ``time``, ... :data:`~granxr.simulation._validate.THERMO_KEYWORDS`) or compute, fix
        and variable values (``c_ID``, ``f_ID[k]``, ``v_name``) defined by a stage's
        ``extra_commands``; :func:`granxr.read_log` reads them back (LIGGGHTS prints
        ``f_avg`` as ``avg``, cut to 8 characters).
    fraction_basis : {"number", "mass"}
        What :attr:`Species.fraction` means: a number fraction (default;
        ``particledistribution/discrete/numberbased``) or a mass fraction
        (``.../massbased``; within a species the radius classes keep their number weights,
        turned into mass weights by r^3).
    restart_every : int, optional
        Write a LIGGGHTS restart file every this many steps (``post/restart.<step>``).
    restart_at_stage_ends : bool
        Write a restart file at the end of every stage (``post/restart_<stage>.restart``).
        Restart files let :func:`~granxr.simulation.restart.continue_run` go on after the
        run and :func:`~granxr.simulation.restart.resume_run` pick up a killed run.
    start : StartState, optional
        Start from the particles of a LIGGGHTS data file or a dump frame
        (:class:`~granxr.simulation.start.StartState`: ``read_data`` instead of
        ``create_box``) rather than from an empty box.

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
    restart_every: int | None = None
    restart_at_stage_ends: bool = False
    heat: Heat | None = None
    thermo_columns: tuple[str, ...] = ()
    fraction_basis: str = "number"
    start: StartState | None = None

    def __post_init__(self) -> None:
        set_field(self, "domain", scene_region(self.domain, "Scene.domain"))
        set_field(self, "species", tuple_of(self.species, Species, "Scene.species"))
        if not self.species:
            raise SceneError("a Scene needs at least one species")
        unique([s.name for s in self.species], "species name")
        if isinstance(self.insertion, dict):
            set_field(self, "insertion", Insertion(**self.insertion))
        if not isinstance(self.insertion, Insertion) and self.insertion is not None:
            raise SceneError("Scene.insertion must be an Insertion")
        set_field(self, "stages", tuple_of(self.stages, Stage, "Scene.stages"))
        if not self.stages:
            raise SceneError("a Scene needs at least one stage")
        if isinstance(self.contact, dict):
            set_field(self, "contact", Contact(**self.contact))
        set_field(self, "meshes", tuple_of(self.meshes, Mesh, "Scene.meshes"))
        unique([m.name for m in self.meshes], "mesh name")
        set_field(self, "walls", tuple_of(self.walls, Wall, "Scene.walls"))
        letters = str(self.boundary).split()
        if len(letters) != 3 or any(b not in ("f", "p", "m", "s") for b in letters):
            raise SceneError(f"Scene.boundary must be 3 of f/p/m/s, got {self.boundary!r}")
        set_field(self, "boundary", " ".join(letters))
        set_field(self, "gravity", vector(self.gravity, "Scene.gravity"))
        if self.dt != "auto":
            set_field(self, "dt", number(self.dt, "Scene.dt", positive=True))
        if self.v_max is not None:
            set_field(self, "v_max", number(self.v_max, "Scene.v_max", positive=True))
        integer(self.seed, "Scene.seed", minimum=0)
        integer(self.thermo_every, "Scene.thermo_every")
        check_start(self)  # before the checks that look at the insertion
        _check_heat(self)
        _check_monitoring_and_clumps(self)
        check_identifier(self.name, "Scene.name")
        if self.insertion is not None and self.insertion.species is not None:
            raise SceneError("Scene.insertion inserts every species; Insertion.species is "
                             "for a stage's own insertion (Stage.insertion)")  # fmt: skip
        if self.insertion is not None and self.insertion.kind == "stream":
            faces = {m.name: m for m in self.meshes}
            if self.insertion.face not in faces:
                raise SceneError(f"insertion face {self.insertion.face!r} is not a Scene mesh")
            if faces[self.insertion.face].wall:
                raise SceneError(f"insertion face {self.insertion.face!r} must have wall=False")
        names = [s.name or f"stage{i}" for i, s in enumerate(self.stages)]
        unique(names, "stage name")
        if any(o.kind == "mesh" for st in self.stages for o in st.outputs):
            if not any(m.wall for m in self.meshes):
                raise SceneError("a mesh output needs at least one wall mesh")
        if self.restart_every is not None:
            integer(self.restart_every, "Scene.restart_every")
        if self.restart_at_stage_ends not in (True, False):
            raise SceneError("Scene.restart_at_stage_ends must be True or False")
        check_stage_actions(self)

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
        v_in = max((math.sqrt(sum(c * c for c in ins.velocity))
                    for ins in (self.insertion, *(st.insertion for st in self.stages))
                    if ins is not None), default=0.0)  # fmt: skip
        for m in self.meshes:
            if m.motion is not None and m.motion.velocity is not None:
                v_in = max(v_in, math.sqrt(sum(c * c for c in m.motion.velocity)))
            if m.servo is not None:
                v_in = max(v_in, m.servo.vel_max)
        return max(math.sqrt(2.0 * g * _height(self.domain)) + v_in, 0.1)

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

        Relative mesh paths are taken relative to ``base_dir`` when given (else to the
        current directory).

        Examples
        --------
        >>> Scene.from_dict(example_scene().to_dict()) == example_scene()
        True
        """
        data = dict(data)
        try:
            data["domain"] = scene_region(data["domain"], "domain")
            data["species"] = tuple(Species(**s) for s in data.get("species", ()))
            data["insertion"] = (Insertion(**_region_field(data["insertion"]))
                                 if "insertion" in data else None)  # fmt: skip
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
        """Write the scene as TOML (atomically), so that it loads and runs from anywhere.

        A mesh path under the TOML file's folder is written relative to that folder
        (the folder can be moved or copied whole); any other mesh path is written
        absolute. :func:`load_scene` resolves relative paths against the file's folder.

        Examples
        --------
        >>> import tempfile, pathlib
        >>> from granxr.simulation.scene import example_scene, load_scene
        >>> p = pathlib.Path(tempfile.mkdtemp()) / "scene.toml"
        >>> s = example_scene()
        >>> load_scene(s.save(p)) == s
        True
        """
        data = self.to_dict()
        folder = os.path.abspath(os.path.dirname(os.path.abspath(path)))
        for mesh in data.get("meshes", ()):
            mesh["path"] = _saved_path(mesh["path"], folder)
        return write_atomic(path, toml_dumps(data))


def _saved_path(path: str, folder: str) -> str:
    """``path`` (absolute) as a scene file in ``folder`` stores it: relative (with ``/``)
    when it lies under ``folder``, else absolute."""
    if os.path.commonpath([path, folder]) == folder:
        return Path(os.path.relpath(path, folder)).as_posix()
    return path


def load_scene(path: str | os.PathLike) -> Scene:
    """Read a scene from a TOML file; relative mesh paths are relative to the file's folder.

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
