"""Restarts: go on after a run, pick up a killed run, and open a run with its parts as one.

A scene with ``restart_every`` or ``restart_at_stage_ends`` (see
:class:`~granxr.simulation.scene.Scene`) makes LIGGGHTS write restart files into the run's
``post/``. From them:

* :func:`continue_run` runs ``steps`` more steps after a completed run (a last stage like
  the run's last one: same outputs), in ``<workdir>/part-1`` (then ``part-2``, ...);
* :func:`resume_run` picks up a run that was killed (or timed out) from its last restart
  file, not from step 0, and runs the rest of the scene in ``<workdir>/part-<k>``;
* :func:`open_run` opens the run and its parts as one DataTree (``/particles`` and
  ``/meshes/walls`` along ``frame``; a part starts at the step of its restart file, so
  the frames an interrupted part wrote after that step are left out).

A part's deck (``part-<k>/in.granxr``) reads the restart file (``read_restart``) instead
of creating the box and inserting, writes the scene's materials, contact model, walls and
meshes again (LIGGGHTS keeps atoms, contact history and mesh motion in the restart file,
the fixes must be given again with the same IDs), replays the staged actions of the
stages before the restart step (walls removed, motion changed, dt, gravity), gives again
the computes, fixes, variables, regions and dumps their ``extra_commands`` defined (not
their ``set`` or ``velocity``: the atoms in the file have them) and runs the stages from
there; each part is a run directory of its own (deck, log, record, outputs). Heat scenes
continue with every grain's temperature from the file; multisphere clumps cannot continue
(LIGGGHTS 3.8 keeps no body state in a restart file).
A restart inside or before the insert stages cannot continue an insertion, so a run
killed then is not resumable (:func:`resume_point` is ``None``; run it again).

Examples
--------
>>> import tempfile
>>> from granxr.simulation.scene import example_scene
>>> from granxr.simulation import run
>>> d = run(example_scene(restart_at_stage_ends=True), tempfile.mkdtemp(), progress=False).workdir
>>> part = continue_run(d, 1000, progress=False)
>>> part.status, part.workdir.name, [int(s) for s, _ in restart_files(d)]
('ok', 'part-1', [3000, 4000])
>>> int(open_run(d)["particles"].timestep[-1])
4000
"""

from __future__ import annotations

import dataclasses
import json
import os
import re
import threading
from pathlib import Path
from typing import Any

from granxr._atomic import write_atomic
from granxr.errors import SimulationError
from granxr.simulation.runner import (
    DECK,
    LOG,
    PARTS,
    RunResult,
    execute_run,
    find_outputs,
    run_record,
)
from granxr.simulation.scene import Scene, Stage, load_scene

__all__ = [
    "continue_run",
    "resume_run",
    "resume_point",
    "resume_state",
    "restart_files",
    "restart_deck",
    "open_run",
    "run_thermo",
    "run_counts",
    "PARTS",
]

_RESTART_EVERY = re.compile(r"restart\.(\d+)$")
_STAGE_RESTART = re.compile(r"restart_([A-Za-z0-9_]+)\.restart$")


def _parts(workdir: Path) -> list[dict[str, Any]]:
    try:
        parts = json.loads((workdir / PARTS).read_text())
    except OSError:
        return []
    except ValueError:
        raise SimulationError(f"{workdir / PARTS}: damaged parts record") from None
    return parts if isinstance(parts, list) else []


def _scene(workdir: Path) -> Scene:
    path = workdir / "scene.toml"
    if not path.is_file():
        raise SimulationError(f"{workdir} has no scene.toml: only runs made from a Scene "
                              "can be continued or resumed")  # fmt: skip
    return load_scene(path)


def _full_scene(workdir: Path) -> Scene:
    """The run's scene with every continuation's stage appended (what has been asked)."""
    scene = _scene(workdir)
    extra = tuple(Stage(**p["stage"]) for p in _parts(workdir) if p.get("stage"))
    return scene.replace(stages=scene.stages + extra) if extra else scene


def _stage_ends(scene: Scene) -> dict[str, int]:
    ends, step = {}, 0
    for name, stage in zip(scene.stage_names(), scene.stages, strict=True):
        step += stage.steps
        ends[name] = step
    return ends


def _segment_dirs(workdir: Path) -> list[Path]:
    return [workdir, *(workdir / p["dir"] for p in _parts(workdir))]


def restart_files(workdir: str | os.PathLike) -> list[tuple[int, Path]]:
    """``(step, path)`` of the restart files of a run and its parts, by step.

    The step of ``post/restart.<step>`` is in its name, that of a stage's
    ``post/restart_<stage>.restart`` is the stage's last step. A file of a later part
    replaces one of the same step from an earlier part.

    Examples
    --------
    >>> import tempfile
    >>> from granxr.simulation.scene import example_scene
    >>> d = tempfile.mkdtemp()
    >>> _ = example_scene(restart_every=1000).save(f"{d}/scene.toml")
    >>> restart_files(d)  # nothing run yet
    []
    """
    workdir = Path(workdir)
    ends = _stage_ends(_full_scene(workdir))
    found: dict[int, Path] = {}
    for d in _segment_dirs(workdir):
        for path in sorted((d / "post").glob("restart*")):
            m, s = _RESTART_EVERY.search(path.name), _STAGE_RESTART.search(path.name)
            if m:
                found[int(m.group(1))] = path
            elif s and s.group(1) in ends:
                found[ends[s.group(1)]] = path
    return sorted(found.items())


_CUT_LOG_LOCK = threading.Lock()


def _read_cut_log(path: Path):
    """:func:`granxr.read_log` of a log whose last row a kill may have cut (that row is left
    out, without read_log's warning: expected here). ``warnings.catch_warnings`` changes the
    process's filters, so threads (a sweep resumes runs side by side) take turns here: one
    thread leaving it would otherwise drop the filter of another still inside."""
    import warnings

    from granxr.io.log import read_log

    with _CUT_LOG_LOCK, warnings.catch_warnings():
        warnings.filterwarnings("ignore", ".*last thermo row is incomplete", UserWarning)
        return read_log(path)


def _last_logged_step(log: Path) -> int | None:
    """The last whole thermo row's step of a (killed) run's log, or None."""
    from granxr.errors import LogFormatError

    try:
        steps = _read_cut_log(log)["step"].values
    except (OSError, LogFormatError, KeyError):
        return None
    return int(steps.max()) if len(steps) else None


def resume_point(workdir: str | os.PathLike) -> tuple[int, Path] | None:
    """The restart file a killed run in ``workdir`` would resume from, or ``None``.

    That is the latest restart file at or after the end of the insert stages, before the
    end and not inside a stage with an insertion of its own, whose step the log (of the run
    or of its last part) went past: LIGGGHTS may have been killed while writing the newest
    one. ``None`` when the run completed, or no such file exists.

    Examples
    --------
    >>> import tempfile
    >>> from granxr.simulation.scene import example_scene
    >>> d = tempfile.mkdtemp()
    >>> _ = example_scene(restart_every=1000).save(f"{d}/scene.toml")
    >>> resume_point(d) is None
    True
    """
    workdir = Path(workdir)
    scene = _full_scene(workdir)
    last = _segment_dirs(workdir)[-1]
    record = run_record(last)
    if record is not None and record.get("status") != "failed":
        return None  # the last segment completed
    logged = _last_logged_step(last / LOG)
    usable = [(s, p) for s, p in restart_files(workdir)
              if _why_not(scene, s) is None and logged is not None and s < logged]  # fmt: skip
    return usable[-1] if usable else None


def resume_state(
    workdir: str | os.PathLike, deck: str, *, nprocs: int | None = None
) -> tuple[str, int] | None:
    """How a sweep takes up its run of ``deck`` in ``workdir`` (``resume=True``).

    ``("cached", step)``: the run died and was resumed from the restart file of ``step``,
    and its last part completed ``ok`` (with ``nprocs`` and the same executables);
    ``("resume", step)``: it died and :func:`resume_run` can go on from the restart file of
    ``step`` (:func:`resume_point`; its restart deck can be written); ``None``: neither
    (never run, completed, another deck, continued by :func:`continue_run`, no usable
    restart file): the sweep runs it from step 0.

    Examples
    --------
    >>> import tempfile
    >>> from granxr.simulation.scene import example_scene
    >>> from granxr.simulation import run
    >>> scene = example_scene(restart_every=1000)
    >>> d = run(scene, tempfile.mkdtemp(), progress=False).workdir
    >>> resume_state(d, scene.to_deck()) is None  # it completed
    True
    """
    from granxr.errors import GranxrError
    from granxr.simulation.runner import is_complete

    workdir = Path(workdir).absolute()
    try:
        if (workdir / DECK).read_text() != deck:
            return None
        parts = _parts(workdir)
        if any(p.get("stage") for p in parts):
            return None  # continued after it completed: not the run of this deck alone
        if parts:
            last = workdir / parts[-1]["dir"]
            if is_complete(last, (last / DECK).read_text(), nprocs=nprocs):
                return "cached", int(parts[-1]["step"])
        point = resume_point(workdir)
        if point is None:
            return None
        restart_deck(_full_scene(workdir), point[1], point[0])  # refuses what it cannot
    except (GranxrError, OSError, KeyError, TypeError, ValueError):
        return None  # no scene, damaged records, a scene a restart deck refuses: run again
    return "resume", point[0]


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


def run_counts(workdir: str | os.PathLike) -> dict[str, Any]:
    """The counts of a run and its parts as one run (what a :class:`RunResult` holds).

    ``atoms``: the thermo ``Atoms`` over every part's steps (:func:`run_thermo`);
    ``inserted``: the insertions of every part up to the step the next part took over at
    (those an interrupted part made after it are made again, or not, by the next part);
    ``requested``: what the run's scene and its continuations ask for; ``lost``: the
    particles at the first thermo step plus those inserted after it, minus those left at the
    last (at least every drop of ``atoms``, across parts too); ``warnings``: every part's.

    Examples
    --------
    >>> import tempfile
    >>> from granxr.simulation.scene import example_scene
    >>> from granxr.simulation import run
    >>> d = run(example_scene(restart_at_stage_ends=True), tempfile.mkdtemp(),
    ...         progress=False).workdir
    >>> part = continue_run(d, 500, progress=False)
    >>> c = run_counts(d)
    >>> c["inserted"], c["requested"], c["lost"], int(c["atoms"].step[-1])
    (50, 50, 0, 3500)
    """
    import numpy as np

    from granxr.errors import LogFormatError
    from granxr.simulation.runner import _tally

    workdir = Path(workdir).absolute()
    ends = [p["step"] for p in _parts(workdir)] + [None]
    steps, counts, messages = [], [], []
    for d, end in zip(_segment_dirs(workdir), ends, strict=True):
        try:
            log = _read_cut_log(d / LOG)  # a killed part's last row is cut: left out
        except (OSError, LogFormatError):
            continue
        keep = slice(None) if end is None else log["insertion_step"].values <= end
        steps.append(log["insertion_step"].values[keep])
        counts.append(log["insertion_count"].values[keep])
        messages += [str(t) for t in log["message_text"].values if str(t).startswith("WARNING")]
    thermo = run_thermo(workdir)
    atoms = thermo["Atoms"] if thermo is not None and "Atoms" in thermo else None
    if atoms is not None:
        atoms = atoms.dropna("step")
    return _tally(_full_scene(workdir), atoms, np.concatenate(steps or [[]]),
                  np.concatenate(counts or [[]]), tuple(messages))  # fmt: skip


def _as_whole(workdir: Path, result: RunResult) -> RunResult:
    """``result`` (of a part, or the run's last part) with the counts of the whole run in
    ``workdir`` and, when it completed, its status judged on them (``cached`` stays
    ``cached`` when the whole run is ``ok``)."""
    from granxr.simulation.runner import _judge

    if not result.complete:
        return result
    counts = run_counts(workdir)
    status, error = _judge(workdir, counts)
    if status == "ok" and result.status == "cached":
        status = "cached"
    return dataclasses.replace(result, status=status, error=error, **counts)


def _run_part(workdir: Path, deck: str, part: dict[str, Any], **kwargs: Any) -> RunResult:
    """Run a part; its result and record say what the whole run did (its counts and
    status), so a part that completed a run which lost grains before it is not ``ok``."""
    from granxr.simulation.runner import MARKER

    parts = _parts(workdir)
    k = len(parts) + 1
    part = {"dir": f"part-{k}", **part}
    write_atomic(workdir / PARTS, json.dumps([*parts, part], indent=1))
    result = _as_whole(workdir, execute_run(deck, workdir / part["dir"], **kwargs))
    record = run_record(result.workdir)
    if record is not None:
        record.update(status=result.status, error=result.error, inserted=result.inserted,
                      requested=result.requested, lost=result.lost,
                      warnings=list(result.warnings), counts="whole run")  # fmt: skip
        write_atomic(result.workdir / MARKER, json.dumps(record, indent=1))
    return result


def continue_run(
    workdir: str | os.PathLike,
    steps: int,
    *,
    nprocs: int = 1,
    timeout: float | None = None,
    progress: bool | None = None,
) -> RunResult:
    """Run ``steps`` more steps after a completed run (or its last continuation).

    The new part (``<workdir>/part-<k>``) starts from the restart file the run wrote at
    its last step and repeats the last stage's outputs; :func:`open_run` opens it with
    the run.

    Returns
    -------
    RunResult
        The part's (``workdir``, deck, outputs, log), with the whole run's counts
        (:func:`run_counts`) and its status judged on them (the part's record says the
        same).

    Raises
    ------
    SimulationError
        If the run (its last part) did not complete, or wrote no restart file at its
        last step (give the scene ``restart_at_stage_ends=True``, or ``restart_every``
        dividing the step count).

    Examples
    --------
    >>> import tempfile
    >>> from granxr.simulation.scene import example_scene
    >>> from granxr.simulation import run
    >>> d = run(example_scene(), tempfile.mkdtemp(), progress=False).workdir
    >>> continue_run(d, 100)  # doctest: +ELLIPSIS
    Traceback (most recent call last):
    ...
    granxr.errors.SimulationError: ... wrote no restart file at its last step (3000); ...
    """
    from granxr.simulation._validate import integer

    integer(steps, "steps")
    workdir = Path(workdir).absolute()
    scene = _full_scene(workdir)
    last = _segment_dirs(workdir)[-1]
    record = run_record(last)
    if record is None:
        raise SimulationError(f"the run in {last} did not complete; resume it "
                              "(resume_run) before continuing it")  # fmt: skip
    files = dict(restart_files(workdir))
    end = scene.total_steps
    if end not in files:
        raise SimulationError(
            f"the run in {workdir} wrote no restart file at its last step ({end}); give the "
            "scene restart_at_stage_ends=True (or restart_every dividing the step count)"
        )
    stage = dataclasses.replace(scene.stages[-1], kind="run", steps=steps,
                                name=f"part{len(_parts(workdir)) + 1}", remove=None, add=None,
                                motion=None, stop_motion=None, dt=None, gravity=None,
                                servo=None)  # fmt: skip
    full = scene.replace(stages=(*scene.stages, stage))
    deck = restart_deck(full, files[end], end)
    plain = {k: v for k, v in full.to_dict()["stages"][-1].items()}
    return _run_part(workdir, deck, {"step": end, "restart": str(files[end]), "stage": plain},
                     nprocs=nprocs, timeout=timeout, progress=progress)  # fmt: skip


def resume_run(
    workdir: str | os.PathLike,
    *,
    nprocs: int = 1,
    timeout: float | None = None,
    progress: bool | None = None,
) -> RunResult:
    """Pick up a run that was killed or timed out from its last restart file.

    The rest of the scene runs in ``<workdir>/part-<k>`` (see :func:`resume_point` for
    which restart file is used); :func:`open_run` opens the whole run.

    Returns
    -------
    RunResult
        The part's (``workdir``, deck, outputs, log), with the whole run's counts
        (:func:`run_counts`: ``inserted`` by the run before it died too, ``lost`` from
        step 0) and its status judged on them: a run that lost grains before the restart
        step is ``lost_particles``, not ``ok`` (the part's record says the same).

    Raises
    ------
    SimulationError
        If the run completed, there is no restart file to resume from, or the run's deck
        (``in.granxr``) is not its scene's (``scene.toml``).

    Examples
    --------
    >>> import tempfile
    >>> from granxr.simulation.scene import example_scene
    >>> from granxr.simulation import run
    >>> d = run(example_scene(), tempfile.mkdtemp(), progress=False).workdir
    >>> resume_run(d)  # doctest: +ELLIPSIS
    Traceback (most recent call last):
    ...
    granxr.errors.SimulationError: nothing to resume in ...: the run completed, ...
    """
    workdir = Path(workdir).absolute()
    scene = _scene(workdir)
    deck = workdir / DECK
    if not deck.is_file() or deck.read_text() != scene.to_deck():
        raise SimulationError(f"{deck} is not the deck of {workdir / 'scene.toml'}: the "
                              "restart files may be another run's; run it again")  # fmt: skip
    point = resume_point(workdir)
    if point is None:
        raise SimulationError(
            f"nothing to resume in {workdir}: the run completed, or it wrote no restart file "
            "after its insert stages that its log went past (run it again)"
        )
    step, path = point
    deck = restart_deck(_full_scene(workdir), path, step)
    return _run_part(workdir, deck, {"step": step, "restart": str(path)},
                     nprocs=nprocs, timeout=timeout, progress=progress)  # fmt: skip


def open_run(workdir: str | os.PathLike):
    """A run and its parts (:func:`continue_run`, :func:`resume_run`) as one DataTree.

    ``/particles`` and ``/meshes/walls`` follow each other along ``frame`` (each part's
    frames from its restart step on; a step two parts wrote appears once); ``/contacts``
    joins every part's contacts; ``/log`` holds the thermo rows of the run and its parts
    (:func:`run_thermo`). Each part's log file stays in its directory.

    Examples
    --------
    >>> import tempfile
    >>> from granxr.simulation.scene import example_scene
    >>> from granxr.simulation import run
    >>> d = run(example_scene(), tempfile.mkdtemp(), progress=False).workdir
    >>> open_run(d)["particles"].sizes["frame"]
    7
    """
    import numpy as np

    from granxr.io.trajectory import _concat_frames
    from granxr.simulation.ingestion import open_run_particles, open_run_system, unique_frames

    workdir = Path(workdir).absolute()
    dirs = _segment_dirs(workdir)
    starts = [p["step"] for p in _parts(workdir)] + [None]
    scene = _scene(workdir)
    dt = None if any(st.dt is not None for st in scene.stages) else _dt(scene)
    outputs = [find_outputs(d, scene if d == workdir else None) for d in dirs]
    sources: dict[str, Any] = {}
    for kind, key in (("particles", "particles"), ("mesh", "meshes")):
        parts, files = [], []
        for out, limit in zip(outputs, starts, strict=True):
            paths = [str(p) for p in out[kind]]
            if not paths:
                continue
            ds = unique_frames(open_run_particles(paths, dt) if kind == "particles"
                                else _open_mesh(paths))  # fmt: skip
            if limit is not None:
                keep = np.flatnonzero(ds["timestep"].values <= limit)
                ds = ds.isel(frame=keep)
            parts.append(ds)
            files.append(paths[0])
        if parts:
            ds = parts[0] if len(parts) == 1 else _concat_frames(parts, files)
            if "frame" in ds.dims:
                ds = ds.assign_coords(frame=np.arange(ds.sizes["frame"]))
            sources[key] = ds if kind == "particles" else {"walls": ds}
    contacts = [str(p) for out in outputs for p in out["contacts"]]
    if contacts:
        sources["contacts"] = contacts
    if len(dirs) == 1 and (workdir / LOG).exists():
        sources["log"] = str(workdir / LOG)
    elif len(dirs) > 1:
        thermo = run_thermo(workdir)
        if thermo is not None:
            sources["log"] = thermo
    if (workdir / DECK).exists():
        sources["deck"] = str(workdir / DECK)
    return open_run_system(sources)


def run_thermo(workdir: str | os.PathLike):
    """The thermo rows of a run and its parts as one Dataset on ``step`` (``None``: no log).

    Each segment's rows (variables on ``step`` only) up to the step the next part took
    over at, so a step two parts wrote appears once, from the later part; a killed
    segment's cut last row is left out.

    Examples
    --------
    >>> import tempfile
    >>> from granxr.simulation.scene import example_scene
    >>> from granxr.simulation import run
    >>> d = run(example_scene(), tempfile.mkdtemp(), progress=False).workdir
    >>> int(run_thermo(d)["step"][-1])
    3000
    """
    import xarray as xr

    from granxr.simulation.results import _thermo

    workdir = Path(workdir).absolute()
    ends = [p["step"] for p in _parts(workdir)] + [None]
    logs = []
    for d, end in zip(_segment_dirs(workdir), ends, strict=True):
        if not (d / LOG).is_file():
            continue
        log = _thermo(_read_cut_log(d / LOG))  # a killed segment's last row is cut: left out
        if end is not None:
            log = log.isel(step=(log["step"].values < end).nonzero()[0])
        logs.append(log)
    if not logs:
        return None
    return xr.concat(logs, "step", join="outer") if len(logs) > 1 else logs[0]


def _open_mesh(paths: list[str]):
    import granxr

    return granxr.open_mesh(paths)


def _dt(scene: Scene) -> float:
    from granxr.simulation.deck import resolve_timestep

    return resolve_timestep(scene)[0]
