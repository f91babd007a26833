"""LIGGGHTS as a subprocess: start, stream, time out, kill (shared by runs and sweeps).

The solver runs with its working directory as an argument (granxr never changes its
own), in a session of its own so that a kill reaches ``mpirun`` and every rank. A
timeout kills with SIGKILL (LIGGGHTS ignores SIGTERM). Private to
:mod:`granxr.simulation`: :mod:`~granxr.simulation.runner` and
:mod:`~granxr.simulation.executors` use :func:`execute`.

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
import os
import signal
import subprocess
import threading
import time
from pathlib import Path

from granxr.options import progress_enabled

__all__ = ["execute", "kill", "mpi_env"]

_TAIL_LINES = 25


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
    from tqdm.auto import tqdm

    tail: collections.deque[str] = collections.deque(maxlen=_TAIL_LINES)
    errors: list[str] = []
    bar = tqdm(total=total or None, unit="step", desc=workdir.name,
               disable=not progress_enabled(progress), mininterval=0.5)  # fmt: skip
    proc = subprocess.Popen(
        cmd,
        cwd=workdir,
        env=mpi_env(),
        stdin=subprocess.DEVNULL,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        start_new_session=True,  # its own process group, so a kill reaches mpirun's children
    )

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
    return returncode, "\n".join(tail), errors


def _session_members(sid: int) -> list[int]:
    """PIDs in session ``sid`` (Linux /proc): mpirun gives each rank its own process
    group, so killing the group alone leaves the ranks running for a while."""
    pids = []
    try:
        entries = os.listdir("/proc")
    except OSError:
        return pids
    for entry in entries:
        if not entry.isdigit():
            continue
        try:
            with open(f"/proc/{entry}/stat", "rb") as f:
                fields = f.read().rsplit(b")", 1)[1].split()
        except OSError:
            continue
        if len(fields) > 3 and int(fields[3]) == sid:  # field 6 of stat: session id
            pids.append(int(entry))
    return pids


def kill(proc: subprocess.Popen) -> None:
    """SIGKILL LIGGGHTS (it ignores SIGTERM): the process group and every session member.

    Examples
    --------
    >>> import subprocess, sys
    >>> proc = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"],
    ...                         start_new_session=True)
    >>> kill(proc)
    >>> proc.returncode
    -9
    """
    members = _session_members(proc.pid)
    try:
        os.killpg(proc.pid, signal.SIGKILL)
    except ProcessLookupError:
        pass
    for pid in members:
        try:
            os.kill(pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
    proc.wait()
    # wait (briefly) until the ranks are really gone
    deadline = time.monotonic() + 5
    while time.monotonic() < deadline and any(_alive(p) for p in members if p != proc.pid):
        time.sleep(0.02)


def _alive(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/stat", "rb") as f:
            state = f.read().rsplit(b")", 1)[1].split()[0]
    except OSError:
        return False
    return state != b"Z"
