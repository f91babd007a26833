"""Run LIGGGHTS on a scene or a deck in a working directory (:func:`run`).

Every run, successful or not, is described by a :class:`RunResult` (status, return
code, error line, log tail, elapsed time, paths, the atom count over time, lost
particles, LIGGGHTS' warnings); :func:`run` raises for a failed one, :func:`execute_run`
(what sweeps use) returns it.

A run owns its directory's outputs: before LIGGGHTS starts, the files the deck's
``dump`` commands will write (``post/particles_fill.dump``, ``post/mesh_flow_*.vtk``,
...), the log, the screen output and the marker of an earlier run there are removed, so
a shorter rerun never mixes in an older run's frames. A deck that dumps outside its
run directory is refused.

A run that completed is ``ok`` only if it kept every particle it inserted and inserted
as many as the scene asked for; otherwise its status is ``lost_particles`` or
``short_insertion`` (``result.ok`` is False, ``result.complete`` True, and :func:`run`
warns with :class:`RunWarning`). The counts come from the log: the thermo ``atoms``
column and LIGGGHTS' insertion ``INFO`` lines (:func:`granxr.read_log`).

The solver runs in a subprocess whose working directory is an argument (granxr
never changes its own), with unbuffered output (``stdbuf -o0 -e0``) so LIGGGHTS'
error text survives an ``MPI_Abort``; ``mpirun -np n`` is used when ``nprocs > 1``.
The screen output is kept in ``liggghts.out`` next to ``log.liggghts``. A timeout
kills the whole process group with SIGKILL (LIGGGHTS ignores SIGTERM). A run that
LIGGGHTS ran to the end leaves a small ``.granxr-run.json`` record (status, deck digest,
``nprocs``, the LIGGGHTS and ``mpirun`` executables, atom counts, warnings); a failed,
killed or unfinished run leaves none. A resume skips a run only when that record says
``ok`` for the same deck, ``nprocs`` and executables (:func:`is_complete`).

Examples
--------
>>> import shutil, tempfile
>>> from granxr.simulation.scene import example_scene
>>> from granxr.simulation import run
>>> if shutil.which("liggghts"):  # doctest: +SKIP
...     result = run(example_scene(), tempfile.mkdtemp(), progress=False)
...     int(result.log.Atoms[-1])
50
"""

from __future__ import annotations

import dataclasses
import json
import os
import re
import shutil
import signal
import time
import warnings
from pathlib import Path
from typing import Any

from granxr._atomic import write_atomic
from granxr.errors import SimulationError, SimulationTimeout
from granxr.simulation._process import execute
from granxr.simulation.scene import Scene
from granxr.simulation.workdir import (
    COMPLETE,
    DECK,
    LOG,
    MARKER,
    PARTS,
    SCREEN,
    STATUSES,
    deck_digest,
    deck_outputs,
    find_outputs,
    is_complete,
    marker_elapsed,
    prepare_workdir,
    run_record,
    solver_identity,
    system_inputs,
)

__all__ = [
    "run",
    "execute_run",
    "RunResult",
    "RunWarning",
    "prepare_workdir",
    "finish_run",
    "cached_result",
    "run_record",
    "deck_outputs",
    "solver_identity",
    "COMPLETE",
    "liggghts_command",
    "is_complete",
    "deck_digest",
    "find_outputs",
    "system_inputs",
    "marker_elapsed",
    "MARKER",
    "PARTS",
    "DECK",
    "LOG",
    "SCREEN",
]

_RUN_CMD = re.compile(r"^\s*run\s+(\d+)", re.MULTILINE)
_SHORT_WARNING = "Less insertions than requested"


class RunWarning(UserWarning):
    """A run completed but lost particles or inserted fewer than asked (see its status)."""


def liggghts_command(
    deck: str, nprocs: int = 1, *, extra: tuple[str, ...] = (), log: str | None = LOG
) -> list[str]:
    """The argument list that runs LIGGGHTS on ``deck`` (relative to the run directory).

    Raises
    ------
    SimulationError
        If the ``liggghts`` executable (or ``mpirun`` for ``nprocs > 1``) is not found.

    Examples
    --------
    >>> import shutil
    >>> cmd = liggghts_command("in.granxr", 2) if shutil.which("liggghts") else ["mpirun"]
    >>> any(part.endswith("mpirun") for part in cmd)
    True
    """
    exe = shutil.which("liggghts")
    if exe is None:
        raise SimulationError("LIGGGHTS is not installed (no 'liggghts' on PATH)")
    cmd = [exe, "-in", deck, *(["-log", log] if log else []), *extra]
    stdbuf = shutil.which("stdbuf")
    if stdbuf:
        cmd = [stdbuf, "-o0", "-e0", *cmd]
    if nprocs > 1:
        mpirun = shutil.which("mpirun")
        if mpirun is None:
            raise SimulationError("mpirun is not installed; use nprocs=1")
        cmd = [mpirun, "-np", str(nprocs), "--oversubscribe", *cmd]
    setpriv = shutil.which("setpriv")
    if setpriv:
        # LIGGGHTS (or mpirun) gets SIGKILL if the Python process that started it dies,
        # so a killed sweep leaves no orphan writing into a run directory
        cmd = [setpriv, "--pdeathsig", "KILL", "--", *cmd]
    return cmd


@dataclasses.dataclass
class RunResult:
    """What a run did and left behind (successful or not).

    Attributes
    ----------
    workdir : Path
        The run directory.
    deck : Path
        The input deck that was run.
    returncode : int
        LIGGGHTS' exit status (0 for a successful run, -9 when it was killed).
    elapsed : float
        Wall time (s).
    outputs : dict
        Output files by kind (``particles``, ``mesh``, ``contacts``), in stage order.
    scene : Scene or None
        The scene, when the run was made from one.
    status : {"ok", "cached", "lost_particles", "short_insertion", "failed", "timeout"}
        ``cached``: a sweep found the run already ``ok`` with the same deck, ``nprocs``
        and executables. ``lost_particles``: the run completed but ended with fewer
        particles than it had and inserted. ``short_insertion``: it completed with
        every particle it inserted, but inserted fewer than the scene asked for (or
        LIGGGHTS warned ``Less insertions than requested``).
    error : str
        The first error line, or what a completed run that is not ``ok`` lacked
        (empty for an ``ok`` run).
    log_tail : str
        The last lines LIGGGHTS printed, for a failed run.
    atoms : xarray.DataArray or None
        The atom count over the thermo steps (``atoms(step)``, from the log's thermo
        output); ``None`` when the log has no ``atoms`` column.
    inserted : int
        Particles LIGGGHTS reported inserting (its insertion ``INFO`` lines).
    requested : int or None
        Particles the scene asked to insert (``None`` for a volume fraction or a deck).
    lost : int
        Particles lost: those present at the first thermo step plus those inserted
        after it, minus those left at the end (at least every drop of ``atoms``).
    warnings : tuple of str
        Every ``WARNING:`` line LIGGGHTS wrote to the log.

    Examples
    --------
    >>> import tempfile
    >>> from granxr.simulation.scene import example_scene
    >>> result = run(example_scene(), tempfile.mkdtemp(), progress=False)
    >>> result.status, [p.name for p in result.files], int(result.log.Atoms[-1])
    ('ok', ['particles_fill.dump'], 50)
    >>> result.inserted, result.requested, result.lost, int(result.atoms[-1]), result.warnings
    (50, 50, 0, 50, ())
    >>> result.open()["particles"].sizes["frame"]
    7
    """

    workdir: Path
    deck: Path
    returncode: int
    elapsed: float
    outputs: dict[str, list[Path]]
    scene: Scene | None = None
    status: str = "ok"
    error: str = ""
    log_tail: str = ""
    atoms: Any = None
    inserted: int = 0
    requested: int | None = None
    lost: int = 0
    warnings: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        if self.status not in STATUSES:
            raise ValueError(f"RunResult.status must be one of {STATUSES}, got {self.status!r}")
        self.warnings = tuple(self.warnings)

    @property
    def ok(self) -> bool:
        """True for a run that completed as asked (``ok`` or ``cached``): it kept every
        particle and inserted all it was asked to."""
        return self.status in ("ok", "cached")

    @property
    def complete(self) -> bool:
        """True for a run whose deck LIGGGHTS ran to the end (``ok``, ``cached``,
        ``lost_particles``, ``short_insertion``), trustworthy or not."""
        return self.status in COMPLETE

    def exception(self, prefix: str = "") -> SimulationError | None:
        """The error of a run that is not ``ok`` (:class:`~granxr.errors.SimulationTimeout`
        for a timeout), its message starting with ``prefix``; ``None`` for an ``ok`` run.

        Examples
        --------
        >>> r = RunResult(Path("r"), Path("r/in.granxr"), 1, 0.5, {}, status="failed",
        ...               error="LIGGGHTS failed in r: ERROR: Lost atoms")
        >>> r.exception("run 'a': ")
        SimulationError("run 'a': LIGGGHTS failed in r: ERROR: Lost atoms")
        """
        if self.ok:
            return None
        cls = SimulationTimeout if self.status == "timeout" else SimulationError
        return cls(prefix + self.error, returncode=self.returncode, log_tail=self.log_tail,
                   workdir=str(self.workdir))  # fmt: skip

    def raise_for_status(self) -> RunResult:
        """Raise the run's error if it is not ``ok``; return the result otherwise.

        Examples
        --------
        >>> RunResult(Path("r"), Path("r/in.granxr"), 0, 1.0, {}).raise_for_status().status
        'ok'
        """
        exc = self.exception()
        if exc is not None:
            raise exc
        return self

    @property
    def log_path(self) -> Path:
        return self.workdir / LOG

    @property
    def log(self):
        """The thermo log as a Dataset (:func:`granxr.read_log`)."""
        from granxr.io.log import read_log

        return read_log(self.log_path)

    @property
    def files(self) -> list[Path]:
        """Every output file, sorted."""
        return sorted({p for paths in self.outputs.values() for p in paths})

    def open(self):
        """The run as a DataTree (``/particles``, ``/meshes/walls``, ``/contacts``).

        Opens the run's outputs as :func:`granxr.simulation.ingestion.ingest` does (with
        :func:`granxr.open_system`): every stage's particle output, text dumps and VTK
        series alike, one after the other along ``frame``; a timestep that two stages both
        wrote appears once.
        """
        from granxr.simulation.ingestion import open_run_system

        kwargs = system_inputs(self.outputs)
        if self.log_path.exists():
            kwargs["log"] = str(self.log_path)
        if self.deck.exists():
            kwargs["deck"] = str(self.deck)
        return open_run_system(kwargs)


def _deck_text(scene_or_deck: Scene | str | os.PathLike) -> tuple[str, Scene | None]:
    if isinstance(scene_or_deck, Scene):
        return scene_or_deck.to_deck(), scene_or_deck
    if isinstance(scene_or_deck, os.PathLike) or (
        isinstance(scene_or_deck, str) and "\n" not in scene_or_deck
    ):
        path = Path(scene_or_deck)
        if not path.is_file():
            raise SimulationError(f"deck file {str(path)!r} does not exist")
        return path.read_text(), None
    if isinstance(scene_or_deck, str):
        return scene_or_deck, None
    raise TypeError(f"run() needs a Scene, deck text or deck path, got {type(scene_or_deck)}")


def run(
    scene_or_deck: Scene | str | os.PathLike,
    workdir: str | os.PathLike,
    *,
    nprocs: int = 1,
    timeout: float | None = None,
    progress: bool | None = None,
) -> RunResult:
    """Run LIGGGHTS on a scene (or deck) in ``workdir``.

    The outputs an earlier run left in ``workdir`` that this deck writes are removed
    first (see :func:`prepare_workdir`): the run's outputs are its own.

    Parameters
    ----------
    scene_or_deck : Scene, str or path-like
        A :class:`~granxr.simulation.scene.Scene`, the text of a deck, or the path of a
        deck file. A scene's deck is written to ``workdir/in.granxr`` and the scene to
        ``workdir/scene.toml``.
    workdir : str or path-like
        The run directory (created; LIGGGHTS runs there, granxr stays where it is).
    nprocs : int
        MPI processes (``mpirun -np nprocs`` when > 1).
    timeout : float, optional
        Seconds before LIGGGHTS (its whole process group) is killed with SIGKILL.
    progress : bool, optional
        Show a progress bar fed by the thermo steps (default: the global option).

    Returns
    -------
    RunResult
        For a run that completed; its ``status`` is ``lost_particles`` or
        ``short_insertion`` (and ``ok`` False) when it did not keep or insert every
        particle, and then a :class:`RunWarning` says so.

    Raises
    ------
    SimulationError
        LIGGGHTS failed; carries ``returncode``, ``log_tail`` (its error text) and
        ``workdir`` (kept, with the log). Also when the deck dumps outside ``workdir``.
    SimulationTimeout
        The run took longer than ``timeout`` and was killed.

    Examples
    --------
    >>> import tempfile
    >>> from granxr.simulation.scene import example_scene
    >>> result = run(example_scene(), tempfile.mkdtemp(), progress=False)
    >>> result.outputs["particles"][0].name
    'particles_fill.dump'
    """
    result = execute_run(scene_or_deck, workdir, nprocs=nprocs, timeout=timeout,
                         progress=progress)  # fmt: skip
    if not result.complete:
        result.raise_for_status()
    if not result.ok:
        warnings.warn(RunWarning(result.error), stacklevel=2)
    return result


def execute_run(
    scene_or_deck: Scene | str | os.PathLike,
    workdir: str | os.PathLike,
    *,
    nprocs: int = 1,
    timeout: float | None = None,
    progress: bool | None = None,
) -> RunResult:
    """Like :func:`run`, but a LIGGGHTS failure or timeout is reported in the result.

    Returns
    -------
    RunResult
        ``status`` ``ok``, ``lost_particles``, ``short_insertion``, ``failed`` or
        ``timeout``; a completed run's record (``.granxr-run.json``) says the same.

    Raises
    ------
    SimulationError
        Only when LIGGGHTS cannot be started (not installed, missing deck file, a deck
        that dumps outside ``workdir``).

    Examples
    --------
    >>> import tempfile
    >>> from granxr.simulation.scene import example_scene
    >>> bad = example_scene().to_deck().replace("run 3000", "run 3000 upto nonsense")
    >>> result = execute_run(bad, tempfile.mkdtemp(), progress=False)
    >>> result.status, result.returncode != 0, "ERROR" in result.error
    ('failed', True, True)
    """
    if isinstance(nprocs, bool) or not isinstance(nprocs, int) or nprocs < 1:
        raise ValueError(f"nprocs must be a positive integer, got {nprocs!r}")
    deck, scene = _deck_text(scene_or_deck)
    workdir = prepare_workdir(workdir, deck)
    write_atomic(workdir / DECK, deck)
    if scene is not None:
        scene.save(workdir / "scene.toml")
    total = scene.total_steps if scene is not None else sum(map(int, _RUN_CMD.findall(deck)))
    cmd = liggghts_command(DECK, nprocs)

    start = time.monotonic()
    returncode, tail, error_lines = execute(
        cmd, workdir, timeout=timeout, total=total, progress=progress, screen=SCREEN
    )
    elapsed = time.monotonic() - start
    if returncode is None:
        status, returncode = "timeout", -signal.SIGKILL
        error = f"LIGGGHTS ran longer than {timeout} s in {workdir} and was killed"
    elif returncode != 0 or error_lines:
        what = error_lines[0] if error_lines else f"exit status {returncode}"
        status, error = "failed", f"LIGGGHTS failed in {workdir}: {what}"
    else:
        status, error, tail = "ok", "", ""
    return finish_run(workdir, scene, deck, nprocs=nprocs, status=status, returncode=returncode,
                      elapsed=elapsed, error=error, log_tail=tail)  # fmt: skip


def finish_run(
    workdir: Path,
    scene: Scene | None,
    deck: str,
    *,
    nprocs: int,
    status: str,
    returncode: int,
    elapsed: float,
    error: str = "",
    log_tail: str = "",
    record: dict[str, Any] | None = None,
) -> RunResult:
    """The result of a LIGGGHTS process that ended in ``workdir``, and its record.

    ``status`` is what the process did (``ok``, ``failed``, ``timeout``); an ``ok`` run
    becomes ``lost_particles`` or ``short_insertion`` when its log shows so, and every
    ``WARNING:`` line of its log is kept. A completed run gets its record
    (``.granxr-run.json``): the status, the deck digest, ``nprocs``, the executables
    (:func:`solver_identity`), the counts and warnings, and ``record``'s items.

    Examples
    --------
    >>> import tempfile, pathlib
    >>> d = pathlib.Path(tempfile.mkdtemp())
    >>> r = finish_run(d, None, "run 1\\n", nprocs=1, status="failed", returncode=1,
    ...                elapsed=0.1, error="LIGGGHTS failed: ERROR: x")
    >>> r.status, run_record(d), is_complete(d)
    ('failed', None, False)
    """
    # a killed or failed run's log may stop mid-row: it is counted only when LIGGGHTS
    # ran the deck to the end
    counts = _counts(workdir / LOG, scene) if status == "ok" else _no_counts(scene)
    if status == "ok":
        status, error = _judge(workdir, counts)
    info = {"status": status, "returncode": returncode, "elapsed": elapsed, "nprocs": nprocs,
            "deck_sha256": deck_digest(deck), **solver_identity(nprocs), "error": error,
            **{k: v for k, v in counts.items() if k != "atoms"}, **(record or {})}  # fmt: skip
    if status in COMPLETE:
        write_atomic(workdir / MARKER, json.dumps(info, indent=1))
    return RunResult(
        workdir=workdir,
        deck=workdir / DECK,
        returncode=returncode,
        elapsed=elapsed,
        outputs=find_outputs(workdir, scene),
        scene=scene,
        status=status,
        error=error,
        log_tail=log_tail,
        **counts,
    )


def cached_result(workdir: str | os.PathLike, scene: Scene | None) -> RunResult:
    """The result of an ``ok`` run found complete in ``workdir`` (status ``cached``),
    from its record and log (a sweep's resume).

    Examples
    --------
    >>> import tempfile
    >>> from granxr.simulation.scene import example_scene
    >>> d = run(example_scene(), tempfile.mkdtemp(), progress=False).workdir
    >>> r = cached_result(d, example_scene())
    >>> r.status, r.inserted, r.lost
    ('cached', 50, 0)
    """
    workdir = Path(workdir)
    counts = _counts(workdir / LOG, scene)
    return RunResult(workdir=workdir, deck=workdir / DECK, returncode=0,
                     elapsed=marker_elapsed(workdir), outputs=find_outputs(workdir, scene),
                     scene=scene, status="cached", **counts)  # fmt: skip


def _requested(scene: Scene | None) -> int | None:
    """Particles the scene asks to insert, with its stages' own insertions (None when only
    a volume fraction says)."""
    if scene is None:
        return None
    counts = [ins.count for ins in (scene.insertion, *(st.insertion for st in scene.stages))
              if ins is not None]  # fmt: skip
    return None if None in counts else sum(counts)


def _no_counts(scene: Scene | None) -> dict[str, Any]:
    return {"atoms": None, "inserted": 0, "requested": _requested(scene), "lost": 0,
            "warnings": ()}  # fmt: skip


def _counts(log_path: Path, scene: Scene | None) -> dict[str, Any]:
    """Atom counts and warnings of a run from its log (io's :func:`granxr.read_log`)."""
    from granxr.errors import LogFormatError
    from granxr.io.log import read_log

    try:
        log = read_log(log_path)
    except (OSError, LogFormatError):
        return _no_counts(scene)
    texts = [str(t) for t in log["message_text"].values]
    atoms = log["Atoms"] if "Atoms" in log else None
    return _tally(scene, atoms, log["insertion_step"].values, log["insertion_count"].values,
                  tuple(t for t in texts if t.startswith("WARNING")))  # fmt: skip


def _tally(scene: Scene | None, atoms: Any, insertion_steps: Any, insertion_counts: Any,
           warnings: tuple[str, ...]) -> dict[str, Any]:  # fmt: skip
    """The counts of a run (one log, or a run and its parts as one) from its thermo
    ``Atoms`` on ``step`` (or None), the steps and counts of its insertions, and its
    warnings: lost are those present at the first thermo step plus those inserted after it,
    minus those left at the end (at least every drop of ``atoms``)."""
    import numpy as np

    counts = _no_counts(scene)
    counts["warnings"] = tuple(warnings)
    counts["inserted"] = int(np.sum(insertion_counts))
    if atoms is None or not atoms.sizes["step"]:
        return counts
    atoms = atoms.rename("atoms")
    values = atoms.values.astype(float)
    later = np.asarray(insertion_steps) > int(atoms["step"].values[0])
    expected = values[0] + float(np.asarray(insertion_counts)[later].sum())
    drops = float((values[:-1] - values[1:]).clip(min=0).sum())
    counts["atoms"] = atoms
    counts["lost"] = int(max(expected - values[-1], drops, 0))
    return counts


def _judge(workdir: Path, counts: dict[str, Any]) -> tuple[str, str]:
    """``(status, error)`` of a run LIGGGHTS completed, from its counts and warnings."""
    if counts["lost"] > 0:
        kept = "" if counts["atoms"] is None else f", {int(counts['atoms'].values[-1])} left"
        return "lost_particles", (f"LIGGGHTS lost {counts['lost']} particles in {workdir} "
                                  f"({counts['inserted']} inserted{kept})")  # fmt: skip
    short = [w for w in counts["warnings"] if _SHORT_WARNING in w]
    asked = counts["requested"]
    if asked is not None and counts["inserted"] < asked:
        return "short_insertion", (f"LIGGGHTS inserted {counts['inserted']} of the {asked} "
                                   f"particles asked for in {workdir}")  # fmt: skip
    if short:
        return "short_insertion", f"LIGGGHTS inserted fewer particles than asked in {workdir}: " + (
            short[0])  # fmt: skip
    return "ok", ""
