"""Parameter sweeps: one scene, many parameter sets, one result.

Each run gets its own directory under ``root``, named from its parameters
(``restitution=0.7``). Runs execute as local processes (``workers`` at a time), on a
``dask.distributed`` client, or as one LIGGGHTS job in its multi-partition mode
(``mpirun -np P liggghts -partition Px1`` with ``variable ... world ...``). A failed
run keeps its log and does not stop the others; ``resume=True`` skips runs that
already completed with the same deck, so killing a sweep loses no finished run.

Examples
--------
>>> from granxr.simulation.scene import example_scene
>>> from granxr.simulation.sweep import expand_parameters, run_name
>>> combos = expand_parameters(example_scene(), {"species[0].material.restitution": [0.5, 0.9]})
>>> [run_name(c) for c in combos]
['restitution=0.5', 'restitution=0.9']
"""

from __future__ import annotations

import concurrent.futures
import itertools
import json
import os
import re
import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from granxr.errors import SimulationError, SimulationTimeout, SweepError
from granxr.options import progress_enabled
from granxr.simulation.run import (
    DECK,
    LOG,
    MARKER,
    _execute,
    deck_digest,
    is_complete,
    liggghts_command,
    run,
)
from granxr.simulation.scene import Scene, write_atomic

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

    Every path is checked against ``scene`` (``SceneError`` for a wrong one).

    Examples
    --------
    >>> from granxr.simulation.scene import example_scene
    >>> len(expand_parameters(example_scene(), {"seed": [1, 2], "dt": [1e-6, 2e-6, 3e-6]}))
    6
    """
    if not params:
        raise SweepError("a sweep needs at least one parameter")
    for path, values in params.items():
        scene.get_path(path)
        if isinstance(values, (str, bytes)) or not isinstance(values, Sequence) or not values:
            raise SweepError(f"parameter {path!r} needs a non-empty list of values")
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


def run_name(combo: Mapping[str, Any]) -> str:
    """A directory name made from a parameter set; only ``[A-Za-z0-9_.=+-]`` survive.

    Examples
    --------
    >>> run_name({"species[0].material.friction": 0.3, "dt": 1e-05})
    'friction=0.3_dt=1e-05'
    >>> run_name({"name": "../../etc"})
    'name=.._.._etc'
    """
    names = coordinate_names(list(combo))
    parts = []
    for path, value in combo.items():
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


def _run_task(scene: Scene, workdir: str, nprocs: int, timeout: float | None) -> dict[str, Any]:
    """Run one sweep member; never raises for a LIGGGHTS failure (it is reported)."""
    start = time.monotonic()
    try:
        run(scene, workdir, nprocs=nprocs, timeout=timeout, progress=False)
    except SimulationTimeout as exc:
        return _failure("timeout", exc, start)
    except SimulationError as exc:
        return _failure("failed", exc, start)
    return {"status": "ok", "returncode": 0, "error": "", "log_tail": "",
            "elapsed": time.monotonic() - start}  # fmt: skip


def _failure(status: str, exc: SimulationError, start: float) -> dict[str, Any]:
    return {"status": status, "returncode": exc.returncode if exc.returncode is not None else -1,
            "error": str(exc).splitlines()[0], "log_tail": exc.log_tail,
            "elapsed": time.monotonic() - start}  # fmt: skip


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
        Skip runs already complete with the same deck; rerun the others.
    root : path
        The sweep directory; each run is ``root/<name from parameters>``.
    partition : bool
        Run the pending runs as LIGGGHTS jobs of ``workers`` partitions each
        (``mpirun -np workers*nprocs_per_run liggghts -partition {workers}x{nprocs_per_run}``).
        Only for runs whose decks differ in numbers alone; a LIGGGHTS error in one
        partition aborts the whole job (use local processes for fault isolation).
    timeout : float, optional
        Seconds per run (for ``partition``: for the whole job) before SIGKILL.
    analyze : callable, optional
        ``analyze(result) -> {name: number}`` called (in this process) for every successful
        run with its :class:`~granxr.simulation.run.RunResult`; the numbers join the
        ``final`` group, e.g. ``{"packing_fraction": ...}`` so that
        ``tree["final"].packing_fraction.sel(restitution=0.7)`` works.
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
        ``failed``, ``timeout``), ``returncode``, ``error``, ``elapsed``, ``workdir``. The
        ``final`` group holds each run's last thermo row (from ``log.liggghts``) and
        what ``analyze`` returned, on the same indexed ``run`` dimension.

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

    outcome: list[dict[str, Any] | None] = [None] * len(combos)
    todo = []
    for i, (d, deck) in enumerate(zip(dirs, decks, strict=False)):
        if resume and is_complete(d, deck):
            outcome[i] = {"status": "cached", "returncode": 0, "error": "", "log_tail": "",
                          "elapsed": _marker_elapsed(d)}  # fmt: skip
        else:
            todo.append(i)

    from tqdm.auto import tqdm

    with tqdm(total=len(combos), initial=len(combos) - len(todo), unit="run", desc="sweep",
              disable=not progress_enabled(progress)) as bar:  # fmt: skip
        if partition and todo:
            # `workers` partitions per LIGGGHTS job (-partition {workers}x{nprocs_per_run})
            for start in range(0, len(todo), workers):
                batch = todo[start : start + workers]
                results = _run_partitioned([scenes[i] for i in batch], [dirs[i] for i in batch],
                                           root, nprocs_per_run, timeout)  # fmt: skip
                for i, res in zip(batch, results, strict=True):
                    outcome[i] = res
                bar.update(len(batch))
        elif client is not None and todo:
            futures = {
                client.submit(_run_task, scenes[i], str(dirs[i]), nprocs_per_run, timeout,
                              pure=False, key=f"granxr-run-{names[i]}-{time.time_ns()}"): i
                for i in todo
            }  # fmt: skip
            from distributed import as_completed

            for fut in as_completed(list(futures)):
                outcome[futures[fut]] = fut.result()
                bar.update(1)
        elif todo:
            with concurrent.futures.ThreadPoolExecutor(max_workers=workers) as pool:
                futs = {
                    pool.submit(_run_task, scenes[i], str(dirs[i]), nprocs_per_run, timeout): i
                    for i in todo
                }
                for fut in concurrent.futures.as_completed(futs):
                    outcome[futs[fut]] = fut.result()
                    bar.update(1)

    extra = None
    if analyze is not None:
        extra = [_analyze(analyze, s, d) if o["status"] in ("ok", "cached") else {}
                 for s, d, o in zip(scenes, dirs, outcome, strict=True)]  # fmt: skip
    tree = _result_tree(combos, names, dirs, outcome, extra)
    failed = [
        (n, o) for n, o in zip(names, outcome, strict=True) if o["status"] in ("failed", "timeout")
    ]
    if failed and errors == "raise":
        excs = []
        for (n, o), d in zip(failed, [dirs[names.index(n)] for n, _ in failed], strict=False):
            cls = SimulationTimeout if o["status"] == "timeout" else SimulationError
            excs.append(cls(f"run {n!r}: {o['error']}", returncode=o["returncode"],
                            log_tail=o["log_tail"], workdir=str(d)))  # fmt: skip
        group = ExceptionGroup(f"{len(failed)} of {len(combos)} sweep runs failed", excs)
        group.result = tree
        raise group
    return tree


def _apply(scene: Scene, combo: Mapping[str, Any]) -> Scene:
    for path, value in combo.items():
        scene = scene.replace_path(path, value)
    return scene


def _marker_elapsed(d: Path) -> float:
    try:
        return float(json.loads((d / MARKER).read_text()).get("elapsed", float("nan")))
    except (OSError, ValueError, TypeError):
        return float("nan")


def _analyze(analyze, scene: Scene, workdir: Path) -> dict[str, float]:
    from granxr.simulation.run import DECK, RunResult, find_outputs

    result = RunResult(workdir=workdir, deck=workdir / DECK, returncode=0,
                       elapsed=_marker_elapsed(workdir), outputs=find_outputs(workdir, scene),
                       scene=scene)  # fmt: skip
    values = analyze(result)
    if not isinstance(values, Mapping):
        raise SweepError(f"analyze must return a mapping of numbers, got {type(values).__name__}")
    return {str(k): float(v) for k, v in values.items()}


def _result_tree(combos, names, dirs, outcome, extra=None):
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
            "status": ("run", np.asarray([o["status"] for o in outcome])),
            "returncode": ("run", np.asarray([o["returncode"] for o in outcome], dtype=np.int64)),
            "error": ("run", np.asarray([o["error"] for o in outcome])),
            "elapsed": ("run", np.asarray([o["elapsed"] for o in outcome], dtype=float),
                        {"units": "s"}),
            "workdir": ("run", np.asarray([str(d) for d in dirs])),
        },
        coords={"name": ("run", np.asarray(names)), **coords},
        attrs={"parameters": json.dumps(paths)},
    )  # fmt: skip
    index = [coord_names[p] for p in paths]
    try:
        if len(index) == 1:
            ds = ds.set_xindex(index[0])
        else:
            ds = ds.set_xindex(index, xr.indexes.PandasMultiIndex)
    except (ValueError, TypeError):  # e.g. repeated values in zip mode: stay unindexed
        pass
    tree = xr.DataTree(ds)
    final = _final_thermo(dirs, [o["status"] for o in outcome], extra)
    if final is not None:
        tree["final"] = xr.DataTree(final)
    return tree


def _final_thermo(dirs, statuses, extra):
    """Last thermo row of every successful run, on the ``run`` dimension (NaN elsewhere)."""
    import numpy as np
    import xarray as xr

    from granxr.errors import LogFormatError

    try:
        from granxr.io.log import read_log
    except ImportError:
        return None
    rows: list[dict[str, float]] = []
    for d, status in zip(dirs, statuses, strict=False):
        row: dict[str, float] = {}
        if status in ("ok", "cached"):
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


# --------------------------------------------------------------------------- partitions


def merge_decks(decks: Sequence[str]) -> str:
    """One deck for LIGGGHTS' multi-partition mode from decks that differ only in tokens.

    Every token that differs between the decks becomes a ``world``-style variable
    (one value per partition, in order), defined at the top and referenced as
    ``${gx_k}``.

    Raises
    ------
    SweepError
        If the decks differ in structure (line or token counts) or a differing token
        contains whitespace.

    Examples
    --------
    >>> print(merge_decks(["fix a all x 0.5\\nrun 10\\n", "fix a all x 0.9\\nrun 10\\n"]))
    variable gx_0 world 0.5 0.9
    fix a all x ${gx_0}
    run 10
    <BLANKLINE>
    """
    split = [d.split("\n") for d in decks]
    if len({len(s) for s in split}) != 1:
        raise SweepError("partition mode needs decks with the same structure; "
                         "these parameters change which commands the deck contains")  # fmt: skip
    variables: list[str] = []
    merged: list[str] = []
    for lines in zip(*split, strict=False):
        if len(set(lines)) == 1:
            merged.append(lines[0])
            continue
        tokens = [line.split(" ") for line in lines]
        if len({len(t) for t in tokens}) != 1:
            raise SweepError(f"partition mode: decks differ in structure at {lines[0]!r}")
        out = []
        for column in zip(*tokens, strict=False):
            if len(set(column)) == 1:
                out.append(column[0])
            else:
                name = f"gx_{len(variables)}"
                variables.append(f"variable {name} world {' '.join(column)}")
                out.append("${" + name + "}")
        merged.append(" ".join(out))
    return "\n".join(variables + merged)


def _run_partitioned(scenes, dirs, root: Path, nprocs_per_run: int, timeout):
    """All runs as one LIGGGHTS job: -partition Nx{nprocs_per_run}, one log per run dir."""
    n = len(scenes)
    prefixes = [f"{d.name}/" for d in dirs]
    decks = []
    for s, d, prefix in zip(scenes, dirs, prefixes, strict=False):
        (d / "post").mkdir(parents=True, exist_ok=True)
        for stale in (MARKER, LOG):
            (d / stale).unlink(missing_ok=True)
        # each partition logs into its own run directory (the first line, so the
        # log holds the whole deck like a serial run)
        deck = f"log {prefix}{LOG}\n" + s.to_deck(output_prefix=prefix)
        decks.append(deck)
        write_atomic(d / DECK, s.to_deck())
        s.save(d / "scene.toml")
    merged = merge_decks(decks)
    job = f"in.granxr-partition-{dirs[0].name}"
    write_atomic(root / job, merged)
    partitions = ("-partition", f"{n}x{nprocs_per_run}", "-log", "none")
    cmd = liggghts_command(job, n * nprocs_per_run, log=None, extra=partitions)
    if n * nprocs_per_run == 1:  # -partition needs mpirun even for one process
        cmd = liggghts_command(job, 2, log=None, extra=partitions)
        cmd[cmd.index("-np") + 1] = "1"
    start = time.monotonic()
    returncode, tail, error_lines = _execute(
        cmd, root, timeout=timeout, total=0, progress=False, screen=f"{job}.out"
    )
    elapsed = time.monotonic() - start
    results = []
    for s, d in zip(scenes, dirs, strict=False):
        loops = _loop_count(d / LOG)
        if returncode is not None and loops == len(s.stages):
            info = {"status": "ok", "returncode": 0, "elapsed": elapsed, "nprocs": nprocs_per_run,
                    "deck_sha256": deck_digest(s.to_deck()), "partition": True}  # fmt: skip
            write_atomic(d / MARKER, json.dumps(info, indent=1))
            results.append({"status": "ok", "returncode": 0, "error": "", "log_tail": "",
                            "elapsed": elapsed})  # fmt: skip
        else:
            status = "timeout" if returncode is None else "failed"
            what = error_lines[0] if error_lines else f"exit status {returncode}"
            code = -9 if returncode is None else returncode
            results.append({"status": status, "returncode": code,
                            "error": f"partition job: {what}", "log_tail": _tail(d / LOG) or tail,
                            "elapsed": elapsed})  # fmt: skip
    return results


def _loop_count(log: Path) -> int:
    try:
        with open(log, errors="replace") as f:
            return sum(1 for line in f if line.startswith("Loop time of"))
    except OSError:
        return 0


def _tail(path: Path, n: int = 25) -> str:
    try:
        return "\n".join(path.read_text(errors="replace").splitlines()[-n:])
    except OSError:
        return ""
