"""Deck command lines shared by the deck sections (:mod:`granxr.simulation.deck`) and the
staged actions (:mod:`granxr.simulation._deck_stages`): regions, the ``model ...``
arguments, particle templates, primitive walls, STL meshes and their motion, insertions.

Examples
--------
>>> from granxr.regions import Box
>>> from granxr.simulation._deck_lines import _region_cmd
>>> _region_cmd("r", Box((0, 0, 0), (1, 1, 1)))
'region r block 0.0 1.0 0.0 1.0 0.0 1.0 units box'
"""

from __future__ import annotations

from typing import Any

from granxr.errors import DeckValueError
from granxr.simulation._deck_values import _num, _nums, _path, resolve_timestep
from granxr.simulation.scene import Box, Cylinder, Scene, check_identifier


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


def _wall_line(scene: Scene, i: int, wall, model: str) -> str:
    if wall.kind == "plane":
        geometry = f"{wall.axis}plane {_num(wall.position)}"
    else:
        geometry = f"{wall.axis}cylinder {_num(wall.radius)} {_nums(wall.center)}"
    if wall.temperature is not None:  # a hot (or cold) wall: Scene.heat
        geometry += f" temperature {_num(wall.temperature)}"
    return (f"fix wall{i} all wall/gran {model} primitive "
            f"type {scene.type_of(wall.material)} {geometry}")  # fmt: skip


def _wall_names(scene: Scene) -> list[str]:
    from granxr.simulation.parts import wall_names

    return wall_names(scene)


def _added_later(scene: Scene) -> set[str]:
    """Names of the walls and meshes a stage adds (``Stage.add``): not there before it."""
    return {n for st in scene.stages for n in (getattr(st, "add", None) or ())}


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
    if mesh.temperature is not None:  # a mesh keyword, before the servo keywords
        line += f" temperature {_num(mesh.temperature)}"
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


def _insertion_lines(
    ins, seed: int, dt: float, fix="ins", region="insertion_region", pdd="pdd"
) -> list[str]:
    if ins is None:  # a scene that starts from a start state alone (Scene.start)
        return []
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
