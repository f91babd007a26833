"""The per-stage parts of a deck: the staged actions (``remove``, ``add``, ``stop_motion``,
``motion``, ``servo``, ``dt``, ``gravity``, stage insertions), the dump plan and its dump
lines, output paths and restart files. Used by :mod:`granxr.simulation.deck` (which
re-exports :func:`stage_restart_file` and :data:`RESTART_EVERY_FILE`).

Examples
--------
>>> from granxr.simulation._deck_stages import _dump_plan
>>> from granxr.simulation.scene import example_scene
>>> [(kind, dump_id) for kind, dump_id, _ in _dump_plan(example_scene())[0]]
[('particles', 'particles_fill')]
"""

from __future__ import annotations

import math
from typing import Any

from granxr.simulation._deck_lines import (
    _added_later,
    _insertion_lines,
    _mesh_line,
    _model,
    _motion_spec,
    _templates,
    _wall_line,
    _wall_names,
)
from granxr.simulation._deck_values import _num, _nums, derive_seeds, resolve_timestep
from granxr.simulation.parts import BODY_PROPERTIES
from granxr.simulation.scene import Scene

__all__ = ["stage_restart_file", "RESTART_EVERY_FILE"]


# columns of `compute pair/gran/local pos vel id force force_normal force_tangential
# torque history contactArea delta`: fixed order, 32 with tangential history
# (LIGGGHTS refuses `history` without a tangential history model: 29 columns then)
_CONTACT_KEYWORDS = {
    "history": "pos vel id force force_normal force_tangential torque history contactArea delta",
    "no_history": "pos vel id force force_normal force_tangential torque contactArea delta",
}
_CONTACT_COLUMNS = {"history": 32, "no_history": 29}


def _output_path(dump_id: str, out) -> str:
    # dump ids are "<kind>_<first stage>", e.g. post/particles_fill.dump
    if out.kind == "particles" and out.format == "text":
        return f"post/{dump_id}.dump"
    if out.kind in ("contacts", "bodies"):
        return f"post/{dump_id}.local"
    return f"post/{dump_id}_*.vtk"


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
