"""A one-node SLURM cluster (munged + slurmctld + slurmd) in a temporary folder, for tests.

Debian's ``slurm-wlm`` and ``munge`` (``make`` installs them): :func:`start_cluster` writes a
minimal ``slurm.conf`` (``select/cons_tres``, ``proctrack/linuxproc``, no cgroups, no
accounting database), a munge key, starts the three daemons on free ports with every
file under ``folder``, waits until the node is idle and returns a :class:`Cluster` whose
``env`` (``SLURM_CONF``) points the SLURM commands at it. :meth:`Cluster.stop` stops
the daemons it started (by pid). Runs as root (the daemons' user) only.
"""

from __future__ import annotations

import contextlib
import os
import shutil
import signal
import socket
import subprocess
import time
from dataclasses import dataclass, field
from pathlib import Path

DAEMONS = ("munged", "slurmctld", "slurmd")
COMMANDS = ("sbatch", "squeue", "scancel", "scontrol", "sinfo")


class ClusterUnavailable(RuntimeError):
    """SLURM cannot be started here (what is missing or what failed is the message)."""


@dataclass
class Cluster:
    folder: Path
    conf: Path
    env: dict[str, str]
    cpus: int
    pids: dict[str, int] = field(default_factory=dict)

    def stop(self) -> None:
        """Stop the daemons this cluster started (SIGTERM, then SIGKILL), by pid."""
        for name in reversed(DAEMONS):
            pid = self.pids.pop(name, None)
            if pid is None:
                continue
            with contextlib.suppress(ProcessLookupError):
                os.kill(pid, signal.SIGTERM)
            deadline = time.monotonic() + 10
            while time.monotonic() < deadline and _alive(pid):
                time.sleep(0.1)
            with contextlib.suppress(ProcessLookupError):
                os.kill(pid, signal.SIGKILL)

    def log_tail(self, n: int = 20) -> str:
        parts = []
        for name in DAEMONS:
            path = self.folder / f"{name}.log"
            with contextlib.suppress(OSError):
                lines = path.read_text(errors="replace").splitlines()[-n:]
                parts.append(f"--- {name}.log\n" + "\n".join(lines))
        return "\n".join(parts)


def _alive(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/stat", "rb") as f:
            return f.read().rsplit(b")", 1)[1].split()[0] != b"Z"
    except OSError:
        return False


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _read_pid(path: Path, timeout: float = 15) -> int:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        with contextlib.suppress(OSError, ValueError):
            pid = int(path.read_text().split()[0])
            if _alive(pid):
                return pid
        time.sleep(0.1)
    raise ClusterUnavailable(f"no live pid in {path} after {timeout} s")


def missing_programs() -> list[str]:
    """The SLURM and munge programs that are not installed."""
    return [p for p in (*DAEMONS, *COMMANDS, "mungekey") if shutil.which(p) is None]


def start_cluster(folder: str | os.PathLike, cpus: int | None = None) -> Cluster:
    """Start a one-node cluster under ``folder``; :class:`ClusterUnavailable` if it cannot."""
    missing = missing_programs()
    if missing:
        raise ClusterUnavailable("not installed: " + " ".join(missing)
                                 + " (apt-get install -y slurm-wlm munge)")  # fmt: skip
    if os.geteuid() != 0:
        raise ClusterUnavailable("the test cluster's daemons run as root; not root here")
    folder = Path(folder).absolute()
    folder.mkdir(parents=True, exist_ok=True)
    cpus = cpus or min(2, os.cpu_count() or 1)
    host = socket.gethostname().split(".")[0]
    for sub in ("state", "spool", "munge"):
        (folder / sub).mkdir(exist_ok=True)
    os.chmod(folder / "munge", 0o700)
    key = folder / "munge" / "munge.key"
    munge_socket = folder / "munge" / "munge.socket"
    if not key.exists():
        subprocess.run(["mungekey", "--create", "--keyfile", str(key)], check=True,
                       capture_output=True)  # fmt: skip
    os.chmod(key, 0o600)
    conf = folder / "slurm.conf"
    conf.write_text(
        "\n".join(
            [
                "ClusterName=granxrtest",
                f"SlurmctldHost={host}(127.0.0.1)",
                "SlurmUser=root",
                "SlurmdUser=root",
                "AuthType=auth/munge",
                "CredType=cred/munge",
                f"AuthInfo=socket={munge_socket}",
                f"SlurmctldPort={_free_port()}",
                f"SlurmdPort={_free_port()}",
                f"StateSaveLocation={folder / 'state'}",
                f"SlurmdSpoolDir={folder / 'spool'}",
                f"SlurmctldPidFile={folder / 'slurmctld.pid'}",
                f"SlurmdPidFile={folder / 'slurmd.pid'}",
                f"SlurmctldLogFile={folder / 'slurmctld.log'}",
                f"SlurmdLogFile={folder / 'slurmd.log'}",
                "ProctrackType=proctrack/linuxproc",
                "TaskPlugin=task/none",
                "SelectType=select/cons_tres",
                "SelectTypeParameters=CR_Core",
                "JobAcctGatherType=jobacct_gather/none",
                "AccountingStorageType=accounting_storage/none",
                "JobCompType=jobcomp/none",
                "MpiDefault=none",
                "ReturnToService=2",
                "SchedulerType=sched/backfill",
                "SchedulerParameters=sched_interval=1",
                "KillWait=2",
                "MinJobAge=3600",
                "SlurmctldTimeout=30",
                "SlurmdTimeout=30",
                "InactiveLimit=0",
                f"NodeName={host} NodeAddr=127.0.0.1 CPUs={cpus} RealMemory=2048 State=UNKNOWN",
                f"PartitionName=test Nodes={host} Default=YES MaxTime=INFINITE State=UP",
                "",
            ]
        )
    )
    env = dict(os.environ, SLURM_CONF=str(conf))
    cluster = Cluster(folder=folder, conf=conf, env=env, cpus=cpus)
    try:
        subprocess.run(
            ["munged", f"--socket={munge_socket}", f"--key-file={key}", "--force",
             f"--pid-file={folder / 'munge' / 'munged.pid'}",
             f"--log-file={folder / 'munged.log'}",
             f"--seed-file={folder / 'munge' / 'munged.seed'}"],
            check=True, capture_output=True, timeout=30,
        )  # fmt: skip
        cluster.pids["munged"] = _read_pid(folder / "munge" / "munged.pid")
        for daemon in ("slurmctld", "slurmd"):
            extra = ["-c"] if daemon == "slurmctld" else []  # -c: no state from an old run
            subprocess.run([daemon, *extra, "-f", str(conf)], check=True, capture_output=True,
                           env=env, timeout=30)  # fmt: skip
            cluster.pids[daemon] = _read_pid(folder / f"{daemon}.pid")
        _wait_idle(cluster, host)
    except (subprocess.SubprocessError, OSError, ClusterUnavailable) as exc:
        detail = getattr(exc, "stderr", b"") or b""
        tail = cluster.log_tail()
        cluster.stop()
        raise ClusterUnavailable(f"{exc} {detail.decode(errors='replace')}\n{tail}") from exc
    return cluster


def _wait_idle(cluster: Cluster, host: str, timeout: float = 60) -> None:
    deadline = time.monotonic() + timeout
    state = ""
    while time.monotonic() < deadline:
        out = subprocess.run(["sinfo", "-h", "-N", "-n", host, "-o", "%T"], env=cluster.env,
                             capture_output=True, text=True, timeout=30)  # fmt: skip
        state = out.stdout.strip() or out.stderr.strip()
        if state.startswith("idle"):
            return
        time.sleep(0.5)
    raise ClusterUnavailable(f"node {host} not idle after {timeout} s (state: {state!r})")
