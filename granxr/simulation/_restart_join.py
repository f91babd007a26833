"""A run and its parts as one: :func:`open_run` (DataTree), :func:`run_thermo` (thermo
rows) and :func:`run_counts` (the counts a :class:`RunResult` holds).

Re-exported by :mod:`granxr.simulation.restart`, its public home.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

from granxr.simulation._restart_records import (
    _full_scene,
    _parts,
    _read_cut_log,
    _scene,
    _segment_dirs,
)
from granxr.simulation.runner import DECK, LOG, find_outputs
from granxr.simulation.scene import Scene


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
    >>> from granxr.simulation import continue_run, run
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
