"""Scene → LIGGGHTS input deck (pure, deterministic text).

The deck contains only what the scene uses: no mesh fixes without meshes, no
cohesion or rolling-friction properties without those models, no
``characteristicVelocity`` unless the model is ``hooke``, no contact compute without
a contacts output. Every value is validated on the way in: numbers must be finite,
IDs match ``[A-Za-z0-9_]+``, mesh paths must exist and are written quoted (absolute),
and any string that could smuggle a command (a whole token ``shell``, ``python`` or
``include``; a newline, ``#``, ``&``, ``$`` or a quote anywhere) raises
:class:`granxr.errors.DeckValueError`; ``seashell`` or ``include_fines`` are plain names.

Mixing rule for pair properties
-------------------------------
Each LIGGGHTS atom type has one material (species first, then wall materials). The
``peratomtypepair`` matrices (restitution, friction, rolling friction, rolling
damping, cohesion energy density) use the **arithmetic mean** of the two materials'
values, ``p_ij = (p_i + p_j) / 2``, so the diagonal is each material's own value.
Young's modulus and Poisson's ratio are ``peratomtype`` (LIGGGHTS combines them into
the effective modulus itself); ``characteristicVelocity`` (Hooke only) is a single
scalar: the largest of the materials' values.

Stiff and soft materials
------------------------
In ``units si`` LIGGGHTS refuses a Young's modulus above 1e9 Pa unless the deck says
``hard_particles yes`` (and below 5e6 Pa without ``soft_particles yes``). The deck
writes each of these lines only when a material of the scene (species, walls or
meshes) needs it, so :data:`granxr.params.glass` and :data:`~granxr.params.steel`
run as they are and decks of in-range materials stay as they were.

Seeds
-----
LIGGGHTS needs primes > 10000. :func:`derive_seeds` turns the scene's one ``seed``
into as many distinct primes as the deck needs, always the same ones.

Examples
--------
>>> from granxr.simulation.scene import example_scene
>>> deck = example_scene().to_deck()
>>> "pair_style gran model hertz tangential history" in deck
True
>>> "mesh/surface" in deck, "cohesionEnergyDensity" in deck
(False, False)
"""

from __future__ import annotations

import hashlib
import math
import os
import re
import warnings
from typing import Any

from granxr.errors import DeckValueError
from granxr.simulation.parts import BODY_PROPERTIES
from granxr.simulation.scene import (
    Box,
    Cylinder,
    Scene,
    check_identifier,
    check_text,
)

__all__ = [
    "to_deck", "derive_seeds", "is_prime", "resolve_timestep", "output_files",
    "stage_restart_file", "RESTART_EVERY_FILE",
]  # fmt: skip

# LIGGGHTS 3.8 in units si: youngsModulus must lie in [5e6, 1e9] Pa unless the deck has
# `soft_particles yes` / `hard_particles yes` (checked when the pair style reads it)
_SI_SOFT_LIMIT = 5e6
_SI_HARD_LIMIT = 1e9

# columns of `compute pair/gran/local pos vel id force force_normal force_tangential
# torque history contactArea delta`: fixed order, 32 with tangential history
# (LIGGGHTS refuses `history` without a tangential history model: 29 columns then)
_CONTACT_KEYWORDS = {
    "history": "pos vel id force force_normal force_tangential torque history contactArea delta",
    "no_history": "pos vel id force force_normal force_tangential torque contactArea delta",
}
_CONTACT_COLUMNS = {"history": 32, "no_history": 29}


def is_prime(n: int) -> bool:
    """Deterministic primality test for the seed range (trial division).

    Examples
    --------
    >>> [is_prime(n) for n in (10007, 10009, 10011)]
    [True, True, False]
    """
    if n < 2:
        return False
    if n % 2 == 0:
        return n == 2
    for d in range(3, math.isqrt(n) + 1, 2):
        if n % d == 0:
            return False
    return True


def derive_seeds(seed: int, n: int) -> list[int]:
    """``n`` distinct primes in (10000, 2**31) derived from one ``seed``.

    Examples
    --------
    >>> seeds = derive_seeds(1, 3)
    >>> all(s > 10000 and is_prime(s) for s in seeds), len(set(seeds)), derive_seeds(1, 3) == seeds
    (True, 3, True)
    """
    out: list[int] = []
    k = 0
    while len(out) < n:
        digest = hashlib.sha256(f"granxr-seed:{seed}:{k}".encode()).digest()
        candidate = 10007 + int.from_bytes(digest[:4], "little") % (2**30)
        while not is_prime(candidate):
            candidate += 1
        if candidate not in out:
            out.append(candidate)
        k += 1
    return out


def _num(value: Any, what: str = "value") -> str:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise DeckValueError(f"{what} must be a number, got {value!r}")
    if isinstance(value, int):
        return str(value)
    if not math.isfinite(value):
        raise DeckValueError(f"{what} must be finite, got {value!r}")
    return repr(float(value))


def _nums(values, what: str = "value") -> str:
    return " ".join(_num(v, what) for v in values)


def _path(path: str, what: str) -> str:
    check_text(path, what)
    if not os.path.isfile(path):
        raise DeckValueError(f"{what} {path!r} does not exist")
    return '"' + os.path.abspath(path) + '"'


def _timestep_parts(scene: Scene) -> dict[str, Any]:
    """What the time-step rule sees of a scene: particle materials and radii, and the
    materials of the parts particles touch (primitive walls and wall meshes), with names."""
    type1 = scene.species[0].material  # a wall or mesh without a material has atom type 1
    touching = [
        *((f"wall {i} ({w.axis} {w.kind})", w.material) for i, w in enumerate(scene.walls)),
        *((f"mesh {m.name!r}", m.material) for m in scene.meshes if m.wall),
    ]
    return {
        "materials": [sp.material for sp in scene.species],
        "radii": scene.radii(),
        "walls": [mat if mat is not None else type1 for _, mat in touching],
        "species_names": [sp.name for sp in scene.species],
        "wall_names": [name for name, _ in touching],
    }


def _limiting_contact(parts: dict[str, Any], label) -> str:
    """A report's ``limiting_pair`` in the scene's names."""

    def particle(i_material: int, i_radius: int) -> str:
        name, radius = parts["species_names"][i_material], parts["radii"][i_radius]
        return f"species {name!r} (r = {radius:g} m)"

    (a, b) = label
    if b[0] == "wall":
        return f"{particle(*a)} on {parts['wall_names'][b[1]]} (R* = r, m* = m)"
    return f"{particle(*a)} against {particle(*b)}"


def resolve_timestep(scene: Scene) -> tuple[float, dict[str, Any]]:
    """The time step the deck uses, and how it was found.

    One rule gives both: the shortest contact time t_c (Hertz, or Hooke, with the reduced
    mass and radius at ``scene.estimated_v_max()``) over every pair of particle species and
    every species on every primitive wall and wall mesh (a flat partner of infinite mass:
    R* = r, m* = m, the wall's material in the effective modulus; a wall without a material
    is of the first species' material). ``dt="auto"`` is
    :func:`granxr.simulation.timestep.recommend_timestep` (t_c over the steps for an RMS
    restitution error of 1e-3 at the contact's restitution: 137 for Hertz at e = 0.5). A given
    ``dt`` is checked by :func:`~granxr.simulation.timestep.check_timestep`: a ``UserWarning``
    naming the limiting contact says when dt exceeds t_c over the steps for an RMS restitution
    error of 1e-2 (17 for Hertz at e = 0.5). For the normal
    models given by stiffnesses (``hooke/hysteresis``, ``luding``, ``hooke/stiffness``,
    ``hertz/stiffness``) there is no such rule: ``Scene.dt`` must be given and is used
    unchecked (``info["checked"]`` is False; ``dt="auto"`` raises DeckValueError).

    Examples
    --------
    >>> from granxr.simulation.scene import example_scene
    >>> dt, info = resolve_timestep(example_scene())
    >>> dt, info["source"], info["ok"]
    (1e-05, 'given', True)
    >>> print(info["limit"])
    species 'grain' (r = 0.001 m) against species 'grain' (r = 0.001 m)
    """
    # the warning-free forms of recommend_timestep / check_timestep: their overlap warning is
    # about v_max, the unsafe-dt one is said below in the scene's names (and warning filters,
    # which catch_warnings would change, are not thread-safe: sweeps write decks in threads)
    from granxr.simulation.timestep import _advise, _check

    v_max = scene.estimated_v_max()
    from granxr.simulation._models import DT_GIVEN_MODELS

    if scene.contact.model in DT_GIVEN_MODELS:  # stiffness-given models: no t_c rule here
        if scene.dt == "auto":
            raise DeckValueError(
                f"Contact model {scene.contact.model!r}: granxr has no contact-time rule for "
                'it, so dt="auto" cannot be honoured; give Scene.dt'
            )
        return float(scene.dt), {"source": "given", "checked": False, "v_max": v_max}
    parts = _timestep_parts(scene)
    args = (parts["materials"], parts["radii"], v_max)
    common = {"walls": parts["walls"], "model": scene.contact.model}
    dt_auto, report = _advise(*args, **common)
    if scene.dt == "auto":
        dt = float(dt_auto)
    else:
        dt = float(scene.dt)
        report = _check(dt, *args, **common)
    limit = _limiting_contact(parts, report["limiting_pair"])
    info = {"source": "recommend_timestep" if scene.dt == "auto" else "given", "v_max": v_max}
    info.update(report, limit=limit, dt_auto=float(dt_auto))
    if scene.dt != "auto" and not report["ok"]:
        warnings.warn(
            f"dt={dt:g} s is unsafe for this scene: {report['steps_per_contact']:.2g} steps per "
            f"contact of {limit} at {report['impact_speed']:.3g} m/s (v_max={v_max:.3g} m/s); "
            f"keep dt <= {report['dt_max']:.3g} s = its contact time {report['contact_time']:.3g}"
            f" s / {report['min_steps']:.3g} steps (an RMS restitution error of 1e-2); "
            f'dt="auto" gives {dt_auto:.3g} s (1e-3); dt / T_Rayleigh = '
            f"{report['fraction_rayleigh']:.3g} (reported, not a limit)",
            UserWarning,
            stacklevel=3,
        )
    return dt, info


def _region_cmd(rid: str, region: Box | Cylinder) -> str:
    if isinstance(region, Box):
        lo, hi = region.lo, region.hi
        coords = " ".join(f"{_num(a)} {_num(b)}" for a, b in zip(lo, hi, strict=False))
        return f"region {rid} block {coords} units box"
    dim, (c1, c2), lo, hi = region.axis_bounds()
    return (
        f"region {rid} cylinder {dim} {_num(c1)} {_num(c2)} {_num(region.radius)} "
        f"{_num(lo)} {_num(hi)} units box"
    )


def _pair_matrix(materials, attr: str) -> str:
    n = len(materials)
    values = [(getattr(a, attr) + getattr(b, attr)) / 2 for a in materials for b in materials]
    return f"{n} {_nums(values, attr)}"


def output_files(scene: Scene) -> dict[str, list[str]]:
    """Relative paths (patterns with ``*``) each output kind writes, stage by stage.

    Examples
    --------
    >>> from granxr.simulation.scene import example_scene
    >>> output_files(example_scene())
    {'particles': ['post/particles_fill.dump'], 'mesh': [], 'contacts': [], 'bodies': []}
    """
    files: dict[str, list[str]] = {"particles": [], "mesh": [], "contacts": [], "bodies": []}
    for steps in _dump_plan(scene):
        for kind, dump_id, o in steps:
            if o is not None and not dump_id.startswith("="):
                files[kind].append(_output_path(dump_id, o))
    return files


def _output_path(dump_id: str, out) -> str:
    # dump ids are "<kind>_<first stage>", e.g. post/particles_fill.dump
    if out.kind == "particles" and out.format == "text":
        return f"post/{dump_id}.dump"
    if out.kind in ("contacts", "bodies"):
        return f"post/{dump_id}.local"
    return f"post/{dump_id}_*.vtk"


def to_deck(scene: Scene, *, output_prefix: str = "") -> str:
    """Write the LIGGGHTS input deck of ``scene``.

    The deck is built section by section (header and domain, materials, pair style and
    gravity, primitive walls, STL meshes, particles and insertion, thermo, stages).

    Parameters
    ----------
    scene : Scene
        The simulation.
    output_prefix : str
        Prepended to every output path (used by ``-partition`` sweeps, where all runs
        share one working directory). Must be empty or a checked relative folder.

    Returns
    -------
    str
        The deck; the same scene always gives the same text.

    Raises
    ------
    DeckValueError
        If a value is unsafe or invalid (see the module docstring), or the stages cannot be
        written faithfully: no ``insert`` stage, or a ``settle``/``run`` stage between two
        ``insert`` stages (the insertion starts with the first ``insert`` stage and ends
        after the last).

    Examples
    --------
    >>> from granxr.simulation.scene import example_scene
    >>> print(to_deck(example_scene()).splitlines()[0])
    # granxr scene 'scene' (LIGGGHTS 3.8 input; generated, do not edit)
    """
    if output_prefix:
        _check_prefix(output_prefix)
    dt, _ = resolve_timestep(scene)
    check_identifier(scene.name, "scene name")
    materials = scene.type_materials()
    model = _model(scene.contact)
    wall_meshes = [m for m in scene.meshes if m.wall]
    templates = _templates(scene)
    # seeds: one per particle template, one for the distribution, one for insertion
    seeds = derive_seeds(scene.seed, len(templates) + 2)
    first_insert = _first_insert_stage(scene)
    insertion = _insertion_lines(scene.insertion, seeds[-1], dt)
    sections = [
        _header_section(scene, len(materials)),
        _materials_section(materials, scene.contact),
        _pair_section(scene, model, dt),
        _heat_section(scene, len(materials)),
        _walls_section(scene, _model(scene.contact, wall=True)),
        _meshes_section(scene, _model(scene.contact, wall=True), wall_meshes),
        _particles_section(scene, templates, seeds, insertion if first_insert == 0 else []),
        _thermo_section(scene),
        _stages_section(scene, output_prefix, wall_meshes, [] if first_insert == 0 else insertion),
    ]
    return "\n".join(line for section in sections for line in section) + "\n"


# --------------------------------------------------------------------------- deck sections
# Each returns its lines; a section that starts with "" is separated by a blank line.


def _model(contact, *, wall: bool = False) -> str:
    """The ``model ...`` arguments; a wall's leave out the cohesion models LIGGGHTS refuses
    on walls (the capillary ones act between particles only)."""
    from granxr.simulation._models import WALL_FREE_COHESION

    model = f"model {contact.model} tangential {contact.tangential}"
    if contact.cohesion and not (wall and contact.cohesion in WALL_FREE_COHESION):
        model += f" cohesion {contact.cohesion}"
    if contact.rolling:
        model += f" rolling_friction {contact.rolling}"
    return model


def _templates(scene: Scene) -> list[tuple[str, int, Any, float, float]]:
    """``(template id, atom type, species, radius, weight)`` for every radius class."""
    templates = []
    for s_index, sp in enumerate(scene.species):
        radii, weights = sp.radius.bins()
        for k, (r, w) in enumerate(zip(radii, weights, strict=False)):
            templates.append((f"pts_{sp.name}_{k}", s_index + 1, sp, r, w))
    return templates


def _header_section(scene: Scene, ntypes: int) -> list[str]:
    return [
        f"# granxr scene {scene.name!r} (LIGGGHTS 3.8 input; generated, do not edit)",
        "atom_style granular",
        "atom_modify map array",
        f"boundary {scene.boundary}",
        "newton off",
        "communicate single vel yes",
        "units si",
        *_stiffness_lines(scene.type_materials()),
        "",
        _region_cmd("domain", scene.domain),
        f"create_box {ntypes} domain",
        f"neighbor {_num(max(scene.radii()))} bin",
        "neigh_modify delay 0",
    ]


def _stiffness_lines(materials) -> list[str]:
    """``hard_particles yes`` / ``soft_particles yes`` when a material needs it (else none)."""
    moduli = [m.youngs_modulus for m in materials]
    out = []
    if max(moduli) > _SI_HARD_LIMIT:
        out.append("hard_particles yes")
    if min(moduli) < _SI_SOFT_LIMIT:
        out.append("soft_particles yes")
    return out


def _materials_section(materials, contact) -> list[str]:
    out = [
        "",
        "# materials: one per atom type; pair values are arithmetic means",
        "fix m_E all property/global youngsModulus peratomtype "
        + _nums([m.youngs_modulus for m in materials]),
        "fix m_nu all property/global poissonsRatio peratomtype "
        + _nums([m.poisson_ratio for m in materials]),
        "fix m_e all property/global coefficientRestitution peratomtypepair "
        + _pair_matrix(materials, "restitution"),
        "fix m_mu all property/global coefficientFriction peratomtypepair "
        + _pair_matrix(materials, "friction"),
    ]
    if contact.model in ("hooke", "hooke/hysteresis"):
        vc = max(m.characteristic_velocity for m in materials)
        out.append(f"fix m_vc all property/global characteristicVelocity scalar {_num(vc)}")
    if contact.cohesion:
        out.append(
            "fix m_coh all property/global cohesionEnergyDensity peratomtypepair "
            + _pair_matrix(materials, "cohesion_energy_density")
        )
    if contact.rolling:
        out.append(
            "fix m_mur all property/global coefficientRollingFriction peratomtypepair "
            + _pair_matrix(materials, "rolling_friction")
        )
    if contact.rolling in ("epsd", "epsd2", "epsd3", "luding"):
        out.append(
            "fix m_rd all property/global coefficientRollingViscousDamping peratomtypepair "
            + _pair_matrix(materials, "rolling_damping")
        )
    from granxr.simulation._models import property_lines

    out += property_lines(contact, len(materials), _num)  # Contact.properties, if any
    return out


def _pair_section(scene: Scene, model: str, dt: float) -> list[str]:
    out = [
        "",
        f"pair_style gran {model}" + (" limitForce on" if scene.contact.limit_force else ""),
        "pair_coeff * *",
        f"timestep {_num(dt)}",
    ]
    g = math.sqrt(sum(c * c for c in scene.gravity))
    if g > 0:
        direction = _nums([c / g for c in scene.gravity])
        out.append(f"fix gravity all gravity {_num(g)} vector {direction}")
    return out


def _heat_section(scene: Scene, ntypes: int) -> list[str]:
    """Heat conduction (``Scene.heat``): per-type conductivity and capacity (a wall-only type
    gets the first species' values, unused: walls exchange no heat), one initial
    temperature (the first species'; different ones are set by :func:`_run_lines`)."""
    heat = scene.heat
    if heat is None:
        return []
    names = [s.name for s in scene.species]
    out = ["", "# heat conduction between particles (per-atom temperature Temp, K)"]
    for fix_id, prop, name in (("m_kth", "thermalConductivity", "conductivity"),
                               ("m_cth", "thermalCapacity", "capacity")):  # fmt: skip
        values = heat.values(name, names)
        values += [values[0]] * (ntypes - len(values))
        out.append(f"fix {fix_id} all property/global {prop} peratomtype {_nums(values)}")
    t0 = heat.values("temperature", names)[0]
    out.append(f"fix heat all heat/gran/conduction initial_temperature {_num(t0)}")
    return out


def _run_lines(scene: Scene, index: int, steps: int) -> list[str]:
    """``run steps``; with per-species initial temperatures, the first insert stage (a pack
    insertion, at its first step) runs 1 step, sets each species' temperature, then the rest
    (the particles are inserted without overlap, so no heat flows in that step)."""
    heat = scene.heat
    temps = heat.values("temperature", [s.name for s in scene.species]) if heat else []
    if len(set(temps)) < 2 or index != _first_insert_stage(scene):
        return [f"run {steps}"]
    if steps < 2:
        raise DeckValueError(f"stage {scene.stage_names()[index]!r}: per-species initial "
                             "temperatures need an insert stage of at least 2 steps")  # fmt: skip
    out = ["run 1", "# initial temperature per species, set right after the pack insertion"]
    out += [f"set type {k} property/atom Temp {_num(t)}" for k, t in enumerate(temps, 1)]
    return [*out, f"run {steps - 1}"]


def _walls_section(scene: Scene, model: str) -> list[str]:
    if not scene.walls:
        return []
    out = ["", "# primitive walls"]
    later = _added_later(scene)
    for i, (name, wall) in enumerate(zip(_wall_names(scene), scene.walls, strict=True)):
        if name not in later:
            out.append(_wall_line(scene, i, wall, model))
    return out


def _wall_line(scene: Scene, i: int, wall, model: str) -> str:
    if wall.kind == "plane":
        geometry = f"{wall.axis}plane {_num(wall.position)}"
    else:
        geometry = f"{wall.axis}cylinder {_num(wall.radius)} {_nums(wall.center)}"
    return (f"fix wall{i} all wall/gran {model} primitive "
            f"type {scene.type_of(wall.material)} {geometry}")  # fmt: skip


def _wall_names(scene: Scene) -> list[str]:
    from granxr.simulation.parts import wall_names

    return wall_names(scene)


def _added_later(scene: Scene) -> set[str]:
    """Names of the walls and meshes a stage adds (``Stage.add``): not there before it."""
    return {n for st in scene.stages for n in (getattr(st, "add", None) or ())}


def _meshes_section(scene: Scene, model: str, wall_meshes) -> list[str]:
    if not scene.meshes:
        return []
    out = ["", "# STL meshes"]
    later = _added_later(scene)  # meshes a stage adds come with that stage
    out += [_mesh_line(scene, mesh) for mesh in scene.meshes if mesh.name not in later]
    wall_meshes = [m for m in wall_meshes if m.name not in later]
    if wall_meshes:
        names = " ".join(m.name for m in wall_meshes)
        out.append(
            f"fix mesh_walls all wall/gran {model} mesh n_meshes {len(wall_meshes)} meshes {names}"
        )
    for mesh in wall_meshes:
        if mesh.motion is not None:
            out.append(f"fix move_{mesh.name} all move/mesh mesh {mesh.name} "
                       f"{_motion_spec(mesh.motion)}")  # fmt: skip
    return out


def _mesh_line(scene: Scene, mesh) -> str:
    style = "mesh/surface/stress" if mesh.stress else "mesh/surface"
    style = "mesh/surface/stress/servo" if mesh.servo is not None else style
    line = (
        f"fix {check_identifier(mesh.name, 'mesh name')} all {style} "
        f"file {_path(mesh.path, f'mesh {mesh.name!r} path')} "
        f"type {scene.type_of(mesh.material)}"
    )
    if mesh.scale != 1.0:
        line += f" scale {_num(mesh.scale)}"
    if any(mesh.translate):
        line += f" move {_nums(mesh.translate)}"
    if mesh.rotate is not None:
        line += f" rotate axis {_nums(mesh.rotate[0])} angle {_num(mesh.rotate[1])}"
    if mesh.servo is not None:
        line += _servo_keywords(scene, mesh)
    return line


def _servo_keywords(scene: Scene, mesh) -> str:
    """The servo keywords of a servo mesh; LIGGGHTS needs ``vel_max`` < skin / (2 dt)."""
    sv = mesh.servo
    dt, _ = resolve_timestep(scene)
    skin = max(scene.radii())  # the deck's neighbor skin
    if sv.vel_max >= skin / (2 * dt):
        raise DeckValueError(
            f"mesh {mesh.name!r}: Servo.vel_max {sv.vel_max} m/s must be below the neighbour "
            f"skin over 2 dt ({skin} m / (2 * {dt} s) = {skin / (2 * dt):.6g} m/s)"
        )
    gains = f" kp {_num(sv.kp)}" + (f" ki {_num(sv.ki)}" if sv.ki else "") + (
        f" kd {_num(sv.kd)}" if sv.kd else "")  # fmt: skip
    return (f" com {_nums(sv.com)} ctrlPV force axis {_nums(sv.axis)} target_val "
            f"{_num(sv.target_force)} vel_max {_num(sv.vel_max)}{gains}")  # fmt: skip


def _motion_spec(motion) -> str:
    if motion.kind == "linear":
        return f"linear {_nums(motion.velocity)}"
    if motion.kind == "rotate":
        return (
            f"rotate origin {_nums(motion.origin)} axis {_nums(motion.axis)} "
            f"period {_num(motion.period)}"
        )
    if motion.kind == "wiggle":
        return f"wiggle amplitude {_nums(motion.amplitude)} period {_num(motion.period)}"
    # LIGGGHTS 3.8 warns "requires only (10 + 2*$order) arguments" for a complete line
    phase = _num(motion.phase or 0.0)
    where = f"origin {_nums(motion.origin)} " if motion.kind == "vibrot" else ""
    return (f"{motion.kind} {where}axis {_nums(motion.axis)} order 1 amplitude "
            f"{_num(motion.amplitude)} phase {phase} period {_num(motion.period)}")  # fmt: skip


def _first_insert_stage(scene: Scene) -> int:
    """Index of the first ``insert`` stage; the insert stages must be one block."""
    names = scene.stage_names()
    inserts = [i for i, st in enumerate(scene.stages) if st.kind == "insert"]
    if not inserts:
        raise DeckValueError(
            f"scene {scene.name!r} configures an insertion ({scene.insertion.kind}) but no stage "
            f"has kind 'insert' (stages: {', '.join(names)}), so the deck cannot say when to "
            "insert; make the stage that should insert kind='insert'"
        )
    gaps = [i for i in range(inserts[0], inserts[-1]) if scene.stages[i].kind != "insert"]
    if gaps:
        raise DeckValueError(
            f"scene {scene.name!r}: stage {names[gaps[0]]!r} ({scene.stages[gaps[0]].kind}) lies "
            f"between the insert stages {names[inserts[0]]!r} and {names[inserts[-1]]!r}; one "
            "insertion cannot pause and resume, so the insert stages must follow each other"
        )
    return inserts[0]


def _particles_section(scene: Scene, templates, seeds: list[int], insertion) -> list[str]:
    out = ["", "# particles"]
    for (tid, atom_type, sp, r, _w), seed in zip(templates, seeds, strict=False):
        out.append(_template_line(tid, seed, atom_type, sp, r))
    fraction_total = sum(sp.fraction for sp in scene.species)
    if scene.fraction_basis == "mass":  # species mass fractions; classes weighted by w r^3
        species_mass = {}
        for _, _, sp, r, w in templates:
            species_mass[sp.name] = species_mass.get(sp.name, 0.0) + w * r**3
        weights = [sp.fraction / fraction_total * w * r**3 / species_mass[sp.name]
                   for _, _, sp, r, w in templates]  # fmt: skip
    else:
        weights = [sp.fraction / fraction_total * w for _, _, sp, _, w in templates]
    pairs = " ".join(
        f"{tid} {_num(weight)}" for (tid, *_), weight in zip(templates, weights, strict=True)
    )
    pdd = f"particledistribution/discrete/{scene.fraction_basis}based"
    out.append(f"fix pdd all {pdd} {seeds[-2]} {len(templates)} {pairs}")
    # clumps: fix multisphere integrates the bodies (every species is one, Scene checks)
    integrate = "fix ms all multisphere" if _has_clumps(scene) else "fix integrate all nve/sphere"
    return out + insertion + [integrate]


def _has_clumps(scene: Scene) -> bool:
    return any(sp.clump is not None for sp in scene.species)


def _template_line(tid: str, seed: int, atom_type: int, sp, r: float) -> str:
    """A species' particle template: a sphere of radius ``r``, or its multisphere clump."""
    head = f"fix {tid} all particletemplate/"
    density = f"atom_type {atom_type} density constant {_num(sp.material.density)}"
    if sp.clump is None:
        return f"{head}sphere {seed} {density} radius constant {_num(r)}"
    spheres = " ".join(_nums(sphere) for sphere in sp.clump.spheres)
    return (f"{head}multisphere {seed} {density} nspheres {sp.clump.nspheres} "
            f"ntry {sp.clump.ntry} spheres {spheres} type 1")  # fmt: skip


def _insertion_lines(
    ins, seed: int, dt: float, fix="ins", region="insertion_region", pdd="pdd"
) -> list[str]:
    if ins.velocity_spread is None:
        vel = f"vel constant {_nums(ins.velocity)}"
    else:  # uniform in velocity +- spread, per component
        vel = f"vel uniform {_nums(ins.velocity)} {_nums(ins.velocity_spread)}"
    if ins.orientation is not None:
        vel += f" orientation {ins.orientation}"
    if ins.kind == "pack":
        amount = (
            f"particles_in_region {ins.count}"
            if ins.count is not None
            else f"volumefraction_region {_num(ins.volume_fraction)}"
        )
        return [
            _region_cmd(region, ins.region),
            f"fix {fix} all insert/pack seed {seed} distributiontemplate {pdd} maxattempt 200 "
            f"insert_every once overlapcheck yes all_in yes {vel} region {region} {amount}",
        ]
    if ins.kind == "rate":
        # LIGGGHTS requires insert_every here; default: one batch per 5 ms of simulated time
        every = f" insert_every {ins.insert_every or max(1, round(0.005 / dt))}"
        return [
            _region_cmd(region, ins.region),
            f"fix {fix} all insert/rate/region seed {seed} distributiontemplate {pdd} "
            f"nparticles {ins.count} particlerate {_num(ins.rate)}{every} overlapcheck yes "
            f"all_in yes {vel} region {region}",
        ]
    every = f" insert_every {ins.insert_every}" if ins.insert_every else ""
    extrude = f" extrude_length {_num(ins.extrude_length)}" if ins.extrude_length else ""
    return [
        f"fix {fix} all insert/stream seed {seed} distributiontemplate {pdd} "
        f"nparticles {ins.count} particlerate {_num(ins.rate)}{every} overlapcheck yes "
        f"all_in no {vel} insertion_face {check_identifier(ins.face, 'face')}{extrude}"
    ]


def _thermo_section(scene: Scene) -> list[str]:
    out = [
        "",
        "compute rke all erotate/sphere",
        *([] if _thermo_deferred(scene) else _thermo_style(scene)[:1]),
        f"thermo {scene.thermo_every}",
        *([] if _thermo_deferred(scene) else _thermo_style(scene)[1:]),
    ]
    if any(o.kind == "contacts" for st in scene.stages for o in st.outputs):
        # LIGGGHTS: pair/gran/local must exist before the first run, and only once
        keywords = _CONTACT_KEYWORDS[scene.contact.tangential]
        out.append(f"compute contacts all pair/gran/local {keywords}")
    if any(o.kind == "bodies" for st in scene.stages for o in st.outputs):
        out += [f"compute ms_{p} all multisphere property {p}" for p in BODY_PROPERTIES]
    return out


def _stages_section(
    scene: Scene, output_prefix: str, wall_meshes, insertion, actions=None
) -> list[str]:
    """The stages; ``insertion`` (when the first insert stage is not stage 0) is written just
    before the first insert stage's ``run``, so the stages before it insert nothing.
    ``actions(name, stage)`` gives a stage's action lines (default: the scene's own)."""
    out: list[str] = _restart_every_lines(scene, output_prefix)
    plan = _dump_plan(scene)
    inserts = [i for i, st in enumerate(scene.stages) if st.kind == "insert"]
    actions = actions or _StageActions(scene).lines
    for i, (name, stage) in enumerate(zip(scene.stage_names(), scene.stages, strict=True)):
        out += ["", f"# stage {name}: {stage.kind}, {stage.steps} steps"]
        if stage.extra_commands:  # checked by Stage (granxr.simulation._validate)
            out += ["# extra commands of this stage", *stage.extra_commands]
        if i == 0 and _thermo_deferred(scene):  # its computes/fixes exist from here on
            out += [
                "# thermo columns of the first stage's computes and fixes",
                *_thermo_style(scene),
            ]
        for _kind, dump_id, o in plan[i]:
            if o is None:
                out.append(f"undump {dump_id}")
            elif dump_id.startswith("="):  # same output continues: maybe a new interval
                out.append(f"dump_modify {dump_id[1:]} every {o.every}")
            else:
                out += _dump_lines(dump_id, o, output_prefix + _output_path(dump_id, o),
                                   wall_meshes, scene.contact.tangential)  # fmt: skip
        out += actions(name, stage)
        if insertion and i == inserts[0]:
            out += ["# insertion starts with this stage", *insertion]
        out += _run_lines(scene, i, stage.steps)
        if inserts and i == inserts[-1]:
            out.append("unfix ins")
        if getattr(stage, "insertion", None) is not None:
            out.append(f"unfix ins_{name}")
        if scene.restart_at_stage_ends:
            out.append(f"write_restart {output_prefix}{stage_restart_file(name)}")
    return out


def stage_restart_file(stage_name: str) -> str:
    """The restart file a stage writes at its end (``Scene.restart_at_stage_ends``).

    Examples
    --------
    >>> stage_restart_file("fill")
    'post/restart_fill.restart'
    """
    return f"post/restart_{stage_name}.restart"


#: the restart files ``Scene.restart_every`` writes (``*``: the step)
RESTART_EVERY_FILE = "post/restart.*"


def _restart_every_lines(scene: Scene, output_prefix: str) -> list[str]:
    if scene.restart_every is None:
        return []
    return ["", f"restart {scene.restart_every} {output_prefix}{RESTART_EVERY_FILE}"]


class _StageActions:
    """The deck lines of the staged actions (:class:`~granxr.simulation.parts.Stage`
    ``remove``, ``stop_motion``, ``motion``, ``dt``, ``gravity``), stage after stage; it
    tracks the fix IDs that are active (a mesh's motion, the mesh wall fix, gravity)."""

    def __init__(self, scene: Scene) -> None:
        self.scene = scene
        self.model = _model(scene.contact, wall=True)  # the mesh wall fix, rebuilt
        later = _added_later(scene)
        self.names = _wall_names(scene)
        self.walls = {n: i for i, n in enumerate(self.names) if n not in later}
        self.meshes = [m.name for m in scene.meshes if m.wall and m.name not in later]
        self.mesh_fix = "mesh_walls" if self.meshes else None
        self.moves = {m.name: f"move_{m.name}" for m in scene.meshes
                      if m.motion is not None and m.name not in later}  # fmt: skip
        self.gravity = any(scene.gravity)
        # seeds of the stages' insertions (a distribution and an insertion each), after the
        # deck's own, so a scene without them keeps its seeds
        own = len(_templates(scene)) + 2
        names = [n for n, st in zip(scene.stage_names(), scene.stages, strict=True)
                 if st.insertion is not None]  # fmt: skip
        extra = derive_seeds(scene.seed, own + 2 * len(names))[own:]
        self.seeds = {n: (extra[2 * k], extra[2 * k + 1]) for k, n in enumerate(names)}

    def insertion_lines(self, name: str, ins) -> list[str]:
        """A stage's own insertion: its distribution (the chosen species' templates in
        their number fractions) and ``fix ins_<stage>``, removed after the stage's run."""
        seed_pdd, seed_ins = self.seeds[name]
        templates = [t for t in _templates(self.scene)
                     if ins.species is None or t[2].name in ins.species]  # fmt: skip
        total = sum(sp.fraction for sp in {t[2].name: t[2] for t in templates}.values())
        pairs = " ".join(f"{tid} {_num(sp.fraction / total * w)}"
                         for tid, _, sp, _, w in templates)  # fmt: skip
        pdd = "particledistribution/discrete/numberbased"
        dt, _ = resolve_timestep(self.scene)
        return [f"# insertion of stage {name}",
                f"fix pdd_{name} all {pdd} {seed_pdd} {len(templates)} {pairs}",
                *_insertion_lines(ins, seed_ins, dt, fix=f"ins_{name}", pdd=f"pdd_{name}",
                                  region=f"insertion_region_{name}")]  # fmt: skip

    def lines(self, name: str, stage) -> list[str]:
        out: list[str] = []
        removed = [p for p in stage.remove or () if p in self.meshes]
        for part in stage.remove or ():
            if part in self.walls:
                out.append(f"unfix wall{self.walls.pop(part)}")
        for mesh in (*removed, *(stage.stop_motion or ())):
            if mesh in self.moves:
                out.append(f"unfix {self.moves.pop(mesh)}")
        added = [m for m in self.scene.meshes if m.name in (getattr(stage, "add", None) or ())]
        for part in getattr(stage, "add", None) or ():
            if part in self.names:
                i = self.names.index(part)
                self.walls[part] = i
                out.append(_wall_line(self.scene, i, self.scene.walls[i], self.model))
        if removed or added:
            if self.mesh_fix is not None:
                out.append(f"unfix {self.mesh_fix}")
            out += [f"unfix {m}" for m in removed]
            out += [_mesh_line(self.scene, m) for m in added]
            self.meshes = [m.name for m in self.scene.meshes if m.wall and (
                m.name in self.meshes or m in added) and m.name not in removed]  # fmt: skip
            self.mesh_fix = None
            if self.meshes:
                self.mesh_fix = f"mesh_walls_{name}"
                out.append(f"fix {self.mesh_fix} all wall/gran {self.model} mesh n_meshes "
                           f"{len(self.meshes)} meshes {' '.join(self.meshes)}")  # fmt: skip
            for m in added:
                if m.motion is not None:
                    self.moves[m.name] = f"move_{m.name}"
                    out.append(f"fix move_{m.name} all move/mesh mesh {m.name} "
                               f"{_motion_spec(m.motion)}")  # fmt: skip
        for mesh, motion in (stage.motion or {}).items():
            if mesh in self.moves:
                out.append(f"unfix {self.moves.pop(mesh)}")
            self.moves[mesh] = f"move_{mesh}_{name}"
            out.append(f"fix {self.moves[mesh]} all move/mesh mesh {mesh} "
                       f"{_motion_spec(motion)}")  # fmt: skip
        for mesh, value in (stage.servo or {}).items():
            if value in ("stop", "start"):
                out.append(f"fix_modify {mesh} servo/integrate {value}")
            else:
                out.append(f"fix_modify {mesh} servo/target_val {_num(value)}")
        if stage.dt is not None:
            out.append(f"timestep {_num(stage.dt)}")
        if stage.insertion is not None:
            out += self.insertion_lines(name, stage.insertion)
        if stage.gravity is not None:
            if self.gravity:
                out.append("unfix gravity")
            g = math.sqrt(sum(c * c for c in stage.gravity))
            self.gravity = g > 0
            if self.gravity:
                direction = _nums([c / g for c in stage.gravity])
                out.append(f"fix gravity all gravity {_num(g)} vector {direction}")
        return out


def _signature(o) -> tuple:
    if o.kind == "particles":
        return (o.kind, o.columns + o.extra_columns, o.format, o.fields)
    return (o.kind, o.fields)


def _dump_plan(scene: Scene) -> list[list[tuple[str, str, Any]]]:
    """Per stage, the dump commands before its ``run``: ``(kind, id, Output)`` to define,
    ``(kind, "=id", Output)`` to continue (new interval), ``(kind, id, None)`` to undump.

    An output that the next stage repeats (same columns/fields, any interval) stays one
    dump in one file: LIGGGHTS then does not write the boundary step twice.
    """
    active: dict[str, tuple[str, tuple, int]] = {}
    plan = []
    for name, stage in zip(scene.stage_names(), scene.stages, strict=True):
        steps: list[tuple[str, str, Any]] = []
        wanted = {o.kind: o for o in stage.outputs}
        for kind in ("particles", "mesh", "contacts", "bodies"):
            o = wanted.get(kind)
            current = active.get(kind)
            if current is not None and (o is None or _signature(o) != current[1]):
                steps.append((kind, current[0], None))
                del active[kind]
                current = None
            if o is None:
                continue
            if current is None:
                dump_id = f"{kind}_{name}"
                steps.append((kind, dump_id, o))
                active[kind] = (dump_id, _signature(o), o.every)
            elif o.every != current[2]:
                steps.append((kind, "=" + current[0], o))
                active[kind] = (current[0], current[1], o.every)
        plan.append(steps)
    return plan


def _dump_lines(dump_id: str, o, path: str, wall_meshes, tangential: str) -> list[str]:
    if o.kind == "particles":
        style = "custom/vtk" if o.format == "vtk" else "custom"
        columns = " ".join(o.columns + o.extra_columns)
        lines = [f"dump {dump_id} all {style} {o.every} {path} {columns}"]
        if o.format == "text":
            lines.append(f"dump_modify {dump_id} sort id")
        return lines
    if o.kind == "mesh":
        names = " ".join(m.name for m in wall_meshes)
        return [f"dump {dump_id} all mesh/vtk {o.every} {path} {' '.join(o.fields)} {names}"]
    if o.kind == "bodies":  # one compute multisphere per property (_thermo_section)
        cols = " ".join(_body_columns())
        return [f"dump {dump_id} all local {o.every} {path} {cols}"]
    cols = " ".join(f"c_contacts[{k}]" for k in range(1, _CONTACT_COLUMNS[tangential] + 1))
    return [f"dump {dump_id} all local {o.every} {path} {cols}"]


def _body_columns() -> list[str]:
    sizes = {"xcm": 3, "vcm": 3, "omega": 3, "quat": 4}
    return [f"c_ms_{p}" if p not in sizes else f"c_ms_{p}[{k}]"
            for p in BODY_PROPERTIES for k in range(1, sizes.get(p, 1) + 1)]  # fmt: skip


def _thermo_deferred(scene: Scene) -> bool:
    """Thermo columns of computes/fixes/variables the first stage defines: LIGGGHTS checks
    them when thermo_style is read, so the line goes after that stage's extra commands."""
    return any(c[:2] in ("c_", "f_", "v_") for c in scene.thermo_columns)


def _thermo_style(scene: Scene) -> list[str]:
    # thermo_style resets thermo_modify: the two lines go together
    return [
        " ".join(("thermo_style custom step atoms ke c_rke", *scene.thermo_columns)),
        "thermo_modify lost ignore norm no",
    ]


def _check_prefix(prefix: str) -> None:
    check_text(prefix, "output prefix")
    parts = prefix.rstrip("/").split("/")
    if prefix.startswith("/") or any(p in ("", ".", "..") for p in parts):
        raise DeckValueError(f"output prefix {prefix!r} must be a plain relative folder")
    for p in parts:
        check_identifier(re.sub(r"[-=.+]", "_", p), "output prefix")
