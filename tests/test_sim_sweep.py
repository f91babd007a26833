"""sweep(): parallel runs, failures that do not stop the others, resume, dask, -partition."""

import os
import shutil
import signal
import threading
import time
import warnings
from pathlib import Path

import numpy as np
import pytest

from granxr.errors import SimulationError, SweepError
from granxr.simulation.runner import MARKER
from granxr.simulation.scene import Mesh, example_scene
from granxr.simulation.sweeps import expand_parameters, merge_decks, run_name, safe_run_dir, sweep

DATA = Path(__file__).parent / "data" / "sim"
RESTITUTION = "species[0].material.restitution"


def test_expand_grid_and_zip():
    scene = example_scene()
    grid = expand_parameters(scene, {RESTITUTION: [0.5, 0.9], "seed": [1, 2, 3]})
    assert len(grid) == 6 and grid[0] == {RESTITUTION: 0.5, "seed": 1}
    zipped = expand_parameters(scene, {RESTITUTION: [0.5, 0.9], "seed": [1, 2]}, mode="zip")
    assert zipped == [{RESTITUTION: 0.5, "seed": 1}, {RESTITUTION: 0.9, "seed": 2}]
    with pytest.raises(SweepError, match="equal length"):
        expand_parameters(scene, {RESTITUTION: [0.5], "seed": [1, 2]}, mode="zip")
    with pytest.raises(Exception, match="no field"):
        expand_parameters(scene, {"species[0].material.colour": [1]})


def test_run_names_cannot_escape_the_root(tmp_path):
    root = tmp_path / "runs"
    for bad in ("..", ".", "../x", "/etc", "a/b", ".hidden", "", "a\\b"):
        with pytest.raises(SweepError):
            safe_run_dir(root, bad)
    # parameter values are sanitised into one plain component
    name = run_name({"name": "../../etc/passwd"})
    assert "/" not in name and safe_run_dir(root, name).parent == root.resolve()
    assert run_name({"x": "/abs"}) == "x=_abs"
    # a symbolic link planted where a run directory would go is refused
    (tmp_path / "elsewhere").mkdir()
    os.symlink(tmp_path / "elsewhere", root / "restitution=0.5")
    with pytest.raises(SweepError, match="symbolic link"):
        safe_run_dir(root, "restitution=0.5")
    with pytest.raises(SweepError, match="symbolic link"):
        sweep(example_scene(), {RESTITUTION: [0.5]}, root=root, progress=False)


def test_merge_decks_for_partitions():
    merged = merge_decks(["a 1 x\nrun 5\n", "a 2 x\nrun 5\n"])
    assert merged.splitlines()[:2] == ["variable gx_0 world 1 2", "a ${gx_0} x"]
    with pytest.raises(SweepError, match="structure"):
        merge_decks(["a 1\n", "a 1\nb 2\n"])


@pytest.mark.liggghts
def test_sweep_four_restitutions_on_two_workers(tmp_path):
    values = [0.3, 0.5, 0.7, 0.9]
    start = time.monotonic()

    def mean_height(result):
        z = result.open()["particles"].ds.z.isel(frame=-1)
        return {"mean_height": float(z.mean()), "runs_seen": 1}

    tree = sweep(example_scene(), {RESTITUTION: values}, workers=2, root=tmp_path,
                 analyze=mean_height, progress=False)  # fmt: skip
    ds = tree.ds
    assert list(ds.status.values) == ["ok"] * 4
    assert list(ds.restitution.values) == values
    assert ds.sel(restitution=0.7).name.item() == "restitution=0.7"
    final = tree["final"].ds
    assert list(final.Atoms.values) == [50.0] * 4
    ke = final.KinEng.values
    assert len(set(np.round(ke, 12))) == 4  # restitution changed the dynamics
    heights = tree["final"].mean_height
    assert 0.001 < float(heights.sel(restitution=0.7)) < 0.03
    assert list(final.runs_seen.values) == [1.0] * 4
    for v in values:
        log = (tmp_path / f"restitution={v}" / "log.liggghts").read_text()
        assert f"coefficientRestitution peratomtypepair 1 {v}" in log
    first = time.monotonic() - start
    # resume: nothing is rerun
    again = sweep(example_scene(), {RESTITUTION: values}, root=tmp_path, progress=False)
    assert list(again.ds.status.values) == ["cached"] * 4
    assert np.array_equal(again["final"].ds.KinEng.values, ke)
    assert first > 0


def _kill_when_running(root: Path, run: str, after: float, done: threading.Event):
    """SIGKILL the LIGGGHTS process of one run once it has run for ``after`` seconds."""
    target = str(root / run)
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and not done.is_set():
        for entry in os.listdir("/proc"):
            if not entry.isdigit():
                continue
            try:
                if os.readlink(f"/proc/{entry}/cwd") != target:
                    continue
                if b"liggghts" not in Path(f"/proc/{entry}/cmdline").read_bytes():
                    continue
            except OSError:
                continue
            time.sleep(after)
            try:
                os.kill(int(entry), signal.SIGKILL)
            except ProcessLookupError:
                pass
            return
        time.sleep(0.05)


@pytest.mark.liggghts
def test_failed_and_killed_runs_are_reported_and_resumed(tmp_path):
    good = tmp_path / "good.stl"
    bad = tmp_path / "bad.stl"
    shutil.copy(DATA / "face.stl", good)
    bad.write_text("solid broken\n  facet normal 0 0 1\n    outer loop\n      vertex 0 0\n")
    # a small disc (the insertion face scaled to r = 4.5 mm at z = 22.5 mm) as a wall, the
    # grains inserted below it (grains inserted across it are lost: the run would not be ok)
    scene = example_scene(meshes=(Mesh("disc", str(good), scale=0.3),))
    scene = scene.replace_path("insertion.region.hi", (0.008, 0.008, 0.02))
    params = {"meshes[0].path": [str(good), str(bad), str(good), str(good)],
              "stages[0].steps": [3000, 3000, 4000, 2_000_000]}  # fmt: skip
    root = tmp_path / "runs"
    names = [run_name(c) for c in expand_parameters(scene, params, "zip")]
    done = threading.Event()
    killer = threading.Thread(target=_kill_when_running, args=(root, names[3], 1.0, done))
    killer.start()
    try:
        with pytest.raises(ExceptionGroup) as info:
            sweep(scene, params, mode="zip", workers=2, root=root, errors="raise", progress=False)
    finally:
        done.set()
        killer.join()
    group = info.value
    assert len(group.exceptions) == 2
    assert all(isinstance(e, SimulationError) for e in group.exceptions)
    ds = group.result.ds
    assert list(ds.status.values) == ["ok", "failed", "ok", "failed"]
    assert "ERROR" in ds.error.values[1]
    assert ds.returncode.values[3] == -signal.SIGKILL
    by_dir = {e.workdir: e for e in group.exceptions}
    assert "ERROR" in by_dir[str(root / names[1])].log_tail
    for i in (1, 3):  # the failed runs keep their logs
        assert (root / names[i] / "log.liggghts").exists()
        assert not (root / names[i] / MARKER).exists()
    stamps = {n: (root / n / MARKER).stat().st_mtime_ns for n in (names[0], names[2])}
    # fix the broken mesh, resume: only the two failed runs run again (the long one
    # is stopped by the timeout, which proves it was rerun)
    shutil.copy(DATA / "face.stl", bad)
    tree = sweep(scene, params, mode="zip", workers=2, root=root, timeout=3, progress=False)
    assert list(tree.ds.status.values) == ["cached", "ok", "cached", "timeout"]
    assert {n: (root / n / MARKER).stat().st_mtime_ns for n in stamps} == stamps


@pytest.mark.liggghts
def test_sweep_on_a_dask_local_cluster(tmp_path):
    distributed = pytest.importorskip("distributed")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # cluster start-up chatter is not ours
        cluster = distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=False,
                                           dashboard_address=":0")  # fmt: skip
        client = distributed.Client(cluster)
    try:
        tree = sweep(example_scene(), {RESTITUTION: [0.4, 0.8]}, client=client, root=tmp_path,
                     progress=False)  # fmt: skip
    finally:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            client.close()
            cluster.close()
    assert list(tree.ds.status.values) == ["ok", "ok"]
    assert (tmp_path / "restitution=0.4" / MARKER).exists()
    ke = tree["final"].ds.KinEng.values
    assert ke[0] != ke[1]


@pytest.mark.liggghts
def test_sweep_as_one_partitioned_liggghts_job(tmp_path):
    values = [0.3, 0.6, 0.9]
    tree = sweep(example_scene(), {RESTITUTION: values}, partition=True, workers=2, root=tmp_path,
                 progress=False)  # fmt: skip
    assert list(tree.ds.status.values) == ["ok", "ok", "ok"]
    jobs = sorted(p.name for p in tmp_path.glob("in.granxr-partition-*") if p.suffix != ".out")
    assert jobs == ["in.granxr-partition-restitution=0.3", "in.granxr-partition-restitution=0.9"]
    first = (tmp_path / jobs[0]).read_text()
    assert first.startswith("variable gx_0 world") and "world 0.3 0.6" in first
    for v in values:
        d = tmp_path / f"restitution={v}"
        assert f"coefficientRestitution peratomtypepair 1 {v}\n" in (d / "log.liggghts").read_text()
        assert (d / "post" / "particles_fill.dump").read_text().count("ITEM: TIMESTEP") == 7
    # the partitioned runs equal serial runs of the same decks
    serial = sweep(example_scene(), {RESTITUTION: values}, root=tmp_path / "serial", progress=False)
    assert np.allclose(tree["final"].ds.KinEng.values, serial["final"].ds.KinEng.values, rtol=1e-6)
    again = sweep(example_scene(), {RESTITUTION: values}, partition=True, root=tmp_path,
                  progress=False)  # fmt: skip
    assert list(again.ds.status.values) == ["cached"] * 3


def _processes_in(workdir: Path) -> list[int]:
    pids = []
    for entry in os.listdir("/proc"):
        if entry.isdigit():
            try:
                if os.readlink(f"/proc/{entry}/cwd") == str(workdir):
                    pids.append(int(entry))
            except OSError:
                pass
    return pids


SWEEP_SCRIPT = """
import sys
from granxr.simulation.scene import example_scene
from granxr.simulation import sweep
sweep(example_scene(), {"stages[0].steps": [2000, 3000, 5_000_000]}, workers=1,
      root=sys.argv[1], progress=False)
"""


@pytest.mark.liggghts
def test_killing_the_sweep_loses_no_finished_run(tmp_path):
    import subprocess
    import sys

    root = tmp_path / "runs"
    proc = subprocess.Popen([sys.executable, "-c", SWEEP_SCRIPT, str(root)])
    long_run = root / "steps=5000000"
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and not (long_run / "liggghts.out").exists():
        time.sleep(0.1)
    time.sleep(0.5)
    proc.kill()  # SIGKILL the sweep itself while its third run is going
    proc.wait()
    for name in ("steps=2000", "steps=3000"):
        assert (root / name / MARKER).exists()
    # LIGGGHTS dies with its parent (parent-death signal), nothing is left running
    time.sleep(0.5)
    assert _processes_in(long_run) == []
    stamps = {n: (root / n / MARKER).stat().st_mtime_ns for n in ("steps=2000", "steps=3000")}
    tree = sweep(example_scene(), {"stages[0].steps": [2000, 3000, 5_000_000]}, root=root,
                 timeout=2, progress=False)  # fmt: skip
    assert list(tree.ds.status.values) == ["cached", "cached", "timeout"]
    assert {n: (root / n / MARKER).stat().st_mtime_ns for n in stamps} == stamps


# --------------------------------------------------------------------------- typed results


def test_run_and_sweep_are_functions_not_modules():
    import importlib.util

    import granxr.simulation as simulation

    for name in ("run", "sweep"):
        assert callable(getattr(simulation, name))
        assert importlib.util.find_spec(f"granxr.simulation.{name}") is None, name


def test_executors_report_a_run_that_cannot_start_as_a_typed_result(tmp_path, monkeypatch):
    from granxr.simulation.executors import RunJob, run_job, run_local
    from granxr.simulation.runner import RunResult

    monkeypatch.setenv("PATH", str(tmp_path / "empty"))  # no liggghts, no mpirun
    job = RunJob("seed=3", example_scene(seed=3), tmp_path / "seed=3")
    result = run_job(job, 1, None)
    assert isinstance(result, RunResult)
    assert (result.status, result.ok, result.returncode) == ("failed", False, -1)
    assert "not installed" in result.error and result.workdir == job.workdir
    assert [r.status for _, r in run_local([job, job], workers=2, nprocs=1, timeout=None)] == [
        "failed", "failed"]  # fmt: skip
    with pytest.raises(SimulationError, match="^run 'x': LIGGGHTS is not installed"):
        raise result.exception("run 'x': ")
    tree = sweep(example_scene(), {"seed": [1, 2]}, root=tmp_path / "runs", progress=False)
    assert list(tree.ds.status.values) == ["failed", "failed"]
    assert all("not installed" in str(e) for e in tree.ds.error.values)
    with pytest.raises(ExceptionGroup) as info:
        sweep(example_scene(), {"seed": [1, 2]}, root=tmp_path / "runs", errors="raise",
              progress=False)  # fmt: skip
    assert [type(e) for e in info.value.exceptions] == [SimulationError, SimulationError]
    assert info.value.exceptions[0].workdir == str(tmp_path / "runs" / "seed=1")


def test_run_result_statuses():
    from granxr.errors import SimulationTimeout
    from granxr.simulation.runner import RunResult

    base = {"workdir": Path("r"), "deck": Path("r/in.granxr"), "returncode": 0, "elapsed": 1.0,
            "outputs": {}}  # fmt: skip
    assert RunResult(**base).raise_for_status().ok
    assert RunResult(**base, status="cached").exception() is None
    slow = RunResult(**{**base, "returncode": -9}, status="timeout", error="ran longer")
    with pytest.raises(SimulationTimeout, match="ran longer") as info:
        slow.raise_for_status()
    assert info.value.returncode == -9 and info.value.workdir == "r"
    with pytest.raises(ValueError, match="status"):
        RunResult(**base, status="done")


# --------------------------------------------------------------------------- numpy values


def test_numpy_values_give_plain_parameters_and_clean_names():
    scene = example_scene()
    params = {RESTITUTION: np.linspace(0.5, 0.9, 2), "stages[0].steps": np.array([1000, 2000])}
    combos = expand_parameters(scene, params, mode="zip")
    assert combos == [{RESTITUTION: 0.5, "stages[0].steps": 1000},
                      {RESTITUTION: 0.9, "stages[0].steps": 2000}]  # fmt: skip
    assert all(type(c[RESTITUTION]) is float and type(c["stages[0].steps"]) is int for c in combos)
    assert run_name({RESTITUTION: np.float64(0.3)}) == "restitution=0.3"
    assert run_name({"seed": np.int64(7), "name": np.str_("a")}) == "seed=7_name=a"
    with pytest.raises(SweepError, match="1-D"):
        expand_parameters(scene, {RESTITUTION: np.ones((2, 2))})
    with pytest.raises(SweepError, match="non-empty"):
        expand_parameters(scene, {RESTITUTION: np.array([])})


@pytest.mark.liggghts
def test_a_sweep_over_numpy_arrays_runs(tmp_path):
    params = {RESTITUTION: np.linspace(0.5, 0.9, 2), "stages[0].steps": np.array([1000, 2000])}
    tree = sweep(example_scene(), params, mode="zip", root=tmp_path, progress=False)
    ds = tree.ds
    assert list(ds.status.values) == ["ok", "ok"]
    assert list(ds.name.values) == ["restitution=0.5_steps=1000", "restitution=0.9_steps=2000"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["granxr-sweep.nc", *ds.name.values]
    assert ds.restitution.dtype.kind == "f" and ds.steps.dtype.kind == "i"
    assert list(tree["final"].ds.step.values) == [1000.0, 2000.0]


@pytest.mark.liggghts
def test_an_exception_in_analyze_keeps_the_sweep_and_is_recorded_for_its_run(tmp_path):
    def analyze(result):
        if "0.9" in result.workdir.name:
            raise ZeroDivisionError("no grains in the region")
        return {"atoms": float(result.log.Atoms[-1])}

    params = {RESTITUTION: [0.5, 0.9]}
    with pytest.warns(RuntimeWarning, match="restitution=0.9.*ZeroDivisionError"):
        tree = sweep(example_scene(), params, root=tmp_path, analyze=analyze, progress=False)
    ds = tree.ds
    assert list(ds.status.values) == ["ok", "ok"]  # the runs themselves are fine
    assert list(ds.analysis_error.values) == ["", "ZeroDivisionError: no grains in the region"]
    atoms = tree["final"].ds.atoms.values
    assert atoms[0] == 50.0 and np.isnan(atoms[1])
    # errors="raise": the analysis error joins the group, the tree is still there (cached runs)
    with pytest.warns(RuntimeWarning), pytest.raises(ExceptionGroup) as info:
        sweep(example_scene(), params, root=tmp_path, analyze=analyze, errors="raise",
              progress=False)  # fmt: skip
    assert [type(e) for e in info.value.exceptions] == [ZeroDivisionError]
    assert "restitution=0.9" in info.value.exceptions[0].__notes__[-1]
    assert list(info.value.result.ds.status.values) == ["cached", "cached"]


# --------------------------------------------------------------------------- -partition faults


def _loose_files(root: Path) -> list[str]:
    """Files in a sweep root other than the run folders, the partition decks/outputs and
    the saved result tree."""
    files = [p.name for p in root.iterdir() if p.is_file() and p.name != "granxr-sweep.nc"]
    return sorted(n for n in files if not n.startswith("in.granxr-partition-") or ".screen" in n)


@pytest.mark.liggghts
def test_a_partition_error_is_the_runs_own_error_line(tmp_path):
    # LIGGGHTS refuses `thermo 1000000000000` in the second partition. The first runs long
    # enough (~1.5 s) that Open MPI's abort nearly always reaches it before its last step;
    # with the example's 3000 steps (~0.1 s) it once finished first in CI, and was rightly
    # "ok": either outcome must be reported as it happened
    steps = {"stages[0].steps": [40_000]}
    tree = sweep(example_scene(), {"thermo_every": [100, 10**12], **steps}, partition=True,
                 workers=2, root=tmp_path, progress=False)  # fmt: skip
    ds = tree.ds
    good, bad = (tmp_path / n for n in ds.name.values)
    assert ds.status.values[1] == "failed"
    refused = "ERROR: Illegal thermo command (./src/output.cpp:705)"
    assert ds.error.values[1] == f"LIGGGHTS failed in {bad}: {refused}"
    assert ds.returncode.values[1] != 0 and not (bad / MARKER).exists()
    if ds.status.values[0] == "failed":
        # the other partition was stopped by Open MPI's abort before its last step: it says why
        assert ds.error.values[0].startswith(
            f"the partition job was aborted by run {bad.name!r}: ERROR: Illegal thermo command"
        )
        assert ds.returncode.values[0] != 0 and not (good / MARKER).exists()
    else:  # it finished before the abort reached it (rare with these steps): a complete run
        assert ds.status.values[0] == "ok" and ds.error.values[0] == ""
        assert (good / MARKER).exists()
    assert all("exit status" not in e for e in ds.error.values)
    # each partition's screen is its run's liggghts.out; nothing else is left in the root
    assert refused in (bad / "liggghts.out").read_text(errors="replace")  # LIGGGHTS adds junk
    assert "Processor partition = 0" in (good / "liggghts.out").read_text(errors="replace")
    assert _loose_files(tmp_path) == []
    # fixed, the resumed sweep reruns both
    tree = sweep(example_scene(), {"thermo_every": [100, 200], **steps}, partition=True,
                 workers=2, root=tmp_path, progress=False)  # fmt: skip
    assert list(tree.ds.status.values) == ["ok", "ok"]
    assert _loose_files(tmp_path) == []


@pytest.mark.liggghts
def test_a_partition_that_finished_is_not_marked_as_timed_out(tmp_path):
    params = {"stages[0].steps": [1000, 5_000_000]}
    tree = sweep(example_scene(), params, partition=True, workers=2, root=tmp_path, timeout=8,
                 progress=False)  # fmt: skip
    ds = tree.ds
    assert list(ds.status.values) == ["ok", "timeout"]
    assert (tmp_path / "steps=1000" / MARKER).exists()
    assert not (tmp_path / "steps=5000000" / MARKER).exists()
    assert "ran longer than 8 s" in ds.error.values[1]
    assert tree["final"].ds.step.values[0] == 1000.0
    assert _loose_files(tmp_path) == []
