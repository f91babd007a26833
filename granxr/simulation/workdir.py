"""A run directory: the names of its files (:data:`DECK`, :data:`LOG`, :data:`MARKER`,
...), the outputs a deck writes there (:func:`deck_outputs`, :func:`find_outputs`,
:func:`system_inputs`), making it ready for a run (:func:`prepare_workdir`) and the
record a completed run leaves (:func:`run_record`, :func:`is_complete`). Re-exported by
:mod:`granxr.simulation.runner`.

Examples
--------
>>> import tempfile
>>> from granxr.simulation.workdir import is_complete
>>> is_complete(tempfile.mkdtemp())
False
"""

from __future__ import annotations

import glob
import hashlib
import json
import os
import re
import shutil
from pathlib import Path
from typing import Any

from granxr.errors import SimulationError
from granxr.simulation.scene import Scene

__all__ = [
    "prepare_workdir",
    "run_record",
    "deck_outputs",
    "solver_identity",
    "STATUSES",
    "COMPLETE",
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


DECK = "in.granxr"
LOG = "log.liggghts"
SCREEN = "liggghts.out"
MARKER = ".granxr-run.json"
#: the record of a run's continuations (:mod:`granxr.simulation.restart`)
PARTS = ".granxr-parts.json"
STATUSES = ("ok", "cached", "lost_particles", "short_insertion", "failed", "timeout")
#: statuses of a run whose deck LIGGGHTS ran to the end
COMPLETE = ("ok", "cached", "lost_particles", "short_insertion")


# dump ID group style N file ...
_DUMP_CMD = re.compile(r"^\s*dump\s+\S+\s+\S+\s+(\S+)\s+\S+\s+(\S+)", re.MULTILINE)
# restart N file / write_restart file
_RESTART_CMD = re.compile(r"^\s*(?:restart\s+\d+|write_restart)\s+(\S+)", re.MULTILINE)
# a local dump of compute multisphere columns (granxr's ids ms_<property>): per-body data
_BODIES_DUMP = re.compile(r"^\s*dump\s+\S+\s+\S+\s+local\s+\S+\s+(\S+)\s+c_ms_", re.MULTILINE)
_VARIABLE = re.compile(r"\$(\{[^}]*\}|\([^)]*\)|[A-Za-z0-9_])")


def system_inputs(outputs: dict[str, list[Path]]) -> dict[str, Any]:
    """``open_system`` keyword arguments for a run's output files.

    Examples
    --------
    >>> from pathlib import Path
    >>> system_inputs({"particles": [Path("post/p.dump"), Path("post/p_100.vtk")], "contacts": []})
    {'particles': ['post/p.dump', 'post/p_100.vtk']}
    """
    kwargs: dict[str, Any] = {}
    if outputs.get("particles"):  # every stage's, text dumps and VTK series alike
        kwargs["particles"] = [str(p) for p in outputs["particles"]]
    if outputs.get("mesh"):
        kwargs["meshes"] = {"walls": [str(p) for p in outputs["mesh"]]}
    if outputs.get("contacts"):
        kwargs["contacts"] = [str(p) for p in outputs["contacts"]]
    if outputs.get("bodies"):
        kwargs["bodies"] = [str(p) for p in outputs["bodies"]]
    return kwargs


def _expand(workdir: Path, pattern: str) -> list[Path]:
    if "%" in pattern or "$" in pattern:  # per-processor files or a variable: by name
        return [Path(p) for p in sorted(glob.glob(_glob(workdir, pattern)))]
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


def _glob(workdir: Path, pattern: str) -> str:
    """A glob for the files a LIGGGHTS dump file name may become (``*``: the step,
    ``%``: the processor, a ``$`` variable: anything)."""
    parts = re.split(r"(\*|%|" + _VARIABLE.pattern + ")", os.path.join(workdir, pattern))
    # re.split keeps the separator (and the variable's inner group): odd items are wild
    pieces, k = [], 0
    while k < len(parts):
        pieces.append(glob.escape(parts[k]))
        if k + 1 < len(parts):
            pieces.append("*")
        k += 3
    return "".join(pieces)


def deck_outputs(deck: str) -> dict[str, list[str]]:
    """The file names a deck's ``dump`` commands write, by kind (as written, ``*`` for
    the step): ``local`` dumps are ``contacts`` (``bodies`` when their columns are
    granxr's ``c_ms_*`` compute multisphere ones), ``mesh/*`` dumps ``mesh``, the rest
    ``particles``.

    Examples
    --------
    >>> from granxr.simulation.scene import example_scene
    >>> deck_outputs(example_scene().to_deck())
    {'particles': ['post/particles_fill.dump'], 'mesh': [], 'contacts': [], 'bodies': []}
    """
    found: dict[str, list[str]] = {"particles": [], "mesh": [], "contacts": [], "bodies": []}
    bodies = set(_BODIES_DUMP.findall(deck))
    for style, name in _DUMP_CMD.findall(deck):
        kind = "contacts" if style == "local" else "mesh" if style.startswith("mesh/") else (
            "particles")  # fmt: skip
        kind = "bodies" if style == "local" and name in bodies else kind
        name = name.strip("\"'")
        if name not in found[kind]:
            found[kind].append(name)
    return found


def find_outputs(workdir: Path, scene: Scene | None) -> dict[str, list[Path]]:
    """The output files of a run in ``workdir``, by kind, in stage order.

    Without a scene, the files the ``dump`` commands of the run's deck
    (``workdir/in.granxr``) write; without either, whatever is in ``post/``.

    Examples
    --------
    >>> import tempfile
    >>> from granxr.simulation.scene import example_scene
    >>> find_outputs(tempfile.mkdtemp(), example_scene())  # nothing run yet
    {'particles': [], 'mesh': [], 'contacts': [], 'bodies': []}
    """
    from granxr.simulation.deck import output_files

    workdir = Path(workdir)
    if scene is not None:
        patterns = output_files(scene)
    elif (workdir / DECK).is_file():
        patterns = deck_outputs((workdir / DECK).read_text())
    else:  # a folder of outputs: whatever is in post/
        patterns = {"particles": [], "mesh": [], "contacts": [], "bodies": []}
        for p in sorted((workdir / "post").glob("*")):
            kind = "contacts" if p.suffix == ".local" else "particles"
            kind = "bodies" if kind == "contacts" and p.name.startswith("bodies_") else kind
            patterns[kind].append(str(p.relative_to(workdir)))
    return {
        kind: [f for pat in pats for f in _expand(workdir, pat)] for kind, pats in patterns.items()
    }


def prepare_workdir(workdir: str | os.PathLike, deck: str) -> Path:
    """Make ``workdir`` ready for a new run of ``deck``: create it (and ``post/``), and
    remove what an earlier run left that this one would write or be judged by: the
    marker, the log, the screen output, every file matching the deck's ``dump``
    file names (:func:`deck_outputs`) and restart file names, and the record of
    continuations (``.granxr-parts.json``; the ``part-<k>`` folders stay, unreferenced).

    Raises
    ------
    SimulationError
        If the deck dumps outside ``workdir`` (the run could not own those files).

    Examples
    --------
    >>> import pathlib, tempfile
    >>> from granxr.simulation.scene import example_scene
    >>> d = pathlib.Path(tempfile.mkdtemp())
    >>> (d / "post").mkdir()
    >>> _ = (d / "post" / "particles_fill.dump").write_text("old run")
    >>> _ = (d / "post" / "notes.txt").write_text("kept")
    >>> sorted(p.name for p in prepare_workdir(d, example_scene().to_deck()).glob("post/*"))
    ['notes.txt']
    """
    workdir = Path(workdir).absolute()
    (workdir / "post").mkdir(parents=True, exist_ok=True)
    root = os.path.realpath(workdir)
    stale = [workdir / name for name in (MARKER, LOG, SCREEN, PARTS)]
    restarts = [p.strip("\"'") for p in _RESTART_CMD.findall(deck)]
    for pattern in (*(p for pats in deck_outputs(deck).values() for p in pats), *restarts):
        target = os.path.realpath(os.path.join(workdir, _VARIABLE.sub("x", pattern)))
        if os.path.commonpath([target, root]) != root:
            raise SimulationError(
                f"the deck for {workdir} dumps to {pattern!r}, outside "
                "the run directory; a run owns its outputs: dump under it"
            )
        stale += [Path(p) for p in glob.glob(_glob(workdir, pattern))]
    for path in stale:
        if not path.is_dir():
            path.unlink(missing_ok=True)
    return workdir


def deck_digest(deck: str) -> str:
    """SHA-256 of a deck's text (a run is complete only for the same deck).

    Examples
    --------
    >>> deck_digest("run 10\\n")[:12]
    'b32fa318c64a'
    """
    return hashlib.sha256(deck.encode()).hexdigest()


def solver_identity(nprocs: int) -> dict[str, str | None]:
    """The executables a run with ``nprocs`` processes uses (real paths; ``None`` where
    one is not used or not installed), as the run record keeps them.

    Examples
    --------
    >>> solver_identity(1)["mpirun"] is None
    True
    """

    def real(name: str) -> str | None:
        path = shutil.which(name)
        return os.path.realpath(path) if path else None

    return {"liggghts": real("liggghts"), "mpirun": real("mpirun") if nprocs > 1 else None}


def run_record(workdir: str | os.PathLike) -> dict[str, Any] | None:
    """The record (``.granxr-run.json``) a completed run left in ``workdir``, or ``None``
    (none completed there: never run, failed, timed out, killed, still running; or a
    damaged record).

    Examples
    --------
    >>> import tempfile
    >>> run_record(tempfile.mkdtemp()) is None
    True
    """
    try:
        info = json.loads((Path(workdir) / MARKER).read_text())
    except (OSError, ValueError):
        return None
    if not isinstance(info, dict) or info.get("status") not in STATUSES:
        return None
    return info


def is_complete(
    workdir: str | os.PathLike, deck: str | None = None, *, nprocs: int | None = None
) -> bool:
    """True if ``workdir`` holds an ``ok`` run (of ``deck`` and with ``nprocs`` processes
    and the same LIGGGHTS and ``mpirun`` executables, when given).

    A run that lost particles, inserted fewer than asked, failed or timed out is never
    complete: a resume runs it again.

    Examples
    --------
    >>> import json, tempfile, pathlib
    >>> d = pathlib.Path(tempfile.mkdtemp())
    >>> is_complete(d)
    False
    >>> record = {"status": "ok", "deck_sha256": deck_digest("run 1\\n"), "nprocs": 1}
    >>> _ = (d / MARKER).write_text(json.dumps(record))
    >>> is_complete(d, "run 1\\n"), is_complete(d, "run 1\\n", nprocs=2)
    (True, False)
    """
    info = run_record(workdir)
    if info is None or info.get("status") != "ok":
        return False
    if deck is not None and info.get("deck_sha256") != deck_digest(deck):
        return False
    if nprocs is not None:
        if info.get("nprocs") != nprocs:
            return False
        for name, path in solver_identity(nprocs).items():
            if info.get(name, path) != path:  # recorded, and another executable now
                return False
    return True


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
