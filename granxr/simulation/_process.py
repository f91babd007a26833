"""LIGGGHTS as a subprocess: start, stream, time out, kill (shared by runs and sweeps).

The solver runs with its working directory as an argument (granxr never changes its
own), in a session of its own so that a kill reaches ``mpirun`` and every rank. A
timeout kills with SIGKILL (LIGGGHTS ignores SIGTERM). Private to
:mod:`granxr.simulation`: :mod:`~granxr.simulation.runner` and
:mod:`~granxr.simulation.executors` use :func:`execute`.

A sweep runs its processes in a named *scope* (:func:`process_scope`, set per thread):
:func:`cancel_scope` (on Ctrl-C) kills every process of the scope and makes
:func:`execute` refuse to start new ones there, so queued runs never start.

Examples
--------
>>> import pathlib, sys, tempfile
>>> folder = pathlib.Path(tempfile.mkdtemp())
>>> execute([sys.executable, "-c", "print('hi')"], folder, timeout=60, total=0,
...         progress=False, screen="out.txt")[0]
0
"""

from __future__ import annotations

import collections
import contextlib
import os
import signal
import subprocess
import threading
import time
from pathlib import Path

from granxr.errors import SimulationError
from granxr.options import progress_enabled

__all__ = ["execute", "kill", "mpi_env", "process_scope", "cancel_scope", "release_scope"]

_TAIL_LINES = 25


class _Scope:
    """The live processes of one sweep, and whether it was cancelled."""

    def __init__(self) -> None:
        self.procs: set[subprocess.Popen] = set()
        self.cancelled = False
        self.users = 0


_SCOPES: dict[str, _Scope] = {}
_SCOPES_LOCK = threading.Lock()  # guards _SCOPES and every scope's procs/cancelled
_THREAD = threading.local()


@contextlib.contextmanager
def process_scope(name: str):
    """Processes that :func:`execute` starts in this thread belong to the scope ``name``.

    Examples
    --------
    >>> import pathlib, sys, tempfile
    >>> with process_scope("doc-sweep"):
    ...     execute([sys.executable, "-c", "pass"], pathlib.Path(tempfile.mkdtemp()),
    ...             timeout=60, total=0, progress=False, screen="out.txt")[0]
    0
    """
    with _SCOPES_LOCK:
        scope = _SCOPES.setdefault(name, _Scope())
        scope.users += 1
    previous = getattr(_THREAD, "scope", None)
    _THREAD.scope = scope
    try:
        yield scope
    finally:
        _THREAD.scope = previous
        with _SCOPES_LOCK:
            scope.users -= 1
            if scope.users == 0 and not scope.cancelled:
                _SCOPES.pop(name, None)


def cancel_scope(name: str) -> int:
    """Kill every live process of scope ``name`` (SIGKILL, whole sessions) and refuse to
    start new ones in it; returns how many were killed. Safe to call from any thread, and
    on a dask worker through ``client.run``.

    Examples
    --------
    >>> import pathlib, sys, tempfile
    >>> cancel_scope("doc-cancelled")
    0
    >>> with process_scope("doc-cancelled"):
    ...     execute([sys.executable, "-c", "pass"], pathlib.Path(tempfile.mkdtemp()),
    ...             timeout=60, total=0, progress=False, screen="out.txt")
    Traceback (most recent call last):
    ...
    granxr.errors.SimulationError: the sweep was interrupted before this run started
    >>> release_scope("doc-cancelled")
    """
    with _SCOPES_LOCK:
        scope = _SCOPES.setdefault(name, _Scope())
        scope.cancelled = True
        procs = list(scope.procs)
    kill(*procs)
    return len(procs)


def release_scope(name: str) -> None:
    """Forget a cancelled scope once nothing can start in it any more.

    Examples
    --------
    >>> release_scope("never-used")
    """
    with _SCOPES_LOCK:
        scope = _SCOPES.get(name)
        if scope is not None and scope.users == 0:
            del _SCOPES[name]


def mpi_env() -> dict[str, str]:
    """The environment for LIGGGHTS and ``mpirun`` (Open MPI may run as root).

    Examples
    --------
    >>> mpi_env()["OMPI_ALLOW_RUN_AS_ROOT"] in ("0", "1")
    True
    """
    env = dict(os.environ)
    # Open MPI refuses to run as root (containers, CI) without these
    env.setdefault("OMPI_ALLOW_RUN_AS_ROOT", "1")
    env.setdefault("OMPI_ALLOW_RUN_AS_ROOT_CONFIRM", "1")
    return env


def execute(
    cmd: list[str],
    workdir: Path,
    *,
    timeout: float | None,
    total: int,
    progress: bool | None,
    screen: str,
) -> tuple[int | None, str, list[str]]:
    """Run ``cmd`` in ``workdir``, its output streamed to ``workdir/screen``.

    Returns the return code (``None`` when it ran past ``timeout`` and was killed), the
    last lines of its output and its first ``ERROR`` lines. A thermo ``Step`` column
    feeds a progress bar of ``total`` steps.

    Examples
    --------
    >>> import pathlib, sys, tempfile
    >>> folder = pathlib.Path(tempfile.mkdtemp())
    >>> code = "print('ERROR: no atoms'); raise SystemExit(1)"
    >>> execute([sys.executable, "-c", code], folder, timeout=60, total=0, progress=False,
    ...         screen="out.txt")
    (1, 'ERROR: no atoms', ['ERROR: no atoms'])
    """
    from granxr.options import progress_bar as tqdm

    tail: collections.deque[str] = collections.deque(maxlen=_TAIL_LINES)
    errors: list[str] = []
    scope: _Scope | None = getattr(_THREAD, "scope", None)
    with _SCOPES_LOCK:  # a scope cancelled now or earlier either kills this process or refuses it
        if scope is not None and scope.cancelled:
            raise SimulationError("the sweep was interrupted before this run started")
        proc = subprocess.Popen(
            cmd,
            cwd=workdir,
            env=mpi_env(),
            stdin=subprocess.DEVNULL,
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            start_new_session=True,  # its own process group: a kill reaches mpirun's children
        )
        if scope is not None:
            scope.procs.add(proc)
    bar = tqdm(total=total or None, unit="step", desc=workdir.name,
               disable=not progress_enabled(progress), mininterval=0.5)  # fmt: skip

    def pump() -> None:
        in_thermo = False
        with open(workdir / screen, "wb") as out:
            for raw in proc.stdout:
                out.write(raw)
                line = raw.decode("utf-8", "replace").rstrip("\n")
                tail.append(line)
                if line.lstrip().startswith("ERROR") and len(errors) < 5:
                    errors.append(line.strip())
                tokens = line.split()
                if not tokens:
                    continue
                if tokens[0] == "Step":
                    in_thermo = True
                elif line.startswith("Loop time"):
                    in_thermo = False
                elif in_thermo and tokens[0].isdigit() and total:
                    bar.update(max(0, min(int(tokens[0]), total) - bar.n))

    reader = threading.Thread(target=pump, daemon=True)
    reader.start()
    try:
        returncode: int | None = proc.wait(timeout=timeout)
    except subprocess.TimeoutExpired:
        kill(proc)
        returncode = None
    except BaseException:  # KeyboardInterrupt: never leave LIGGGHTS running
        kill(proc)
        raise
    finally:
        reader.join(timeout=10)
        proc.stdout.close()
        bar.close()
        if scope is not None:
            with _SCOPES_LOCK:
                scope.procs.discard(proc)
    return returncode, "\n".join(tail), errors


def _family(sid: int) -> list[int]:
    """PIDs in session ``sid`` and all their descendants (Linux /proc): mpirun gives each
    rank its own process group, and a serial LIGGGHTS (an Open MPI singleton) starts an
    ``orted`` in a session of its own, so killing the group alone leaves them running."""
    parent: dict[int, int] = {}
    family: set[int] = set()
    try:
        entries = os.listdir("/proc")
    except OSError:
        return []
    for entry in entries:
        if not entry.isdigit():
            continue
        try:
            with open(f"/proc/{entry}/stat", "rb") as f:
                fields = f.read().rsplit(b")", 1)[1].split()
        except OSError:
            continue
        if len(fields) > 3:  # fields 4 and 6 of stat: parent pid, session id
            parent[int(entry)] = int(fields[1])
            if int(fields[3]) == sid:
                family.add(int(entry))
    for _ in range(len(parent)):  # at most one pass per process: the tree is finite
        more = {pid for pid, ppid in parent.items() if ppid in family} - family
        if not more:
            break
        family |= more
    return sorted(family)


def kill(*procs: subprocess.Popen) -> None:
    """SIGKILL LIGGGHTS (it ignores SIGTERM): each process group, every session member and
    their descendants (all of them first, then wait until they are gone).

    Examples
    --------
    >>> import subprocess, sys
    >>> proc = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"],
    ...                         start_new_session=True)
    >>> kill(proc)
    >>> proc.returncode
    -9
    """
    members: list[int] = []
    for proc in procs:
        mine = [p for p in _family(proc.pid) if p != proc.pid]
        members += mine
        for pid in (-proc.pid, *mine):  # -pid: the process group
            try:
                os.kill(pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
    for proc in procs:
        proc.wait()
    # wait (briefly) until the ranks are really gone
    deadline = time.monotonic() + 5
    while time.monotonic() < deadline and any(_alive(p) for p in members):
        time.sleep(0.02)


def _alive(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/stat", "rb") as f:
            state = f.read().rsplit(b")", 1)[1].split()[0]
    except OSError:
        return False
    return state != b"Z"
