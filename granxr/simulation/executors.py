"""The three ways a sweep runs its pending runs, one function each.

* :func:`run_local`: local processes, ``workers`` at a time (a thread per running
  LIGGGHTS); one failure does not touch the others.
* :func:`run_dask`: one task per run on a ``dask.distributed`` client.
* :func:`run_partitioned`: LIGGGHTS' multi-partition mode, ``workers`` runs per
  ``mpirun -np P liggghts -partition Nx{nprocs}`` job, their decks merged by
  :func:`merge_decks` into one with ``world`` variables.

Each takes the same :class:`RunJob` list and yields ``(job, RunResult)`` as runs finish,
never raising for a LIGGGHTS failure (it is in the result's ``status``). Interrupted
(Ctrl-C: ``KeyboardInterrupt``, or the generator closed early), each kills every LIGGGHTS
process it started (whole process groups and sessions, so ``mpirun`` ranks too), starts
no queued run, and then lets the exception go on; finished runs keep their markers.

Examples
--------
>>> print(merge_decks(["fix a all x 0.5\\nrun 10\\n", "fix a all x 0.9\\nrun 10\\n"]))
variable gx_0 world 0.5 0.9
fix a all x ${gx_0}
run 10
<BLANKLINE>
"""

from __future__ import annotations

import concurrent.futures
import contextlib
import dataclasses
import os
import time
import warnings
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any

from granxr._atomic import write_atomic
from granxr.errors import SimulationError, SweepError
from granxr.simulation._process import cancel_scope, execute, process_scope, release_scope
from granxr.simulation.runner import (
    DECK,
    LOG,
    SCREEN,
    RunResult,
    execute_run,
    find_outputs,
    finish_run,
    liggghts_command,
    prepare_workdir,
)
from granxr.simulation.scene import Scene

__all__ = ["RunJob", "run_job", "run_local", "run_dask", "run_partitioned", "merge_decks"]


@dataclasses.dataclass(frozen=True)
class RunJob:
    """One pending run of a sweep: its name, scene and directory; ``resume``: the run died
    and goes on from its last restart file (:func:`granxr.simulation.restart.resume_run`)
    instead of starting from step 0.

    Examples
    --------
    >>> from granxr.simulation.scene import example_scene
    >>> RunJob("seed=1", example_scene(seed=1), Path("runs/seed=1")).name
    'seed=1'
    """

    name: str
    scene: Scene
    workdir: Path
    resume: bool = False


def run_job(job: RunJob, nprocs: int, timeout: float | None, scope: str | None = None) -> RunResult:
    """Run one job; a failure, even one before LIGGGHTS starts, is in the result.

    ``scope`` names the sweep the LIGGGHTS process belongs to (see
    :func:`granxr.simulation._process.cancel_scope`).

    Examples
    --------
    >>> import tempfile
    >>> from granxr.simulation.scene import example_scene
    >>> job = RunJob("a", example_scene(), Path(tempfile.mkdtemp()) / "a")
    >>> run_job(job, 1, None).status
    'ok'
    """
    start = time.monotonic()
    try:
        with process_scope(scope) if scope else contextlib.nullcontext():
            if job.resume:
                from granxr.simulation.restart import resume_run

                return resume_run(job.workdir, nprocs=nprocs, timeout=timeout, progress=False)
            return execute_run(job.scene, job.workdir, nprocs=nprocs, timeout=timeout,
                               progress=False)  # fmt: skip
    except SimulationError as exc:  # LIGGGHTS could not even start (or the sweep was stopped)
        return RunResult(
            workdir=Path(job.workdir), deck=Path(job.workdir) / DECK,
            returncode=exc.returncode if exc.returncode is not None else -1,
            elapsed=time.monotonic() - start, outputs={}, scene=job.scene, status="failed",
            error=str(exc).splitlines()[0], log_tail=exc.log_tail or "",
        )  # fmt: skip


def run_local(
    jobs: Sequence[RunJob], *, workers: int, nprocs: int, timeout: float | None
) -> Iterator[tuple[RunJob, RunResult]]:
    """Run ``jobs`` as local processes, ``workers`` at a time, yielding them as they finish.

    Examples
    --------
    >>> list(run_local([], workers=2, nprocs=1, timeout=None))
    []
    """
    if not jobs:
        return
    scope = _scope_name()
    pool = concurrent.futures.ThreadPoolExecutor(max_workers=workers)
    futures = {pool.submit(run_job, job, nprocs, timeout, scope): job for job in jobs}
    try:
        for fut in concurrent.futures.as_completed(futures):
            yield futures[fut], fut.result()
    except BaseException:  # Ctrl-C or the caller stopped: no queued run starts, none runs on
        for fut in futures:
            fut.cancel()
        cancel_scope(scope)
        raise
    finally:
        pool.shutdown(wait=True, cancel_futures=True)
        release_scope(scope)


def run_dask(
    jobs: Sequence[RunJob], client: Any, *, nprocs: int, timeout: float | None
) -> Iterator[tuple[RunJob, RunResult]]:
    """Run ``jobs`` as tasks of a ``dask.distributed`` ``client`` (one task per run).

    Examples
    --------
    >>> list(run_dask([], client=None, nprocs=1, timeout=None))
    []
    """
    if not jobs:
        return
    from distributed import as_completed

    scope = _scope_name()
    futures = {
        client.submit(run_job, job, nprocs, timeout, scope, pure=False,
                      key=f"granxr-run-{job.name}-{time.time_ns()}"): job
        for job in jobs
    }  # fmt: skip
    try:
        for fut in as_completed(list(futures)):
            yield futures[fut], fut.result()
    except BaseException:  # Ctrl-C or the caller stopped: cancel queued tasks, kill running
        _cancel_on_cluster(client, list(futures), scope)
        raise


def _scope_name() -> str:
    return f"granxr-sweep-{os.getpid()}-{time.time_ns()}"


def _cancel_on_cluster(client: Any, futures: list, scope: str) -> None:
    """Cancel queued tasks and kill the scope's LIGGGHTS processes on every worker."""
    try:
        client.cancel(futures)
        client.run(cancel_scope, scope)
    except Exception as exc:  # the cluster itself is gone or unreachable: say so
        warnings.warn(f"could not stop the sweep's runs on the dask cluster ({exc}); "
                      "LIGGGHTS processes may still be running on its workers",
                      RuntimeWarning, stacklevel=3)  # fmt: skip


def run_partitioned(
    jobs: Sequence[RunJob], root: Path, *, workers: int, nprocs: int, timeout: float | None
) -> Iterator[tuple[RunJob, RunResult]]:
    """Run ``jobs`` as LIGGGHTS multi-partition jobs of ``workers`` partitions each.

    Only for runs whose decks differ in numbers alone (:func:`merge_decks` raises
    :class:`~granxr.errors.SweepError` otherwise); a LIGGGHTS error in one partition
    aborts its whole job. ``timeout`` is per job. A job that goes on from a restart file
    (``resume``) has a deck of its own (:func:`~granxr.simulation.restart.restart_deck`),
    so it is not merged: it runs as :func:`run_local` runs it (``workers`` at a time,
    ``timeout`` per run), before the partition jobs.

    Examples
    --------
    >>> list(run_partitioned([], Path("runs"), workers=2, nprocs=1, timeout=None))
    []
    """
    yield from run_local([j for j in jobs if j.resume], workers=workers, nprocs=nprocs,
                         timeout=timeout)  # fmt: skip
    jobs = [j for j in jobs if not j.resume]
    for start in range(0, len(jobs), workers):
        batch = list(jobs[start : start + workers])
        yield from zip(batch, _partition_job(batch, Path(root), nprocs, timeout), strict=True)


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


def _partition_job(jobs: list[RunJob], root: Path, nprocs: int, timeout) -> list[RunResult]:
    """All ``jobs`` as one LIGGGHTS job: -partition Nx{nprocs}, log and screen per run dir.

    A run is ``ok`` when its own log shows every stage's loop up to its last step and its
    screen no error, whatever happened to the others (Open MPI stops the other partitions
    of an aborted job with SIGTERM, on which LIGGGHTS ends its loop early and writes a
    forced restart); a failed run's error is its own ``ERROR`` line, and a run stopped by
    another's error says which one.
    """
    n = len(jobs)
    decks = []
    for job in jobs:
        d, s, prefix = job.workdir, job.scene, f"{job.workdir.name}/"
        prepare_workdir(d, s.to_deck())  # its marker, log, screen and old outputs go
        # each partition logs into its own run directory (the first line, so the
        # log holds the whole deck like a serial run)
        decks.append(f"log {prefix}{LOG}\n" + s.to_deck(output_prefix=prefix))
        write_atomic(d / DECK, s.to_deck())
        s.save(d / "scene.toml")
    merged = merge_decks(decks)
    job_deck = f"in.granxr-partition-{jobs[0].workdir.name}"
    write_atomic(root / job_deck, merged)
    # partition k writes its screen to <job_deck>.screen.k; moved into its run dir after
    partitions = ("-partition", f"{n}x{nprocs}", "-log", "none", "-screen", f"{job_deck}.screen")
    cmd = liggghts_command(job_deck, n * nprocs, log=None, extra=partitions)
    if n * nprocs == 1:  # -partition needs mpirun even for one process
        cmd = liggghts_command(job_deck, 2, log=None, extra=partitions)
        cmd[cmd.index("-np") + 1] = "1"
    start, started = time.monotonic(), time.time()
    try:
        returncode, tail, error_lines = execute(
            cmd, root, timeout=timeout, total=0, progress=False, screen=f"{job_deck}.out"
        )
    finally:  # also when interrupted: nothing of the job is left loose in the sweep root
        _tidy_partition_files(jobs, root, job_deck, started)
    elapsed = time.monotonic() - start
    own = [_first_error(job.workdir / SCREEN) or _first_error(job.workdir / LOG) for job in jobs]
    culprit = next((k for k, e in enumerate(own) if e), None)
    results = []
    for job, error in zip(jobs, own, strict=True):
        d, s = job.workdir, job.scene
        common = {"workdir": d, "deck": d / DECK, "elapsed": elapsed,
                  "outputs": find_outputs(d, s), "scene": s}  # fmt: skip
        if not error and _finished(d / LOG, s):  # it finished, whatever happened to the others
            # ok, lost_particles or short_insertion, from its log; recorded
            results.append(finish_run(d, s, s.to_deck(), nprocs=nprocs, status="ok",
                                      returncode=0, elapsed=elapsed,
                                      record={"partition": True}))  # fmt: skip
            continue
        status = "failed"
        if error:
            what = f"LIGGGHTS failed in {d}: {error}"
        elif returncode is None:
            status, what = "timeout", (f"the partition job ran longer than {timeout} s and was "
                                       "killed before this run finished")  # fmt: skip
        elif culprit is not None:
            what = (f"the partition job was aborted by run {jobs[culprit].name!r}: "
                    f"{own[culprit]}")  # fmt: skip
        else:
            what = "partition job: " + (error_lines[0] if error_lines else
                                         f"exit status {returncode}")  # fmt: skip
        code = -9 if returncode is None else (returncode or 1)
        results.append(RunResult(returncode=code, status=status, error=what,
                                 log_tail=_tail(d / SCREEN) or _tail(d / LOG) or tail,
                                 **common))  # fmt: skip
    return results


def _tidy_partition_files(jobs: list[RunJob], root: Path, job_deck: str, started: float) -> None:
    """Partition k's screen file becomes run k's ``liggghts.out`` (the job's own screen file
    joins ``<job_deck>.out``); the forced restart files LIGGGHTS writes into the root when
    Open MPI aborts the job (SIGTERM) are removed."""
    for k, job in enumerate(jobs):
        screen = root / f"{job_deck}.screen.{k}"
        if screen.exists():
            os.replace(screen, job.workdir / SCREEN)
    universe = root / f"{job_deck}.screen"  # the job's own screen: kept in <job_deck>.out
    with contextlib.suppress(OSError):
        text = universe.read_bytes()
        if text:
            with open(root / f"{job_deck}.out", "ab") as out:
                out.write(text)
        universe.unlink()
    for path in root.glob("restart_forced_*"):
        with contextlib.suppress(OSError):
            if path.stat().st_mtime >= started - 1:
                path.unlink()


def _first_error(path: Path) -> str:
    try:
        with open(path, errors="replace") as f:
            return next((line.strip() for line in f if line.lstrip().startswith("ERROR")), "")
    except OSError:
        return ""


def _finished(log: Path, scene: Scene) -> bool:
    """Every stage's loop is in ``log`` and its last thermo step is the scene's last step
    (a loop ended early by SIGTERM still prints ``Loop time of``, with the planned steps)."""
    from granxr.errors import LogFormatError
    from granxr.io.log import read_log

    if _loop_count(log) != len(scene.stages):
        return False
    try:
        steps = read_log(log)["step"].values
    except (OSError, LogFormatError):
        return False
    return len(steps) > 0 and int(steps[-1]) == scene.total_steps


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
