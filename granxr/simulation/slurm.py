"""Sweeps on a SLURM cluster: one job-array task per run (``sweep(..., backend="slurm")``).

:func:`run_slurm` is the fourth executor beside those of
:mod:`granxr.simulation.executors`: it takes the same :class:`~granxr.simulation.executors.RunJob`
list and yields ``(job, RunResult)`` as the scheduler finishes them.

How a sweep runs on SLURM:

* every pending run's directory is prepared (deck ``in.granxr``, ``scene.toml``) under the
  sweep root, as for the other executors;
* one batch script, ``<root>/.granxr-slurm/job.sbatch`` (:func:`sbatch_script`), is
  submitted with ``sbatch``: a job array with one task per run, ``--ntasks=nprocs_per_run``,
  at most ``workers`` tasks at a time (``--array=0-N%workers``), ``--time`` from
  ``timeout``. Task ``k`` runs ``python -m granxr.simulation.slurm <run dir> --nprocs n``
  with the submitting Python, which runs LIGGGHTS in the run directory exactly as a local
  run does (``liggghts -in in.granxr``, ``mpirun -np n liggghts ...`` when ``n > 1``),
  judges it from its log and leaves the same completion record (``.granxr-run.json``),
  so ``resume=True`` skips it whichever executor ran it;
* a run that died after a usable restart file (a job with ``resume``) is not prepared
  again (its log and restart files stay): its task runs with ``--resume`` and goes on
  from the restart file as a local run does (:func:`~granxr.simulation.restart.resume_run`,
  in ``<run dir>/part-<k>``, whose record and log judge it);
* the task's outcome is also written to ``<run dir>/.granxr-slurm-result.json``; the
  scheduler's output of task ``k`` goes to ``<root>/.granxr-slurm/<jobid>_<k>.out``;
* the submitting process polls the scheduler (``scontrol show job``; ``sacct`` once a
  finished job has left the controller's memory) until every task has ended. A run's
  status comes from its log and record (``ok``, ``lost_particles``, ...); a task the
  scheduler ended itself (``TIMEOUT``, ``CANCELLED``, ``NODE_FAIL``, ``OUT_OF_MEMORY``,
  ...) is ``timeout`` or ``failed`` with the scheduler's state in its error;
* interrupted (Ctrl-C, or the generator closed early), it cancels the whole array with
  ``scancel`` and waits until the scheduler reports no task of it running.

Cluster-specific ``sbatch`` options (partition, account, QOS, ...) come from SLURM's own
input variables in the environment (``SBATCH_PARTITION``, ``SBATCH_ACCOUNT``, ...). The
compute nodes need the same Python environment and the sweep root on a shared file system.

Examples
--------
>>> from pathlib import Path
>>> from granxr.simulation.executors import RunJob
>>> from granxr.simulation.scene import example_scene
>>> jobs = [RunJob(f"seed={s}", example_scene(seed=s), Path(f"/runs/seed={s}")) for s in (1, 2)]
>>> script = sbatch_script(jobs, Path("/runs"), nprocs=1, workers=2, timeout=None,
...                        python="/venv/bin/python")
>>> print(script.splitlines()[2])
#SBATCH --array=0-1%2
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import json
import math
import os
import shlex
import shutil
import subprocess
import sys
import time
from collections.abc import Iterator, Sequence
from pathlib import Path

from granxr._atomic import write_atomic
from granxr.errors import SimulationError, SweepError
from granxr.simulation.executors import RunJob, run_job
from granxr.simulation.runner import (
    COMPLETE,
    DECK,
    SCREEN,
    RunResult,
    cached_result,
    deck_digest,
    find_outputs,
    prepare_workdir,
)

__all__ = ["run_slurm", "sbatch_script", "job_states", "TaskState", "SLURM_DIR", "RESULT"]

#: folder under the sweep root with the batch script, the job record and task outputs
SLURM_DIR = ".granxr-slurm"
#: what an array task leaves in its run directory (status, return code, error, job id)
RESULT = ".granxr-slurm-result.json"
#: scheduler states of a task that has not ended yet
ACTIVE = ("PENDING", "CONFIGURING", "RUNNING", "COMPLETING", "SUSPENDED", "REQUEUED",
          "REQUEUE_HOLD", "REQUEUE_FED", "RESIZING", "SIGNALING", "STAGE_OUT", "RESV_DEL_HOLD",
          "STOPPED")  # fmt: skip
#: reasons a pending task can never start for: the run fails at once
NEVER_STARTS = ("PartitionConfig", "PartitionNodeLimit", "PartitionTimeLimit", "BadConstraints",
                "ReqNodeNotAvail", "InvalidAccount", "InvalidQOS", "PartitionDown",
                "DependencyNeverSatisfied", "QOSMaxCpuPerJobLimit")  # fmt: skip
_POLL = 1.0  # seconds between scheduler polls
_MAX_SILENT = 60  # polls in a row without an answer from the scheduler before giving up
_MAX_UNKNOWN = 5  # polls in a row a task may be unknown to the scheduler, without a result
_CANCEL_WAIT = 60.0  # seconds to wait for the scheduler to end cancelled tasks


@dataclasses.dataclass(frozen=True)
class TaskState:
    """One array task as the scheduler reports it.

    Examples
    --------
    >>> TaskState("RUNNING", "None", "0:0").active
    True
    """

    state: str
    reason: str = ""
    exit_code: str = ""

    @property
    def active(self) -> bool:
        """True while the task has not ended (pending, running, completing, ...)."""
        return self.state in ACTIVE


def _commands() -> dict[str, str]:
    found = {name: shutil.which(name) for name in ("sbatch", "scontrol", "scancel")}
    missing = [name for name, path in found.items() if path is None]
    if missing:
        raise SweepError("backend='slurm' needs the SLURM commands on PATH; missing: "
                         + ", ".join(missing))  # fmt: skip
    return found  # type: ignore[return-value]


def _time_limit(timeout: float | None) -> str | None:
    """``--time`` for a task: the run's timeout plus two minutes for the start, in minutes."""
    if timeout is None:
        return None
    return str(max(1, math.ceil((timeout + 120) / 60)))


def sbatch_script(
    jobs: Sequence[RunJob],
    root: Path,
    *,
    nprocs: int,
    workers: int,
    timeout: float | None,
    python: str | None = None,
) -> str:
    """The batch script of a sweep: a job array, task ``k`` runs ``jobs[k]``.

    Examples
    --------
    >>> from granxr.simulation.scene import example_scene
    >>> jobs = [RunJob("seed=1", example_scene(), Path("/runs/seed=1"))]
    >>> print(sbatch_script(jobs, Path("/runs"), nprocs=2, workers=4, timeout=600,
    ...                     python="/venv/bin/python"))
    #!/bin/bash
    #SBATCH --job-name=granxr-runs
    #SBATCH --array=0-0%4
    #SBATCH --ntasks=2
    #SBATCH --chdir=/runs
    #SBATCH --output=/runs/.granxr-slurm/%A_%a.out
    #SBATCH --time=12
    # granxr sweep: one array task per run. Task k runs LIGGGHTS in its run directory
    # (mpirun -np 2 liggghts -in in.granxr) and leaves the run's record.
    RUNS=(
      seed=1
    )
    exec /venv/bin/python -m granxr.simulation.slurm \\
      /runs/"${RUNS[$SLURM_ARRAY_TASK_ID]}" --nprocs 2 --timeout 600.0
    <BLANKLINE>
    """
    python = python or sys.executable
    root = Path(root)
    how = f"mpirun -np {nprocs} liggghts -in {DECK}" if nprocs > 1 else f"liggghts -in {DECK}"
    lines = [
        "#!/bin/bash",
        f"#SBATCH --job-name=granxr-{root.name or 'sweep'}",
        f"#SBATCH --array=0-{len(jobs) - 1}%{workers}",
        f"#SBATCH --ntasks={nprocs}",
        f"#SBATCH --chdir={root}",
        f"#SBATCH --output={root / SLURM_DIR}/%A_%a.out",
    ]
    limit = _time_limit(timeout)
    if limit:
        lines.append(f"#SBATCH --time={limit}")
    lines += [
        "# granxr sweep: one array task per run. Task k runs LIGGGHTS in its run directory",
        f"# ({how}) and leaves the run's record.",
        "RUNS=(",
        *(f"  {shlex.quote(job.workdir.name)}" for job in jobs),
        ")",
    ]
    target = shlex.quote(f"{root}/") + '"${RUNS[$SLURM_ARRAY_TASK_ID]}"'
    task = [target, "--nprocs", str(nprocs)]
    if timeout is not None:
        task += ["--timeout", repr(float(timeout))]
    if any(job.resume for job in jobs):  # per task: go on from a restart file, or not
        lines += ["RESUME=(", *(f"  {'--resume' if job.resume else '--no-resume'}"
                                for job in jobs), ")"]  # fmt: skip
        task.append('"${RESUME[$SLURM_ARRAY_TASK_ID]}"')
    lines += [f"exec {shlex.quote(python)} -m granxr.simulation.slurm \\", "  " + " ".join(task)]
    return "\n".join(lines) + "\n"


def _run(cmd: list[str], timeout: float = 60) -> subprocess.CompletedProcess:
    return subprocess.run(cmd, capture_output=True, text=True, timeout=timeout,
                          stdin=subprocess.DEVNULL)  # fmt: skip


def job_states(job_id: str) -> dict[int, TaskState] | None:
    """The state of every task of job array ``job_id``, by task index; ``None`` when the
    scheduler does not answer. Asks ``scontrol show job`` (live and recently ended
    jobs), then ``sacct`` (accounting, when the cluster keeps it) for tasks the
    controller has forgotten.

    Examples
    --------
    >>> job_states("999999") in ({}, None)  # no such job; None: no scheduler answers here
    True
    """
    states: dict[int, TaskState] = {}
    try:
        out = _run(["scontrol", "-o", "show", "job", job_id])
    except (OSError, subprocess.SubprocessError):
        return None
    if out.returncode == 0:
        for line in out.stdout.splitlines():
            fields = dict(f.split("=", 1) for f in line.split() if "=" in f)
            if fields.get("ArrayJobId") != job_id:
                continue
            state = TaskState(fields.get("JobState", ""), fields.get("Reason", ""),
                              fields.get("ExitCode", ""))  # fmt: skip
            for k in _task_ids(fields.get("ArrayTaskId", "")):
                states[k] = state
    elif "Invalid job id" not in out.stderr:
        return None
    with contextlib.suppress(OSError, subprocess.SubprocessError):
        acct = _run(["sacct", "-n", "-X", "-P", "-j", job_id, "-o", "JobID,State,ExitCode"])
        if acct.returncode == 0:
            for line in acct.stdout.splitlines():
                parts = line.split("|")
                if len(parts) < 3 or "_" not in parts[0]:
                    continue
                state = TaskState(parts[1].split()[0] if parts[1] else "", "", parts[2])
                for k in _task_ids(parts[0].split("_", 1)[1]):
                    states.setdefault(k, state)
    return states


def _task_ids(text: str) -> list[int]:
    """Task indices from ``3``, ``[0-3%2]``, ``0-3,5``.

    Examples
    --------
    >>> _task_ids("[0-3%2]"), _task_ids("5"), _task_ids("1,4-5")
    ([0, 1, 2, 3], [5], [1, 4, 5])
    """
    ids: list[int] = []
    for part in text.strip("[]").split("%")[0].split(","):
        lo, _, hi = part.partition("-")
        if lo.isdigit():
            ids += range(int(lo), int(hi) + 1) if hi.isdigit() else [int(lo)]
    return ids


def run_slurm(
    jobs: Sequence[RunJob],
    root: Path,
    *,
    workers: int,
    nprocs: int,
    timeout: float | None,
    poll: float = _POLL,
) -> Iterator[tuple[RunJob, RunResult]]:
    """Run ``jobs`` as one SLURM job array (a task per run), yielding them as they end.

    Raises
    ------
    SweepError
        If the SLURM commands are missing, ``sbatch`` refuses the job, a job array of an
        earlier sweep of ``root`` is still queued or running, or the scheduler stops
        answering (after ``_MAX_SILENT`` polls in a row; the array is cancelled).

    Examples
    --------
    >>> list(run_slurm([], Path("runs"), workers=2, nprocs=1, timeout=None))
    []
    """
    if not jobs:
        return
    commands = _commands()
    root = Path(root).absolute()
    folder = root / SLURM_DIR
    folder.mkdir(parents=True, exist_ok=True)
    _refuse_running(folder / "job.json")
    for job in jobs:
        (job.workdir / RESULT).unlink(missing_ok=True)
        if job.resume:  # its deck, scene, log and restart files stay: the task goes on
            continue
        deck = job.scene.to_deck()
        prepare_workdir(job.workdir, deck)  # the task prepares it again; this is for the record
        write_atomic(job.workdir / DECK, deck)
        job.scene.save(job.workdir / "scene.toml")
    script = folder / "job.sbatch"
    write_atomic(script, sbatch_script(jobs, root, nprocs=nprocs, workers=workers,
                                       timeout=timeout))  # fmt: skip
    out = _run([commands["sbatch"], "--parsable", str(script)])
    if out.returncode != 0:
        raise SweepError(f"sbatch refused the sweep's job array ({script}): "
                         f"{out.stderr.strip() or out.stdout.strip()}")  # fmt: skip
    job_id = out.stdout.strip().split(";")[0]
    write_atomic(folder / "job.json", json.dumps(
        {"job_id": job_id, "runs": [j.workdir.name for j in jobs], "script": str(script),
         "submitted": time.time()}, indent=1))  # fmt: skip
    pending = dict(enumerate(jobs))
    unknown = dict.fromkeys(pending, 0)  # polls in a row a task was unknown, with no result
    try:
        silent = 0
        while pending:
            states = job_states(job_id)
            if states is None:
                silent += 1
                if silent >= _MAX_SILENT:
                    raise SweepError(
                        f"the SLURM scheduler did not answer about job {job_id} "
                        f"for {_MAX_SILENT} polls in a row; it was cancelled"
                    )
            else:
                silent = 0
                for k in sorted(pending):
                    state = states.get(k)
                    if state is not None and state.active and not _never_starts(state):
                        continue
                    if state is None:  # the scheduler forgot it (or has not listed it yet)
                        if not (pending[k].workdir / RESULT).exists():
                            unknown[k] += 1
                            if unknown[k] < _MAX_UNKNOWN:
                                continue
                        state = TaskState("UNKNOWN", "the scheduler has no record of it")
                    if state.active:  # pending for a reason it can never start for
                        _run([commands["scancel"], f"{job_id}_{k}"])
                        state = TaskState("CANCELLED", state.reason)
                    job = pending.pop(k)
                    yield job, _task_result(job, job_id, k, state, folder)
            if pending:
                time.sleep(poll)
    except BaseException:  # Ctrl-C, the caller stopped, or the scheduler went silent
        _cancel(commands["scancel"], job_id)
        raise


def _never_starts(state: TaskState) -> bool:
    return state.state == "PENDING" and any(r in state.reason for r in NEVER_STARTS)


def _refuse_running(record: Path) -> None:
    """Refuse a second submission while an earlier array of the same root is alive."""
    try:
        job_id = str(json.loads(record.read_text())["job_id"])
    except (OSError, ValueError, KeyError, TypeError):
        return
    states = job_states(job_id) or {}
    alive = sorted(k for k, s in states.items() if s.active)
    if alive:
        raise SweepError(
            f"SLURM job {job_id} of an earlier sweep of {record.parent.parent} "
            f"still has {len(alive)} task(s) queued or running; wait for it or "
            f"cancel it (scancel {job_id}) before running the sweep again"
        )


def _cancel(scancel: str, job_id: str) -> None:
    """``scancel`` the array and wait (bounded) until none of its tasks is active."""
    with contextlib.suppress(OSError, subprocess.SubprocessError):
        _run([scancel, job_id])
    deadline = time.monotonic() + _CANCEL_WAIT
    while time.monotonic() < deadline:
        states = job_states(job_id)
        if states is not None and not any(s.active for s in states.values()):
            return
        time.sleep(0.2)


def _task_result(job: RunJob, job_id: str, k: int, state: TaskState, folder: Path) -> RunResult:
    """A task's RunResult: from what the task wrote (its run's status, judged from the log)
    and, when the scheduler ended it first, from the scheduler's state. A resumed run's
    result is that of the part the task ran (``workdir`` in what it wrote)."""
    d, scene = job.workdir, job.scene
    task = f"SLURM job {job_id}_{k}"
    try:
        info = json.loads((d / RESULT).read_text())
    except (OSError, ValueError):
        info = None
    if isinstance(info, dict) and job.resume:
        part = Path(str(info.get("workdir", d)))
        if part.name.startswith("part-") and part.parent.resolve() == d.resolve():
            d = d / part.name  # the part in which the task resumed the run
    if isinstance(info, dict) and info.get("status") in COMPLETE:
        return dataclasses.replace(
            cached_result(d, scene if d == job.workdir else None), scene=scene,
            status=info["status"], returncode=int(info["returncode"]),
            elapsed=float(info["elapsed"]), error=str(info.get("error", "")),
        )  # fmt: skip
    if isinstance(info, dict) and state.state in ("COMPLETED", "FAILED", "UNKNOWN", ""):
        status, error = str(info.get("status", "failed")), str(info.get("error", ""))
        returncode, tail = int(info.get("returncode", 1)), str(info.get("log_tail", ""))
        error = f"{error} ({task}: {state.state or 'ended'})"
    else:
        status = "timeout" if state.state in ("TIMEOUT", "DEADLINE") else "failed"
        what = f" ({state.reason})" if state.reason and state.reason != "None" else ""
        error = f"{task} ended {state.state}{what} before the run in {d} finished"
        returncode = -9
        tail = _tail(d / SCREEN) or _tail(folder / f"{job_id}_{k}.out")
    return RunResult(workdir=d, deck=d / DECK, returncode=returncode,
                     elapsed=float((info or {}).get("elapsed", float("nan"))),
                     outputs=find_outputs(d, scene if d == job.workdir else None),
                     scene=scene, status=status, error=error,
                     log_tail=tail)  # fmt: skip


def _tail(path: Path, n: int = 25) -> str:
    try:
        return "\n".join(path.read_text(errors="replace").splitlines()[-n:])
    except OSError:
        return ""


def run_task(
    workdir: str | os.PathLike, nprocs: int, timeout: float | None = None, resume: bool = False
) -> RunResult:
    """The body of one array task: run the scene in ``workdir`` as a local run does and
    write its outcome to ``workdir/.granxr-slurm-result.json``; with ``resume``, go on
    from the run's last restart file instead (:func:`~granxr.simulation.restart.resume_run`,
    in ``workdir/part-<k>``, the ``workdir`` of the outcome).

    The deck the submitter wrote (``in.granxr``) must be the deck of ``scene.toml``: a
    run is never judged against another deck than the one the sweep asked for.

    Examples
    --------
    >>> import tempfile
    >>> from granxr.simulation.scene import example_scene
    >>> d = Path(tempfile.mkdtemp())
    >>> _ = example_scene().save(d / "scene.toml")
    >>> _ = (d / DECK).write_text(example_scene().to_deck())
    >>> run_task(d, 1).status, json.loads((d / RESULT).read_text())["status"]
    ('ok', 'ok')
    """
    from granxr.simulation.scene import load_scene

    workdir = Path(workdir).absolute()
    start = time.monotonic()
    try:
        scene = load_scene(workdir / "scene.toml")
        expected = (workdir / DECK).read_text()
        if deck_digest(scene.to_deck()) != deck_digest(expected):
            raise SimulationError(f"{workdir / 'scene.toml'} does not give the deck "
                                  f"{workdir / DECK} the sweep submitted")  # fmt: skip
    except (OSError, SimulationError, ValueError) as exc:
        result = RunResult(workdir=workdir, deck=workdir / DECK, returncode=-1,
                           elapsed=time.monotonic() - start, outputs={}, status="failed",
                           error=f"{type(exc).__name__}: {exc}")  # fmt: skip
    else:
        result = run_job(RunJob(workdir.name, scene, workdir, resume=resume), nprocs, timeout)
    info = {"status": result.status, "returncode": result.returncode,
            "workdir": str(result.workdir),
            "elapsed": result.elapsed, "error": result.error, "log_tail": result.log_tail,
            "slurm_job": _slurm_task_id(), "host": os.uname().nodename}  # fmt: skip
    write_atomic(workdir / RESULT, json.dumps(info, indent=1))
    return result


def _slurm_task_id() -> str | None:
    job, task = os.environ.get("SLURM_ARRAY_JOB_ID"), os.environ.get("SLURM_ARRAY_TASK_ID")
    return f"{job}_{task}" if job and task else os.environ.get("SLURM_JOB_ID")


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m granxr.simulation.slurm RUN_DIR --nprocs N [--timeout S] [--resume]``:
    one array task (:func:`run_task`); exit status 0 for a run LIGGGHTS completed, 1
    otherwise.

    Examples
    --------
    >>> import tempfile
    >>> main([tempfile.mkdtemp()])  # no scene.toml there: the run failed
    1
    """
    parser = argparse.ArgumentParser(prog="python -m granxr.simulation.slurm")
    parser.add_argument("workdir")
    parser.add_argument("--nprocs", type=int, default=1)
    parser.add_argument("--timeout", type=float, default=None)
    parser.add_argument("--resume", action=argparse.BooleanOptionalAction, default=False)
    args = parser.parse_args(argv)
    result = run_task(args.workdir, args.nprocs, args.timeout, resume=args.resume)
    return 0 if result.complete else 1


if __name__ == "__main__":
    raise SystemExit(main())
