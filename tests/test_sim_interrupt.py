"""Ctrl-C on a sweep (local processes, dask, -partition): every LIGGGHTS process of the
sweep is killed and no queued run starts before ``KeyboardInterrupt`` reaches the caller;
the runs that finished keep their completion markers.

Each case runs the sweep in a child Python process, waits until the two short runs have
finished and two long ones are running, sends SIGINT, and reads what the child saw right
after the ``KeyboardInterrupt`` reached it: the LIGGGHTS processes still alive in the
sweep (a /proc scan by working directory, which ``mpirun`` ranks share).
"""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from granxr.simulation.runner import MARKER

STEPS = [2000, 3000, 5_000_000, 5_000_001, 5_000_002, 5_000_003]
NAMES = [f"steps={n}" for n in STEPS]

CHILD = """
import json, os, sys, warnings
from granxr.simulation import sweep
from granxr.simulation.scene import example_scene

root, executor = sys.argv[1], sys.argv[2]

def alive_in_sweep():
    found = []
    for entry in os.listdir("/proc"):
        if not entry.isdigit():
            continue
        try:
            cwd = os.readlink(f"/proc/{entry}/cwd")
            state = open(f"/proc/{entry}/stat", "rb").read().rsplit(b")", 1)[1].split()[0]
        except OSError:
            continue
        if cwd.startswith(root) and state != b"Z":
            cmd = open(f"/proc/{entry}/cmdline", "rb").read().replace(b"\\0", b" ")
            found.append([int(entry), state.decode(), cmd.decode(errors="replace")])
    return found

kwargs = {"workers": 2}
if executor == "partition":
    kwargs["partition"] = True
elif executor == "dask":
    import distributed
    warnings.simplefilter("ignore")
    cluster = distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=False,
                                       dashboard_address=":0")
    kwargs["client"] = distributed.Client(cluster)
print("ready", flush=True)
try:
    sweep(example_scene(), {"stages[0].steps": STEPS}, root=root, progress=False, **kwargs)
except KeyboardInterrupt:
    print(json.dumps({"interrupted": True, "alive": alive_in_sweep()}), flush=True)
    os._exit(3)  # no interpreter or cluster teardown: what we saw is what the sweep left
print(json.dumps({"interrupted": False}), flush=True)
""".replace("STEPS", repr(STEPS))


def _complete(root: Path, name: str) -> bool:
    """The run's marker says it completed ``ok`` (a failed run may have a marker too)."""
    try:
        return json.loads((root / name / MARKER).read_text()).get("status") == "ok"
    except (OSError, ValueError):
        return False


def _started(root: Path, name: str) -> bool:
    return (root / name / "liggghts.out").exists() or (root / name / "log.liggghts").exists()


@pytest.mark.liggghts
@pytest.mark.timeout(120)
@pytest.mark.parametrize("executor", ["local", "partition", "dask"])
def test_ctrl_c_kills_the_sweeps_liggghts_and_keeps_finished_runs(tmp_path, executor):
    if executor == "dask":
        pytest.importorskip("distributed")
    root = tmp_path / "runs"
    proc = subprocess.Popen([sys.executable, "-c", CHILD, str(root), executor],
                            stdout=subprocess.PIPE, text=True)  # fmt: skip
    try:
        deadline = time.monotonic() + 90
        while time.monotonic() < deadline and not (
            all(_complete(root, n) for n in NAMES[:2])
            and all(_started(root, n) for n in NAMES[2:4])
        ):
            assert proc.poll() is None, "the sweep ended before it was interrupted"
            time.sleep(0.05)
        assert all(_started(root, n) for n in NAMES[2:4]), "the long runs never started"
        time.sleep(0.5)  # LIGGGHTS is running (two long runs, both workers busy)
        proc.send_signal(signal.SIGINT)
        out, _ = proc.communicate(timeout=15)  # before the fix: never (5e6-step runs)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    report = json.loads(out.strip().splitlines()[-1])
    assert proc.returncode == 3 and report["interrupted"]  # KeyboardInterrupt reached it
    assert report["alive"] == []  # ... after every LIGGGHTS of the sweep was gone
    for name in NAMES[:2]:  # finished runs are still complete
        assert _complete(root, name)
    for name in NAMES[2:]:  # killed or never started: nothing marked complete
        assert not _complete(root, name)
    for name in NAMES[4:]:  # queued runs never started
        assert not _started(root, name), name
    assert not list(root.glob("*.screen*")) and not list(root.glob("restart_forced_*"))
