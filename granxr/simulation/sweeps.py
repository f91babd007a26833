"""Parameter sweeps: one scene, many parameter sets, one result.

Each run gets its own directory under ``root``, named from its parameters
(``restitution=0.7``). Runs execute as local processes (``workers`` at a time), on a
``dask.distributed`` client, or as one LIGGGHTS job in its multi-partition mode
(``mpirun -np P liggghts -partition Px1`` with ``variable ... world ...``): the three
executors of :mod:`granxr.simulation.executors`, which all report each run as a
:class:`~granxr.simulation.runner.RunResult`. A failed run keeps its log and does not
stop the others; ``resume=True`` skips runs that already completed ``ok`` with the
same deck, ``nprocs`` and executables, so killing a sweep loses no finished run (a run
that lost particles or inserted fewer than asked is run again, and reported again), and
a killed run of a scene with restart files goes on from its last one
(:func:`~granxr.simulation.restart.resume_run`) instead of from step 0.

Examples
--------
>>> from granxr.simulation.scene import example_scene
>>> from granxr.simulation.sweeps import expand_parameters, run_name
>>> combos = expand_parameters(example_scene(), {"species[0].material.restitution": [0.5, 0.9]})
>>> [run_name(c) for c in combos]
['restitution=0.5', 'restitution=0.9']
"""

from __future__ import annotations

import contextlib
import dataclasses
import itertools
import json
import os
import re
import warnings
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from granxr.errors import SweepError
from granxr.options import progress_enabled
from granxr.simulation.executors import RunJob, merge_decks, run_dask, run_local, run_partitioned
from granxr.simulation.restart import resume_state
from granxr.simulation.runner import (
    COMPLETE,
    LOG,
    PARTS,
    RunResult,
    cached_result,
    is_complete,
)
from granxr.simulation.scene import Scene

__all__ = ["sweep", "expand_parameters", "run_name", "safe_run_dir", "merge_decks"]

_NAME_CHAR = re.compile(r"[^A-Za-z0-9_.=+-]")


def _short(path: str) -> str:
    return re.sub(r"\[\d+\]", "", path).split(".")[-1]


def coordinate_names(paths: Sequence[str]) -> dict[str, str]:
    """Short coordinate names for parameter paths (the last field, unless ambiguous).

    Examples
    --------
    >>> coordinate_names(["species[0].material.friction", "dt"])
    {'species[0].material.friction': 'friction', 'dt': 'dt'}
    """
    short = [_short(p) for p in paths]
    names = {}
    for p, s in zip(paths, short, strict=False):
        if short.count(s) > 1:
            s = re.sub(r"[^A-Za-z0-9_]+", "_", p).strip("_")
        names[p] = s
    return names


def expand_parameters(
    scene: Scene, params: Mapping[str, Sequence[Any]], mode: str = "grid"
) -> list[dict[str, Any]]:
    """Parameter sets of a sweep: the Cartesian product (``grid``) or element-wise (``zip``).

    Every path is checked against ``scene`` (``SceneError`` for a wrong one). Values may
    be a list, a tuple or a 1-D numpy array; numpy scalars become plain Python numbers.

    Examples
    --------
    >>> import numpy as np
    >>> from granxr.simulation.scene import example_scene
    >>> len(expand_parameters(example_scene(), {"seed": [1, 2], "dt": [1e-6, 2e-6, 3e-6]}))
    6
    >>> expand_parameters(example_scene(), {"stages[0].steps": np.array([1000, 2000])})
    [{'stages[0].steps': 1000}, {'stages[0].steps': 2000}]
    """
    if not params:
        raise SweepError("a sweep needs at least one parameter")
    params = {path: _plain_values(path, values) for path, values in params.items()}
    for path in params:
        scene.get_path(path)
    keys = list(params)
    if mode == "grid":
        combos = itertools.product(*(params[k] for k in keys))
    elif mode == "zip":
        lengths = {len(params[k]) for k in keys}
        if len(lengths) != 1:
            raise SweepError(f"mode='zip' needs lists of equal length, got {sorted(lengths)}")
        combos = zip(*(params[k] for k in keys), strict=False)
    else:
        raise SweepError(f"mode must be 'grid' or 'zip', got {mode!r}")
    return [dict(zip(keys, c, strict=False)) for c in combos]


def _plain_values(path: str, values: Any) -> list[Any]:
    """The values of one parameter as a list of plain Python values (a 1-D numpy array
    such as ``np.linspace(...)`` and numpy scalars such as ``np.float64`` included)."""
    import numpy as np

    if isinstance(values, np.ndarray):
        if values.ndim != 1:
            raise SweepError(f"parameter {path!r} needs a 1-D array of values, "
                             f"got shape {values.shape}")  # fmt: skip
        values = values.tolist()
    if isinstance(values, (str, bytes)) or not isinstance(values, Sequence) or not values:
        raise SweepError(f"parameter {path!r} needs a non-empty list of values")
    return [v.item() if isinstance(v, np.generic) else v for v in values]


def run_name(combo: Mapping[str, Any]) -> str:
    """A directory name made from a parameter set; only ``[A-Za-z0-9_.=+-]`` survive.

    Examples
    --------
    >>> run_name({"species[0].material.friction": 0.3, "dt": 1e-05})
    'friction=0.3_dt=1e-05'
    >>> run_name({"name": "../../etc"})
    'name=.._.._etc'
    >>> import numpy as np
    >>> run_name({"species[0].material.restitution": np.float64(0.3)})
    'restitution=0.3'
    """
    import numpy as np

    names = coordinate_names(list(combo))
    parts = []
    for path, value in combo.items():
        if isinstance(value, np.generic):
            value = value.item()
        text = repr(value) if isinstance(value, float) else str(value)
        parts.append(_NAME_CHAR.sub("_", f"{names[path]}={text}"))
    return "_".join(parts)


def safe_run_dir(root: str | os.PathLike, name: str) -> Path:
    """The directory of run ``name`` under ``root``, refusing anything that could escape.

    Raises
    ------
    SweepError
        For an empty, absolute or dotted name, a separator, or a path that resolves
        outside ``root`` or through a symbolic link.

    Examples
    --------
    >>> import tempfile
    >>> safe_run_dir(tempfile.mkdtemp(), "a=1").name
    'a=1'
    >>> safe_run_dir(tempfile.mkdtemp(), "../x")
    Traceback (most recent call last):
    ...
    granxr.errors.SweepError: run name '../x' would escape the sweep root
    """
    if (
        not name
        or name in (".", "..")
        or name.startswith(".")
        or os.path.isabs(name)
        or "/" in name
        or "\\" in name
        or "\x00" in name
    ):
        raise SweepError(f"run name {name!r} would escape the sweep root")
    root = Path(root).absolute()
    root.mkdir(parents=True, exist_ok=True)
    real_root = root.resolve()
    path = real_root / name
    if path.is_symlink():
        raise SweepError(f"run directory {str(path)!r} is a symbolic link; refusing to use it")
    if path.resolve().parent != real_root:
        raise SweepError(f"run name {name!r} would escape the sweep root")
    return path


def sweep(
    scene: Scene,
    params: Mapping[str, Sequence[Any]],
    *,
    mode: str = "grid",
    workers: int = 2,
    nprocs_per_run: int = 1,
    client: Any = None,
    resume: bool = True,
    root: str | os.PathLike = "runs/",
    partition: bool = False,
    backend: str | None = None,
    timeout: float | None = None,
    errors: str = "report",
    analyze: Any = None,
    progress: bool | None = None,
):
    """Run ``scene`` once per parameter set and gather the results.

    Parameters
    ----------
    scene : Scene
        The base scene.
    params : mapping
        Parameter path → list of values, e.g.
        ``{"species[0].material.restitution": [0.5, 0.7, 0.9]}`` (see
        :meth:`Scene.replace_path`).
    mode : {"grid", "zip"}
        All combinations, or the i-th value of every list together.
    workers : int
        Runs at a time (local processes).
    nprocs_per_run : int
        MPI processes per run.
    client : dask.distributed.Client, optional
        Run on this cluster instead of local processes (one task per run).
    resume : bool
        Skip runs already ``ok`` with the same deck, ``nprocs_per_run`` and LIGGGHTS /
        ``mpirun`` executables. A run of the same deck that died (killed, timed out,
        failed) after writing a usable restart file (``Scene.restart_every`` or
        ``restart_at_stage_ends``; see :func:`~granxr.simulation.restart.resume_state`)
        goes on from it in ``<run>/part-<k>`` (with ``partition``, as a local process
        outside the partition jobs; with ``slurm``, in its array task); rerun the others
        (lost particles, short insertion, no restart file, or never run).
    root : path
        The sweep directory; each run is ``root/<name from parameters>``.
    partition : bool
        Run the pending runs as LIGGGHTS jobs of ``workers`` partitions each
        (``mpirun -np workers*nprocs_per_run liggghts -partition {workers}x{nprocs_per_run}``).
        Only for runs whose decks differ in numbers alone; a LIGGGHTS error in one
        partition aborts the whole job (use local processes for fault isolation).
    backend : {None, "local", "dask", "partition", "slurm"}
        How the runs execute. ``None``: ``"partition"`` with ``partition=True``, ``"dask"``
        with a ``client``, local processes otherwise. ``"slurm"``: one SLURM job array with a
        task per run (``sbatch``; at most ``workers`` tasks at a time, each with
        ``nprocs_per_run`` tasks for ``mpirun``), see :mod:`granxr.simulation.slurm`. A
        ``backend`` that contradicts ``partition`` or ``client`` is a ``SweepError``.
    timeout : float, optional
        Seconds per run (for ``partition``: for the whole job; a resumed run's own) before
        SIGKILL.
    analyze : callable, optional
        ``analyze(result) -> {name: number}`` called (in this process) for every successful
        run with its :class:`~granxr.simulation.runner.RunResult` (a resumed run's whole:
        ``result.open()`` has every frame from step 0, see ``resumed_from``); the numbers
        join the ``final`` group, e.g. ``{"packing_fraction": ...}`` so that
        ``tree["final"].packing_fraction.sel(restitution=0.7)`` works. An exception in
        ``analyze`` does not lose the sweep: it is recorded in that run's
        ``analysis_error`` (with a warning; the run keeps its status, its numbers are NaN)
        and, with ``errors="raise"``, joins the ``ExceptionGroup``.
    errors : {"report", "raise"}
        Report failures in the result's ``status`` (default), or, after every run has
        finished, raise an ``ExceptionGroup`` of :class:`~granxr.errors.SimulationError`
        (its ``result`` attribute holds the result).
    progress : bool, optional
        A progress bar over runs.

    Returns
    -------
    xarray.DataTree
        The root Dataset has a ``run`` dimension, the parameters as coordinates (indexed,
        so ``.sel(restitution=0.7)`` works) and ``name``, ``status`` (``ok``, ``cached``,
        ``lost_particles``, ``short_insertion``, ``failed``, ``timeout``; see
        :class:`~granxr.simulation.runner.RunResult`), ``returncode``, ``error``, ``elapsed``,
        ``workdir``, ``resumed_from`` (the step of the restart file a resumed run went on
        from, -1 for a run from step 0, whichever ``backend`` ran it; such a run's
        result, also the one ``analyze`` gets, is the whole run: its ``open()`` and
        ``log`` are :func:`~granxr.simulation.restart.open_run`'s and
        :func:`~granxr.simulation.restart.run_thermo`'s, its counts and status the whole
        run's, :func:`~granxr.simulation.restart.run_counts`) (and,
        with ``analyze``, ``analysis_error``: ``"ExceptionType: message"`` or ``""``). The
        ``final`` group holds each run's last thermo row (from ``log.liggghts``, of the
        last part for a resumed run) and
        what ``analyze`` returned, on the same indexed ``run`` dimension. The tree is also
        saved as ``root/granxr-sweep.nc`` (replacing the previous sweep's), which
        :func:`~granxr.simulation.results.open_sweep` reads with the runs' data.

    Examples
    --------
    >>> import tempfile
    >>> from granxr.simulation.scene import example_scene
    >>> tree = sweep(example_scene(), {"species[0].material.restitution": [0.5, 0.9]},
    ...              root=tempfile.mkdtemp(), progress=False)
    >>> [str(s) for s in tree.ds.status.values]
    ['ok', 'ok']
    """
    if errors not in ("report", "raise"):
        raise SweepError(f"errors must be 'report' or 'raise', got {errors!r}")
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise SweepError(f"workers must be a positive integer, got {workers!r}")
    combos = expand_parameters(scene, params, mode)
    root = Path(root).absolute()
    names = [run_name(c) for c in combos]
    if len(set(names)) != len(names):
        raise SweepError("two parameter sets give the same run name; make the values distinct")
    dirs = [safe_run_dir(root, n) for n in names]
    scenes = [_apply(scene, c) for c in combos]
    decks = [s.to_deck() for s in scenes]

    backend = _backend(backend, client, partition)
    outcome: list[RunResult | None] = [None] * len(combos)
    resumed: dict[int, int] = {}  # run -> step of the restart file it resumed from
    todo = []
    for i, (d, deck) in enumerate(zip(dirs, decks, strict=False)):
        if resume and is_complete(d, deck, nprocs=nprocs_per_run):
            outcome[i] = cached_result(d, scenes[i])
            continue
        # a run that died goes on from its last restart file (with every executor)
        state = resume_state(d, deck, nprocs=nprocs_per_run) if resume else None
        if state is not None:
            resumed[i] = state[1]
        if state is not None and state[0] == "cached":
            outcome[i] = dataclasses.replace(cached_result(_last_part(d), None), scene=scenes[i])
        else:
            todo.append(RunJob(names[i], scenes[i], dirs[i], resume=i in resumed))
    position = {n: i for i, n in enumerate(names)}

    if backend == "slurm":
        from granxr.simulation.slurm import run_slurm

        finished = run_slurm(todo, root, workers=workers, nprocs=nprocs_per_run, timeout=timeout)
    elif backend == "partition":
        finished = run_partitioned(todo, root, workers=workers, nprocs=nprocs_per_run,
                                   timeout=timeout)  # fmt: skip
    elif backend == "dask":
        finished = run_dask(todo, client, nprocs=nprocs_per_run, timeout=timeout)
    else:
        finished = run_local(todo, workers=workers, nprocs=nprocs_per_run, timeout=timeout)

    from granxr.options import progress_bar as tqdm

    # closing: on Ctrl-C (KeyboardInterrupt) here or in the executor, it kills every
    # running LIGGGHTS and starts no queued run before the exception goes on
    bar = tqdm(total=len(combos), initial=len(combos) - len(todo), unit="run", desc="sweep",
               disable=not progress_enabled(progress))  # fmt: skip
    with bar, contextlib.closing(finished):
        for job, result in finished:
            outcome[position[job.name]] = result
            bar.update(1)

    for i in resumed:  # a resumed run's result is its last part's: seen whole from here on
        outcome[i] = _whole_run(dirs[i], outcome[i])
    extra = analysis_errors = None
    analysis_failures: list[tuple[str, Exception]] = []
    if analyze is not None:
        extra, analysis_failures = _analyze_all(analyze, names, outcome)
        failures = dict(analysis_failures)
        analysis_errors = [f"{type(failures[n]).__name__}: {failures[n]}" if n in failures
                           else "" for n in names]  # fmt: skip
    tree = _result_tree(combos, names, dirs, outcome, extra, analysis_errors, resumed)
    from granxr.simulation.results import save_sweep

    save_sweep(tree, root)  # root/granxr-sweep.nc, for open_sweep(root)
    failed = [(n, o) for n, o in zip(names, outcome, strict=True) if not o.ok]
    if (failed or analysis_failures) and errors == "raise":
        excs = [o.exception(f"run {n!r}: ") for n, o in failed]
        excs += [exc for _, exc in analysis_failures]
        message = f"{len(failed)} of {len(combos)} sweep runs failed"
        if analysis_failures:
            message += f", analyze failed for {len(analysis_failures)}"
        group = ExceptionGroup(message, excs)
        group.result = tree
        raise group
    return tree


def _backend(backend: str | None, client: Any, partition: bool) -> str:
    """The executor a sweep uses: ``backend``, or the one ``partition``/``client`` choose."""
    implied = "partition" if partition else "dask" if client is not None else None
    if backend is None:
        return implied or "local"
    if backend not in ("local", "dask", "partition", "slurm"):
        raise SweepError(f"backend must be 'local', 'dask', 'partition' or 'slurm', "
                         f"got {backend!r}")  # fmt: skip
    if partition and backend != "partition":
        raise SweepError(f"partition=True contradicts backend={backend!r}")
    if (client is not None) != (backend == "dask"):
        what = "needs a client" if client is None else "was given a client it does not use"
        raise SweepError(f"backend={backend!r} {what}")
    return backend


def _apply(scene: Scene, combo: Mapping[str, Any]) -> Scene:
    for path, value in combo.items():
        scene = scene.replace_path(path, value)
    return scene


def _analyze_all(analyze, names, outcome):
    """``analyze`` on every completed run: its numbers per run, and ``(name, exception)``
    for every run where it raised (the exception gets a note naming the run; a warning
    says so; nothing is raised)."""
    extra, failures = [], []
    for name, result in zip(names, outcome, strict=True):
        values: dict[str, float] = {}
        if result.ok:
            try:
                values = _analyze(analyze, result)
            except Exception as exc:  # the user's code: any error, recorded for this run
                exc.add_note(f"analyze failed for sweep run {name!r} ({result.workdir})")
                failures.append((name, exc))
                warnings.warn(f"analyze failed for sweep run {name!r}: {type(exc).__name__}: "
                              f"{exc}", RuntimeWarning, stacklevel=3)  # fmt: skip
        extra.append(values)
    return extra, failures


def _analyze(analyze, result: RunResult) -> dict[str, float]:
    values = analyze(result)
    if not isinstance(values, Mapping):
        raise SweepError(f"analyze must return a mapping of numbers, got {type(values).__name__}")
    return {str(k): float(v) for k, v in values.items()}


@dataclasses.dataclass
class _WholeRun(RunResult):
    """A run the sweep resumed from a restart file, seen whole (what ``analyze`` and the
    caller get): ``workdir``, ``deck`` and ``outputs`` are the run's (its directory, its
    deck, the files of the run and of every part), :meth:`open` and :attr:`log` its whole
    trajectory and thermo rows (:func:`~granxr.simulation.restart.open_run`,
    :func:`~granxr.simulation.restart.run_thermo`); its counts (``atoms``, ``inserted``,
    ``requested``, ``lost``, ``warnings``) are the whole run's
    (:func:`~granxr.simulation.restart.run_counts`) and its status is judged on them; the
    return code, elapsed time and :attr:`log_path` are those of its last part (``part``),
    which ran to the end."""

    part: Path | None = None

    @property
    def log_path(self) -> Path:
        return (self.part or self.workdir) / LOG

    @property
    def log(self):
        from granxr.simulation.restart import run_thermo

        return run_thermo(self.workdir)

    def open(self):
        from granxr.simulation.restart import open_run

        return open_run(self.workdir)


def _whole_run(workdir: Path, result: RunResult) -> RunResult:
    """The resumed run in ``workdir`` whole, from its last part's ``result`` (unchanged when
    the resume did not get to run a part: the result is the run directory's own)."""
    from granxr.simulation.restart import _as_whole, _segment_dirs
    from granxr.simulation.runner import DECK, find_outputs

    if result.workdir.parent != workdir:
        return result
    result = _as_whole(workdir, result)  # a part cached, or run by any executor
    outputs: dict[str, list[Path]] = {}
    for d in _segment_dirs(workdir):
        for kind, paths in find_outputs(d, result.scene if d == workdir else None).items():
            outputs.setdefault(kind, []).extend(paths)
    fields = {f.name: getattr(result, f.name) for f in dataclasses.fields(RunResult)}
    return _WholeRun(**{**fields, "workdir": workdir, "deck": workdir / DECK,
                        "outputs": outputs}, part=result.workdir)  # fmt: skip


def _last_part(workdir: Path) -> Path:
    """The directory of a resumed run's last part (where its log and record are)."""
    parts = json.loads((workdir / PARTS).read_text())
    return workdir / parts[-1]["dir"]


def _result_tree(combos, names, dirs, outcome, extra=None, analysis_errors=None, resumed=None):
    import numpy as np
    import xarray as xr

    paths = list(combos[0])
    coord_names = coordinate_names(paths)
    coords = {}
    for p in paths:
        values = [c[p] for c in combos]
        try:
            arr = np.asarray(values)
        except ValueError:
            arr = np.asarray([str(v) for v in values])
        if arr.dtype.kind not in "biufU":
            arr = np.asarray([str(v) for v in values])
        coords[coord_names[p]] = xr.Variable("run", arr, {"parameter_path": p})
    ds = xr.Dataset(
        {
            "status": ("run", np.asarray([o.status for o in outcome])),
            "returncode": ("run", np.asarray([o.returncode for o in outcome], dtype=np.int64)),
            "error": ("run", np.asarray([o.error for o in outcome])),
            "elapsed": ("run", np.asarray([o.elapsed for o in outcome], dtype=float),
                        {"units": "s"}),
            "workdir": ("run", np.asarray([str(d) for d in dirs])),
            "resumed_from": ("run", np.asarray([(resumed or {}).get(i, -1)
                                                for i in range(len(dirs))], dtype=np.int64),
                             {"long_name": "step of the restart file the run resumed from "
                                           "(-1: it ran from step 0)"}),
        },
        coords={"name": ("run", np.asarray(names)), **coords},
        attrs={"parameters": json.dumps(paths)},
    )  # fmt: skip
    if analysis_errors is not None:
        ds["analysis_error"] = ("run", np.asarray(analysis_errors, dtype=str))
    index = [coord_names[p] for p in paths]
    try:
        if len(index) == 1:
            ds = ds.set_xindex(index[0])
        else:
            ds = ds.set_xindex(index, xr.indexes.PandasMultiIndex)
    except (ValueError, TypeError):  # e.g. repeated values in zip mode: stay unindexed
        pass
    tree = xr.DataTree(ds)
    # a resumed run's last thermo row is in its last part's log
    logs = [_last_part(d) if i in (resumed or {}) and o.complete else d
            for i, (d, o) in enumerate(zip(dirs, outcome, strict=True))]  # fmt: skip
    final = _final_thermo(logs, [o.status for o in outcome], extra)
    if final is not None:
        tree["final"] = xr.DataTree(final)
    return tree


def _final_thermo(dirs, statuses, extra):
    """Last thermo row of every completed run (trustworthy or not: see its status), on the
    ``run`` dimension (NaN elsewhere)."""
    import numpy as np
    import xarray as xr

    from granxr.errors import LogFormatError
    from granxr.io.log import read_log

    rows: list[dict[str, float]] = []
    for d, status in zip(dirs, statuses, strict=False):
        row: dict[str, float] = {}
        if status in COMPLETE:
            try:
                log = read_log(d / LOG)
                for name, var in log.data_vars.items():
                    if var.dims == ("step",) and var.dtype.kind in "iuf" and log.sizes["step"]:
                        row[name] = float(var.values[-1])
                row["step"] = float(log["step"].values[-1]) if log.sizes["step"] else np.nan
            except (OSError, LogFormatError):
                pass
        rows.append(row)
    for row, more in zip(rows, extra or [{}] * len(rows), strict=True):
        row.update(more)
    keys = sorted({k for r in rows for k in r})
    if not keys:
        return None
    data = {k: ("run", np.asarray([r.get(k, np.nan) for r in rows], dtype=float)) for k in keys}
    return xr.Dataset(data, attrs={"description": "last thermo row of each run"})
