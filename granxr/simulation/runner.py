"""Run LIGGGHTS on a scene or a deck in a working directory (:func:`run`).

Every run, successful or not, is described by a :class:`RunResult` (status, return
code, error line, log tail, elapsed time, paths); :func:`run` raises for a failed one,
:func:`execute_run` (what sweeps use) returns it.

The solver runs in a subprocess whose working directory is an argument (granxr
never changes its own), with unbuffered output (``stdbuf -o0 -e0``) so LIGGGHTS'
error text survives an ``MPI_Abort``; ``mpirun -np n`` is used when ``nprocs > 1``.
The screen output is kept in ``liggghts.out`` next to ``log.liggghts``. A timeout
kills the whole process group with SIGKILL (LIGGGHTS ignores SIGTERM). A
successful run leaves a small ``.granxr-run.json`` marker, which is how sweeps know
a run is complete.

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
import glob
import hashlib
import json
import os
import re
import shutil
import signal
import time
from pathlib import Path
from typing import Any

from granxr._atomic import write_atomic
from granxr.errors import SimulationError, SimulationTimeout
from granxr.simulation._process import execute
from granxr.simulation.scene import Scene

__all__ = [
    "run",
    "execute_run",
    "RunResult",
    "liggghts_command",
    "is_complete",
    "deck_digest",
    "find_outputs",
    "system_inputs",
    "marker_elapsed",
    "MARKER",
    "DECK",
    "LOG",
    "SCREEN",
]

DECK = "in.granxr"
LOG = "log.liggghts"
SCREEN = "liggghts.out"
MARKER = ".granxr-run.json"
STATUSES = ("ok", "cached", "failed", "timeout")
_RUN_CMD = re.compile(r"^\s*run\s+(\d+)", re.MULTILINE)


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
    status : {"ok", "cached", "failed", "timeout"}
        ``cached``: a sweep found the run already complete with the same deck.
    error : str
        The first error line (empty when the run succeeded).
    log_tail : str
        The last lines LIGGGHTS printed, for a failed run.

    Examples
    --------
    >>> import tempfile
    >>> from granxr.simulation.scene import example_scene
    >>> result = run(example_scene(), tempfile.mkdtemp(), progress=False)
    >>> result.status, [p.name for p in result.files], int(result.log.Atoms[-1])
    ('ok', ['particles_fill.dump'], 50)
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

    def __post_init__(self) -> None:
        if self.status not in STATUSES:
            raise ValueError(f"RunResult.status must be one of {STATUSES}, got {self.status!r}")

    @property
    def ok(self) -> bool:
        """True for a run that completed (``ok`` or ``cached``)."""
        return self.status in ("ok", "cached")

    def exception(self, prefix: str = "") -> SimulationError | None:
        """The error of a failed run (:class:`~granxr.errors.SimulationTimeout` for a
        timeout), its message starting with ``prefix``; ``None`` for a completed run.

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
        """Raise the run's error if it failed; return the result otherwise.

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

        Uses :func:`granxr.open_system` on the run's outputs.
        """
        import granxr

        kwargs = system_inputs(self.outputs)
        if self.log_path.exists():
            kwargs["log"] = str(self.log_path)
        if self.deck.exists():
            kwargs["deck"] = str(self.deck)
        return granxr.open_system(**kwargs)


def system_inputs(outputs: dict[str, list[Path]]) -> dict[str, Any]:
    """``open_system`` keyword arguments for a run's output files.

    Examples
    --------
    >>> from pathlib import Path
    >>> system_inputs({"particles": [Path("post/p.dump")], "contacts": []})
    {'particles': ['post/p.dump']}
    """
    kwargs: dict[str, Any] = {}
    particles = outputs.get("particles", [])
    text = [str(p) for p in particles if p.suffix == ".dump"]
    if text or particles:
        kwargs["particles"] = text or [str(p) for p in particles]
    if outputs.get("mesh"):
        kwargs["meshes"] = {"walls": [str(p) for p in outputs["mesh"]]}
    if outputs.get("contacts"):
        kwargs["contacts"] = [str(p) for p in outputs["contacts"]]
    return kwargs


def _expand(workdir: Path, pattern: str) -> list[Path]:
    if "*" not in pattern:
        p = workdir / pattern
        return [p] if p.exists() else []
    # per-frame files: sort by the step number that replaced the *
    prefix, suffix = pattern.split("*", 1)
    found = []
    for name in glob.glob(glob.escape(str(workdir / prefix)) + "*" + glob.escape(suffix)):
        middle = name[len(str(workdir / prefix)) : len(name) - len(suffix)]
        if middle.isdigit():
            found.append((int(middle), Path(name)))
    return [p for _, p in sorted(found)]


def find_outputs(workdir: Path, scene: Scene | None) -> dict[str, list[Path]]:
    """The output files of a run in ``workdir``, by kind, in stage order.

    Examples
    --------
    >>> import tempfile
    >>> from granxr.simulation.scene import example_scene
    >>> find_outputs(tempfile.mkdtemp(), example_scene())  # nothing run yet
    {'particles': [], 'mesh': [], 'contacts': []}
    """
    from granxr.simulation.deck import output_files

    workdir = Path(workdir)
    if scene is not None:
        patterns = output_files(scene)
    else:  # a raw deck: whatever is in post/
        patterns = {"particles": [], "mesh": [], "contacts": []}
        for p in sorted((workdir / "post").glob("*")):
            kind = "contacts" if p.suffix == ".local" else "particles"
            patterns[kind].append(str(p.relative_to(workdir)))
    return {
        kind: [f for pat in pats for f in _expand(workdir, pat)] for kind, pats in patterns.items()
    }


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


def deck_digest(deck: str) -> str:
    """SHA-256 of a deck's text (a run is complete only for the same deck).

    Examples
    --------
    >>> deck_digest("run 10\\n")[:12]
    'b32fa318c64a'
    """
    return hashlib.sha256(deck.encode()).hexdigest()


def is_complete(workdir: str | os.PathLike, deck: str | None = None) -> bool:
    """True if ``workdir`` holds a successful run (of ``deck``, when given).

    Examples
    --------
    >>> import tempfile
    >>> is_complete(tempfile.mkdtemp())
    False
    """
    marker = Path(workdir) / MARKER
    try:
        info = json.loads(marker.read_text())
    except (OSError, ValueError):
        return False
    if not isinstance(info, dict) or info.get("status") != "ok":
        return False
    return deck is None or info.get("deck_sha256") == deck_digest(deck)


def run(
    scene_or_deck: Scene | str | os.PathLike,
    workdir: str | os.PathLike,
    *,
    nprocs: int = 1,
    timeout: float | None = None,
    progress: bool | None = None,
) -> RunResult:
    """Run LIGGGHTS on a scene (or deck) in ``workdir``.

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

    Raises
    ------
    SimulationError
        LIGGGHTS failed; carries ``returncode``, ``log_tail`` (its error text) and
        ``workdir`` (kept, with the log).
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
    return execute_run(
        scene_or_deck, workdir, nprocs=nprocs, timeout=timeout, progress=progress
    ).raise_for_status()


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
        ``status`` ``ok``, ``failed`` or ``timeout``; a successful run also leaves the
        ``.granxr-run.json`` marker.

    Raises
    ------
    SimulationError
        Only when LIGGGHTS cannot be started (not installed, missing deck file).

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
    workdir = Path(workdir).absolute()
    (workdir / "post").mkdir(parents=True, exist_ok=True)
    for stale in (MARKER, LOG, SCREEN):
        (workdir / stale).unlink(missing_ok=True)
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
        info = {"status": "ok", "returncode": returncode, "elapsed": elapsed,
                "nprocs": nprocs, "deck_sha256": deck_digest(deck)}  # fmt: skip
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
        log_tail=tail,
    )


def marker_elapsed(workdir: str | os.PathLike) -> float:
    """The wall time recorded in a completed run's marker (NaN if there is none).

    Examples
    --------
    >>> import tempfile
    >>> marker_elapsed(tempfile.mkdtemp())
    nan
    """
    try:
        return float(json.loads((Path(workdir) / MARKER).read_text()).get("elapsed", float("nan")))
    except (OSError, ValueError, TypeError, AttributeError):
        return float("nan")


