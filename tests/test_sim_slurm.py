"""sweep(..., backend="slurm") on a real one-node SLURM cluster (tests/slurm_cluster.py).

The cluster (munged + slurmctld + slurmd, 2 CPUs) is started once per session by the
``slurm_cluster`` fixture; these tests skip only when it cannot be started and ``CI`` is
unset. Oracles: the same sweep run by local processes (LIGGGHTS is deterministic for one
deck and process count), the runs' records, the scheduler's own view (``scontrol``), and
/proc (no LIGGGHTS left after an interrupt).
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

import granxr
from granxr.errors import SweepError
from granxr.simulation import sweep
from granxr.simulation.runner import MARKER, deck_digest, run_record
from granxr.simulation.scene import example_scene
from granxr.simulation.slurm import RESULT, SLURM_DIR, job_states

pytestmark = [pytest.mark.liggghts, pytest.mark.timeout(180)]

GRID = {"species[0].material.restitution": [0.5, 0.9], "seed": [1, 2]}


def _job(root: Path) -> dict:
    return json.loads((root / SLURM_DIR / "job.json").read_text())


def _final(root: Path, name: str) -> np.ndarray:
    ds = granxr.open_trajectory(str(root / name / "post" / "particles_fill.dump"))
    return ds[["x", "y", "z", "vz"]].isel(frame=-1).to_array().values


@pytest.fixture(scope="module")
def grid(slurm_cluster, tmp_path_factory):
    root = tmp_path_factory.mktemp("slurm-grid")
    tree = sweep(example_scene(), GRID, root=root, backend="slurm", workers=2, progress=False)
    return root, tree


def test_one_array_task_per_run_gives_the_local_results(grid, tmp_path):
    root, tree = grid
    assert [str(s) for s in tree.ds.status.values] == ["ok"] * 4
    job = _job(root)
    assert sorted(job["runs"]) == sorted(str(n) for n in tree.ds.name.values)
    script = (root / SLURM_DIR / "job.sbatch").read_text()
    assert "#SBATCH --array=0-3%2" in script and "#SBATCH --ntasks=1" in script
    states = job_states(job["job_id"])
    assert sorted(states) == [0, 1, 2, 3]
    assert {s.state for s in states.values()} == {"COMPLETED"}
    local = sweep(example_scene(), GRID, root=tmp_path, progress=False)
    for name, d in zip(local.ds.name.values, local.ds.workdir.values, strict=True):
        record = run_record(root / name)
        assert record["status"] == "ok" and record["nprocs"] == 1
        assert record["deck_sha256"] == deck_digest(Path(d, "in.granxr").read_text())
        result = json.loads((root / name / RESULT).read_text())
        assert result["slurm_job"].startswith(job["job_id"] + "_")
        np.testing.assert_array_equal(_final(root, name), _final(tmp_path, name))


def test_resume_skips_finished_runs_whatever_ran_them(grid):
    root, _ = grid
    before = _job(root)
    again = sweep(example_scene(), GRID, root=root, backend="slurm", progress=False)
    assert [str(s) for s in again.ds.status.values] == ["cached"] * 4
    assert _job(root) == before  # nothing submitted
    name = "restitution=0.9_seed=2"
    (root / name / MARKER).unlink()
    again = sweep(example_scene(), GRID, root=root, backend="slurm", progress=False)
    assert dict(zip(again.ds.name.values, again.ds.status.values, strict=True)) == {
        "restitution=0.5_seed=1": "cached", "restitution=0.5_seed=2": "cached",
        "restitution=0.9_seed=1": "cached", name: "ok"}  # fmt: skip
    assert _job(root)["runs"] == [name] and _job(root)["job_id"] != before["job_id"]
    # the local backend trusts the records SLURM's tasks left
    local = sweep(example_scene(), GRID, root=root, progress=False)
    assert [str(s) for s in local.ds.status.values] == ["cached"] * 4


def test_mpi_runs_get_nprocs_tasks(slurm_cluster, tmp_path):
    tree = sweep(example_scene(), {"seed": [3]}, root=tmp_path, backend="slurm",
                 nprocs_per_run=2, progress=False)  # fmt: skip
    assert [str(s) for s in tree.ds.status.values] == ["ok"]
    assert "#SBATCH --ntasks=2" in (tmp_path / SLURM_DIR / "job.sbatch").read_text()
    assert run_record(tmp_path / "seed=3")["nprocs"] == 2
    screen = (tmp_path / "seed=3" / "liggghts.out").read_text()
    assert "1 by 1 by 2 MPI processor grid" in screen  # two ranks


def test_a_liggghts_error_and_a_timeout_are_reported_per_run(slurm_cluster, tmp_path):
    tree = sweep(example_scene(), {"thermo_every": [100, 10**12]}, root=tmp_path,
                 backend="slurm", progress=False)  # fmt: skip
    status = dict(zip(tree.ds.name.values, tree.ds.status.values, strict=True))
    assert status == {"thermo_every=100": "ok", "thermo_every=1000000000000": "failed"}
    error = str(tree.ds.error.values[1])
    assert "ERROR" in error and "SLURM job" in error and "FAILED" in error
    assert run_record(tmp_path / "thermo_every=1000000000000") is None
    slow = sweep(example_scene(), {"stages[0].steps": [5_000_000]}, root=tmp_path / "slow",
                 backend="slurm", timeout=2, progress=False)  # fmt: skip
    assert [str(s) for s in slow.ds.status.values] == ["timeout"]
    assert "longer than 2" in str(slow.ds.error.values[0])


CHILD = """
import sys
from granxr.simulation import sweep
from granxr.simulation.scene import example_scene
try:
    sweep(example_scene(), {"stages[0].steps": [5_000_000, 5_000_001]}, root=sys.argv[1],
          backend="slurm", progress=False)
except KeyboardInterrupt:
    print("interrupted", flush=True)
"""


def _liggghts_in(root: Path) -> list[int]:
    found = []
    for entry in os.listdir("/proc"):
        if not entry.isdigit():
            continue
        try:
            cwd = os.readlink(f"/proc/{entry}/cwd")
            cmd = Path(f"/proc/{entry}/cmdline").read_bytes()
            state = Path(f"/proc/{entry}/stat").read_bytes().rsplit(b")", 1)[1].split()[0]
        except OSError:
            continue
        if cwd.startswith(str(root)) and b"liggghts" in cmd and state != b"Z":
            found.append(int(entry))
    return found


def test_ctrl_c_cancels_the_job_array(slurm_cluster, tmp_path):
    child = subprocess.Popen([sys.executable, "-c", CHILD, str(tmp_path)],
                             stdout=subprocess.PIPE, text=True)  # fmt: skip
    try:
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline and len(_liggghts_in(tmp_path)) < 2:
            time.sleep(0.2)
        assert len(_liggghts_in(tmp_path)) >= 2, "the two runs never started"
        job_id = _job(tmp_path)["job_id"]
        child.send_signal(signal.SIGINT)
        out, _ = child.communicate(timeout=90)
    finally:
        child.kill()
    assert "interrupted" in out
    states = job_states(job_id)
    assert states and not any(s.active for s in states.values())
    assert {s.state for s in states.values()} == {"CANCELLED"}
    deadline = time.monotonic() + 10  # slurmd reaps the tasks' processes
    while time.monotonic() < deadline and _liggghts_in(tmp_path):
        time.sleep(0.2)
    assert _liggghts_in(tmp_path) == []
    assert not any((tmp_path / n / MARKER).exists() for n in _job(tmp_path)["runs"])


def test_a_live_array_of_the_same_root_is_refused(slurm_cluster, tmp_path):
    (tmp_path / SLURM_DIR).mkdir()
    script = tmp_path / "hold.sh"
    script.write_text("#!/bin/bash\nsleep 60\n")
    out = subprocess.run(["sbatch", "--parsable", "--array=0-0", "-o", "/dev/null", str(script)],
                         capture_output=True, text=True, check=True)  # fmt: skip
    job_id = out.stdout.strip().split(";")[0]
    try:
        (tmp_path / SLURM_DIR / "job.json").write_text(json.dumps({"job_id": job_id}))
        with pytest.raises(SweepError, match=f"scancel {job_id}"):
            sweep(example_scene(), {"seed": [1]}, root=tmp_path, backend="slurm",
                  progress=False)  # fmt: skip
    finally:
        subprocess.run(["scancel", job_id], check=False)


def test_backend_choice_is_checked(tmp_path):
    with pytest.raises(SweepError, match="backend must be"):
        sweep(example_scene(), {"seed": [1]}, root=tmp_path, backend="pbs", progress=False)
    with pytest.raises(SweepError, match="contradicts"):
        sweep(example_scene(), {"seed": [1]}, root=tmp_path, backend="slurm", partition=True,
              progress=False)  # fmt: skip
    with pytest.raises(SweepError, match="needs a client"):
        sweep(example_scene(), {"seed": [1]}, root=tmp_path, backend="dask", progress=False)


def test_dask_jobqueue_slurm_cluster_client(slurm_cluster, tmp_path):
    dask_jobqueue = pytest.importorskip("dask_jobqueue")
    import distributed

    with (
        dask_jobqueue.SLURMCluster(
            cores=1,
            processes=1,
            memory="512MB",
            walltime="00:10:00",
            interface="lo",
            log_directory=str(tmp_path / "logs"),
            python=sys.executable,
            scheduler_options={"dashboard_address": ":0"},  # 8787 may be taken
        ) as cluster,  # fmt: skip
        distributed.Client(cluster) as client,
    ):
        cluster.scale(jobs=1)
        client.wait_for_workers(1, timeout=90)
        tree = sweep(example_scene(), {"seed": [1, 2]}, root=tmp_path / "runs", client=client,
                     progress=False)  # fmt: skip
        jobs = set(client.run(lambda: os.environ.get("SLURM_JOB_ID")).values())
    assert [str(s) for s in tree.ds.status.values] == ["ok", "ok"]
    assert len(jobs) == 1 and None not in jobs  # the worker ran as a SLURM job
    for name in ("seed=1", "seed=2"):
        assert run_record(tmp_path / "runs" / name)["status"] == "ok"


RESUME_CHILD = f"""
import sys
sys.path.insert(0, {str(Path(__file__).parent)!r})
from test_sim_sweep_resume import FINE as LONG, fine_scene as scene
from granxr.simulation import sweep
sweep(scene(), {{"stages[2].steps": [1000, LONG]}}, root=sys.argv[1], backend="slurm",
      workers=2, progress=False)
"""


def test_a_killed_run_resumes_from_its_restart_file_in_its_array_task(slurm_cluster, tmp_path):
    from test_sim_sweep_resume import FINE as LONG
    from test_sim_sweep_resume import _logged_step
    from test_sim_sweep_resume import fine_scene as scene

    from granxr.io.log import read_log
    from granxr.simulation.restart import open_run

    root = tmp_path / "runs"
    long = root / f"steps={LONG}"
    child = subprocess.Popen([sys.executable, "-c", RESUME_CHILD, str(root)])
    try:
        deadline = time.monotonic() + 90
        # the long run's LIGGGHTS is killed in stage b, past the restart file of a (2000)
        while time.monotonic() < deadline and _logged_step(long / "log.liggghts") < 2500:
            assert child.poll() is None, "the sweep ended before its run was killed"
            time.sleep(0.02)
        pids = [p for p in _liggghts_in(long) if os.readlink(f"/proc/{p}/cwd") == str(long)]
        assert pids, "the long run's LIGGGHTS was not found"
        for pid in pids:
            os.kill(pid, signal.SIGKILL)
        child.wait(timeout=90)
    finally:
        child.kill()
        child.wait()
    killed_at = _logged_step(long / "log.liggghts")
    assert 2500 <= killed_at < 2000 + LONG
    assert run_record(long) is None
    assert json.loads((long / RESULT).read_text())["status"] == "failed"

    tree = sweep(scene(), {"stages[2].steps": [1000, LONG]}, root=root, backend="slurm",
                 workers=2, progress=False,
                 analyze=lambda r: {"frames": r.open()["particles"].sizes["frame"]})  # fmt: skip
    assert [str(s) for s in tree.ds.status.values] == ["cached", "ok"]
    assert tree.ds.resumed_from.values.tolist() == [-1, 2000]
    job = _job(root)
    assert job["runs"] == [long.name]  # only the killed run was submitted, with --resume
    assert "--resume" in (root / SLURM_DIR / "job.sbatch").read_text()
    task = json.loads((long / RESULT).read_text())
    assert task["slurm_job"].startswith(job["job_id"] + "_") and task["status"] == "ok"
    assert task["workdir"] == str(long / "part-1")
    log = read_log(long / "part-1" / "log.liggghts")
    assert int(log["step"].values[0]) == 2000 and int(log["step"].values[-1]) == 2000 + LONG
    assert "read_restart" in (long / "part-1" / "in.granxr").read_text()
    assert float(tree["final"].ds.step.values[1]) == 2000 + LONG
    # analyze saw the whole run: every frame from step 0, as an uninterrupted run writes them
    steps = open_run(long)["particles"].timestep.values
    assert steps.tolist() == list(range(0, 2000 + LONG + 1, 500))
    assert tree["final"].ds.frames.values.tolist() == [7, len(steps)]
