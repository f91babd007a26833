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

import math
import re

from granxr.errors import DeckValueError
from granxr.simulation._deck_lines import (
    _added_later,
    _insertion_lines,
    _mesh_line,
    _model,
    _motion_spec,
    _region_cmd,
    _templates,
    _wall_line,
    _wall_names,
)
from granxr.simulation._deck_stages import (
    _CONTACT_KEYWORDS,
    RESTART_EVERY_FILE,
    _dump_lines,
    _dump_plan,
    _output_path,
    _restart_every_lines,
    _StageActions,
    stage_restart_file,
)
from granxr.simulation._deck_values import (
    _num,
    _nums,
    _path,  # restart.py uses deck._path
    derive_seeds,
    is_prime,
    resolve_timestep,
)
from granxr.simulation._scene_checks import pair_values
from granxr.simulation.parts import BODY_PROPERTIES
from granxr.simulation.scene import (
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


def _pair_matrix(materials, attr: str, explicit=None) -> str:
    """The ``n v11 v12 ...`` of a pair matrix: the mixing rule's means, except the entries
    ``explicit`` gives (``{(i, j): value}``, 0-based types, i <= j: ``Contact.pairs``)."""
    n, explicit = len(materials), explicit or {}
    values = [explicit.get((min(i, j), max(i, j)),
                           (getattr(a, attr) + getattr(b, attr)) / 2)
              for i, a in enumerate(materials) for j, b in enumerate(materials)]  # fmt: skip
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
        _materials_section(materials, scene.contact, pair_values(scene)),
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
        f"create_box {ntypes} domain"
        if scene.start is None  # else the start state's box
        else f"read_data {_path(scene.start.path, 'start state data file')}",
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


def _materials_section(materials, contact, pairs=None) -> list[str]:
    """The materials; ``pairs`` (:func:`~granxr.simulation._scene_checks.pair_values`) are the
    explicit entries of the pair matrices."""
    pairs = pairs or {}

    def matrix(attr: str) -> str:
        return _pair_matrix(materials, attr, pairs.get(attr))

    out = [
        "",
        "# materials: one per atom type; pair values are arithmetic means"
        + (" (or Contact.pairs)" if pairs else ""),
        "fix m_E all property/global youngsModulus peratomtype "
        + _nums([m.youngs_modulus for m in materials]),
        "fix m_nu all property/global poissonsRatio peratomtype "
        + _nums([m.poisson_ratio for m in materials]),
        "fix m_e all property/global coefficientRestitution peratomtypepair "
        + matrix("restitution"),
        "fix m_mu all property/global coefficientFriction peratomtypepair " + matrix("friction"),
    ]
    if contact.model in ("hooke", "hooke/hysteresis"):
        vc = max(m.characteristic_velocity for m in materials)
        out.append(f"fix m_vc all property/global characteristicVelocity scalar {_num(vc)}")
    if contact.cohesion:
        out.append(
            "fix m_coh all property/global cohesionEnergyDensity peratomtypepair "
            + matrix("cohesion_energy_density")
        )
    if contact.rolling:
        out.append(
            "fix m_mur all property/global coefficientRollingFriction peratomtypepair "
            + matrix("rolling_friction")
        )
    if contact.rolling in ("epsd", "epsd2", "epsd3", "luding"):
        out.append(
            "fix m_rd all property/global coefficientRollingViscousDamping peratomtypepair "
            + matrix("rolling_damping")
        )
    from granxr.simulation._models import property_lines

    out += property_lines(contact, len(materials), _num, pairs)  # Contact.properties, if any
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
    gets its walls' ``conductivity`` or else the first species' values: LIGGGHTS uses its
    conductivity for the contacts with a wall of fixed temperature, ``Wall``/``Mesh``
    ``temperature``; other walls exchange no heat), one initial temperature (the first
    species'; different ones are set by :func:`_run_lines`)."""
    from granxr.simulation._scene_checks import wall_conductivities

    heat = scene.heat
    if heat is None:
        return []
    names = [s.name for s in scene.species]
    walls = {"conductivity": wall_conductivities(scene), "capacity": {}}
    out = ["", "# heat conduction between particles (per-atom temperature Temp, K)"]
    for fix_id, prop, name in (("m_kth", "thermalConductivity", "conductivity"),
                               ("m_cth", "thermalCapacity", "capacity")):  # fmt: skip
        values = heat.values(name, names)
        values += [walls[name].get(k, values[0]) for k in range(len(values), ntypes)]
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


def _first_insert_stage(scene: Scene) -> int:
    """Index of the first ``insert`` stage; the insert stages must be one block. ``None``
    for a scene without insertion (it starts from ``Scene.start``)."""
    if scene.insertion is None:
        return None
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
    clump_species = [sp.name for sp in scene.species if sp.clump is not None]
    for (tid, atom_type, sp, r, _w), seed in zip(templates, seeds, strict=False):
        # a multisphere template's type: 1, 2, ... per clump species (LIGGGHTS: consecutive)
        ms_type = clump_species.index(sp.name) + 1 if sp.clump is not None else None
        out.append(_template_line(tid, seed, atom_type, sp, r, ms_type))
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
    return out + insertion + _integrate_lines(scene)


def _integrate_lines(scene: Scene) -> list[str]:
    """Spheres: ``fix nve/sphere``; clumps: ``fix multisphere`` (it moves the bodies, and
    leaves free spheres where they are). Clumps and spheres: both, ``nve/sphere`` first, so
    that multisphere then sets every body's spheres from the body again (a clump run gives
    the same trajectory, bit for bit, as with multisphere alone)."""
    spheres = any(sp.clump is None for sp in scene.species)
    if not _has_clumps(scene):
        return ["fix integrate all nve/sphere"]
    if not spheres:
        return ["fix ms all multisphere"]
    return [
        "# clumps and spheres: nve/sphere moves the spheres, then multisphere the bodies",
        "fix integrate all nve/sphere",
        "fix ms all multisphere",
    ]


def _has_clumps(scene: Scene) -> bool:
    return any(sp.clump is not None for sp in scene.species)


def _template_line(tid: str, seed: int, atom_type: int, sp, r: float, ms_type=None) -> str:
    """A species' particle template: a sphere of radius ``r``, or its multisphere clump
    (of multisphere type ``ms_type``)."""
    head = f"fix {tid} all particletemplate/"
    density = f"atom_type {atom_type} density constant {_num(sp.material.density)}"
    if sp.clump is None:
        return f"{head}sphere {seed} {density} radius constant {_num(r)}"
    spheres = " ".join(_nums(sphere) for sphere in sp.clump.spheres)
    return (f"{head}multisphere {seed} {density} nspheres {sp.clump.nspheres} "
            f"ntry {sp.clump.ntry} spheres {spheres} type {ms_type or 1}")  # fmt: skip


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
