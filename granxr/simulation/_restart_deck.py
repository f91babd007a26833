"""The deck of a part: a scene run from a restart file at a step (:func:`restart_deck`),
and what it refuses (a step inside or before the insert stages, multisphere clumps, extra
commands it cannot give again).

Re-exported by :mod:`granxr.simulation.restart`, its public home.
"""

from __future__ import annotations

import dataclasses
import os

from granxr.simulation._restart_records import _stage_ends
from granxr.simulation.scene import Scene


def _why_not(scene: Scene, step: int) -> str | None:
    """Why a restart at ``step`` cannot continue ``scene`` (None: it can). The scene's
    insertion lives over its insert stages (it is not given again), so the step must be at
    or after their end; a stage's own insertion cannot be cut either, so the step must not
    lie inside such a stage (its start or end is fine)."""
    ends = _stage_ends(scene)
    names = scene.stage_names()
    block = max((ends[n] for n, st in zip(names, scene.stages, strict=True)
                 if st.kind == "insert"), default=0)  # fmt: skip
    if step < block:
        return f"the insert stages end at step {block}"
    if step >= scene.total_steps:
        return f"the scene ends at step {scene.total_steps}"
    for n, st in zip(names, scene.stages, strict=True):
        if st.insertion is not None and ends[n] - st.steps < step < ends[n]:
            return f"stage {n!r} inserts from step {ends[n] - st.steps} to {ends[n]}"
    return None


def restart_deck(scene: Scene, restart: str | os.PathLike, step: int) -> str:
    """The deck that runs ``scene`` from step ``step`` on, starting from ``restart``.

    Raises
    ------
    granxr.errors.DeckValueError
        If ``step`` is before the end of the insert stages, inside a stage with its own
        insertion, or not before the end of the scene; if the scene has multisphere clumps
        (LIGGGHTS 3.8 keeps no body state in a restart file); or if an extra command run
        before ``step`` is neither given again (computes, fixes, variables, regions, dumps,
        neighbour settings and their un-commands) nor kept by the restart file (``set``,
        ``velocity``, ``group``, ``create_atoms``, ``delete_atoms``, ``displace_atoms``:
        not repeated).

    Examples
    --------
    >>> import pathlib, tempfile
    >>> from granxr.simulation.scene import example_scene, Stage
    >>> s = example_scene(stages=(*example_scene().stages, Stage("run", 500, name="more")))
    >>> restart = pathlib.Path(tempfile.mkdtemp()) / "restart_fill.restart"
    >>> _ = restart.write_bytes(b"")  # as LIGGGHTS would write it at the end of "fill"
    >>> deck = restart_deck(s, restart, 3000)
    >>> f'read_restart "{restart}"' in deck, "insert/pack" in deck
    (True, False)
    >>> deck.count("\\nrun "), "run 500" in deck
    (1, True)
    """
    from granxr.errors import DeckValueError
    from granxr.simulation import deck as d

    ends = _stage_ends(scene)
    names = scene.stage_names()
    # the extra commands LIGGGHTS ran before the step: those of the stages that began before
    ran = [(n, st.extra_commands) for n, st in zip(names, scene.stages, strict=True)
           if ends[n] - st.steps < step]  # fmt: skip
    _check_restartable(scene, ran)
    why = _why_not(scene, step)
    if why is not None:
        raise DeckValueError(f"scene {scene.name!r}: a restart at step {step} cannot continue "
                             f"it ({why})")  # fmt: skip
    full = d.to_deck(scene)
    # the head of the full deck, without box creation and insertion
    head, _, _ = full.partition("\n# stage ")
    kept = []
    for line in head.splitlines():
        if line.startswith("region domain "):
            kept.append(f"read_restart {d._path(os.path.abspath(restart), 'restart file')}")
        elif line.startswith(
            ("create_box ", "read_data ", "region insertion_region ", "fix ins ", "restart ")
        ):  # fmt: skip (templates stay: stage insertions)
            continue
        else:
            kept.append(line)
    done = [i for i, n in enumerate(names) if ends[n] <= step]
    first = len(done)
    start = ends[names[first]] - scene.stages[first].steps
    tail = list(scene.stages[first:])
    # the extra commands that ran before the step, given again (what they define) at the
    # head of the first stage, in order; a stage resumed inside has run its own as well
    again = [c for i in done for c in _reissued(scene.stages[i].extra_commands)]
    own = tail[0].extra_commands if step == start else tuple(_reissued(tail[0].extra_commands))
    tail[0] = dataclasses.replace(tail[0], steps=ends[names[first]] - step, name=names[first],
                                  extra_commands=(*again, *own))  # fmt: skip
    replay = d._StageActions(scene)
    lines = ["", f"# resumed at step {step} (stage {names[first]!r} began at step {start}); "
             "the staged actions before it:"]  # fmt: skip
    for i in done:  # without their insertions (those particles are in the restart file)
        lines += replay.lines(names[i], dataclasses.replace(scene.stages[i], insertion=None))
    # the tail's stages, kinds "run" and without actions (their outputs decide its dumps);
    # the actions come from the scene's stages, written from the replayed state
    bare = dict(
        remove=None, add=None, motion=None, stop_motion=None, dt=None, gravity=None, servo=None
    )
    tail_scene = scene.replace(stages=tuple(
        dataclasses.replace(st, name=n, kind="run", **bare)
        for st, n in zip(tail, names[first:], strict=True)))  # fmt: skip
    if scene.heat is not None:  # the temperatures are in the restart file: set none again
        t0 = scene.heat.values("temperature", [s.name for s in scene.species])[0]
        tail_scene = tail_scene.replace(heat=dataclasses.replace(scene.heat, temperature=t0))
    by_name = dict(zip(names, scene.stages, strict=True))
    stages = d._stages_section(tail_scene, "", [m for m in scene.meshes if m.wall], [],
                               lambda name, _st: replay.lines(name, by_name[name]))  # fmt: skip
    return "\n".join(kept + lines + stages) + "\n"


# What a part's deck does with the extra commands (Stage.extra_commands) that ran before its
# restart step: a restart file keeps atoms (their per-atom values, velocities), groups and
# the state of fixes given again with the same ID, but not the computes, fixes, variables,
# regions, dumps and neighbour settings themselves, which are given again in order (their
# un-commands too); the commands whose effect is in the atoms are not repeated.
_REISSUED = frozenset({
    "compute", "uncompute", "compute_modify", "fix", "unfix", "fix_modify", "variable",
    "region", "dump", "undump", "dump_modify", "neigh_modify", "neighbor",
})  # fmt: skip
_KEPT_IN_RESTART = frozenset({
    "set", "velocity", "group", "create_atoms", "delete_atoms", "displace_atoms",
})  # fmt: skip


def _reissued(commands: tuple[str, ...]) -> list[str]:
    """The extra commands a part's deck gives again (see :data:`_REISSUED`)."""
    return [c for c in commands if c.split()[0] in _REISSUED]


def _check_restartable(scene: Scene, ran: list[tuple[str, tuple[str, ...]]]) -> None:
    """Refuse what a restart deck cannot honour: multisphere clumps, and extra commands run
    before the restart step (``ran``: stage name, commands) that are neither given again
    nor kept by the restart file."""
    from granxr.errors import DeckValueError

    if any(getattr(sp, "clump", None) is not None for sp in scene.species):
        raise DeckValueError(
            f"scene {scene.name!r}: granxr cannot continue a run of multisphere clumps "
            "(Species.clump) from a restart file: LIGGGHTS 3.8 (PUBLIC) keeps no fix "
            "multisphere body state in it (Multisphere::writeRestart/restart are stubs), and "
            "a resumed clump run leaves an uninterrupted one within 100 steps; run it whole"
        )
    for name, commands in ran:
        for command in commands:
            word = command.split()[0]
            if word not in _REISSUED and word not in _KEPT_IN_RESTART:
                raise DeckValueError(
                    f"scene {scene.name!r}: granxr cannot continue a run from a restart file "
                    f"after the extra command {command!r} of stage {name!r}: it does not know "
                    f"whether the restart file keeps the effect of {word!r} (it gives again "
                    f"{', '.join(sorted(_REISSUED))}; it leaves out "
                    f"{', '.join(sorted(_KEPT_IN_RESTART))}); run it whole"
                )
