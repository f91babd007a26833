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
from pathlib import Path
from typing import Any

from granxr._atomic import write_atomic
from granxr.errors import SimulationError
from granxr.simulation._restart_deck import _why_not, restart_deck
from granxr.simulation._restart_join import open_run, run_counts, run_thermo
from granxr.simulation._restart_records import (
    _full_scene,
    _parts,
    _read_cut_log,
    _scene,
    _segment_dirs,
    _stage_ends,
)
from granxr.simulation.runner import (
    DECK,
    LOG,
    PARTS,
    RunResult,
    execute_run,
    run_record,
)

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
