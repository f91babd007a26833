"""A sweep takes up a killed run from its last restart file, not from step 0 (issue 15,
item 1): the sweep process is killed (SIGKILL, LIGGGHTS dies with it) while its long run
is past a restart file; ``sweep(resume=True)`` then resumes that run through
:func:`~granxr.simulation.restart.resume_run` and records the step it resumed from."""

from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from granxr.io.log import read_log
from granxr.simulation import run, sweep
from granxr.simulation.restart import open_run, resume_state
from granxr.simulation.runner import MARKER, PARTS
from granxr.simulation.scene import Output, Stage, example_scene

OUT = (Output("particles", 500, columns=("id", "x", "y", "z", "vx", "vy", "vz")),)
LONG = 18000


def scene():
    """fill (insert, 1000 steps), a (1000), b (swept): a restart file at every stage end."""
    return example_scene(restart_at_stage_ends=True, stages=(
        Stage("insert", 1000, outputs=OUT, name="fill"),
        Stage("run", 1000, outputs=OUT, name="a"),
        Stage("run", 1000, outputs=OUT, name="b"),
    ))  # fmt: skip


SWEEP = f"""
import sys
sys.path.insert(0, {str(Path(__file__).parent)!r})
from test_sim_sweep_resume import scene
from granxr.simulation import sweep
sweep(scene(), {{"stages[2].steps": [1000, {LONG}]}}, workers=1, root=sys.argv[1],
      progress=False)
"""


_THERMO_ROW = re.compile(rb"^\s*(\d+)\s+\d+\s+\S+\s+\S+\s*$", re.MULTILINE)


def _logged_step(log: Path) -> int:
    """The last thermo step in a run's log so far (LIGGGHTS writes it in blocks)."""
    try:
        rows = _THERMO_ROW.findall(log.read_bytes())
    except OSError:
        return -1
    return int(rows[-1]) if rows else -1


@pytest.mark.liggghts
@pytest.mark.timeout(120)
def test_a_killed_sweep_run_resumes_from_its_last_restart(tmp_path):
    root = tmp_path / "runs"
    long = root / f"steps={LONG}"
    proc = subprocess.Popen([sys.executable, "-c", SWEEP, str(root)])
    try:
        deadline = time.monotonic() + 90
        # killed in stage b, once its log is past the restart file at the end of a (2000)
        while time.monotonic() < deadline and _logged_step(long / "log.liggghts") < 2500:
            assert proc.poll() is None, "the sweep ended before it was killed"
            time.sleep(0.02)
        proc.send_signal(signal.SIGKILL)
        proc.wait()
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    time.sleep(0.3)
    assert (root / "steps=1000" / MARKER).exists()
    assert not (long / MARKER).exists(), "the long run was not killed"
    killed_at = _logged_step(long / "log.liggghts")
    assert 2500 <= killed_at < 2000 + LONG

    tree = sweep(scene(), {"stages[2].steps": [1000, LONG]}, workers=1, root=root,
                 progress=False)  # fmt: skip
    assert list(tree.ds.status.values) == ["cached", "ok"]
    assert tree.ds.resumed_from.values.tolist() == [-1, 2000]
    # the resumed part started at the restart step and ran the rest, no step 0 again
    log = read_log(long / "part-1" / "log.liggghts")
    assert int(log["step"].values[0]) == 2000 and int(log["step"].values[-1]) == 2000 + LONG
    assert "read_restart" in (long / "part-1" / "in.granxr").read_text()
    assert float(tree["final"].ds.step.values[1]) == 2000 + LONG
    # its trajectory and final state are those of one uninterrupted run
    ds = open_run(long)["particles"]
    full = scene().replace_path("stages[2].steps", LONG)
    ref = run(full, tmp_path / "ref", progress=False).open()["particles"]
    assert ds.timestep.values.tolist() == ref.timestep.values.tolist()
    for name in ("x", "z", "vz"):
        np.testing.assert_allclose(ds[name].values[-1], ref[name].values[-1], rtol=0, atol=1e-12)
    np.testing.assert_allclose(ds.z.values, ref.z.values, rtol=0, atol=1e-12)
    # open_sweep opens the resumed run whole too: its trajectory and its thermo rows
    from granxr.simulation.results import open_sweep

    opened = open_sweep(root)
    p = opened["particles"].ds.sel(steps=LONG)
    kept = p.timestep.values >= 0
    assert p.timestep.values[kept].tolist() == ref.timestep.values.tolist()
    np.testing.assert_allclose(p.z.values[kept][-1], ref.z.values[-1], rtol=0, atol=1e-12)
    ke = opened["log"].ds.KinEng.sel(steps=LONG).dropna("step")
    assert int(ke.step.min()) == 0 and int(ke.step.max()) == 2000 + LONG

    # once more: both cached, the resumed one still says where it resumed from
    again = sweep(scene(), {"stages[2].steps": [1000, LONG]}, workers=1, root=root,
                  progress=False)  # fmt: skip
    assert list(again.ds.status.values) == ["cached", "cached"]
    assert again.ds.resumed_from.values.tolist() == [-1, 2000]
    assert resume_state(long, full.to_deck(), nprocs=1) == ("cached", 2000)
    assert (long / PARTS).exists()


def test_resume_state_of_runs_that_cannot_resume(tmp_path):
    deck = scene().to_deck()
    assert resume_state(tmp_path / "never", deck) is None  # nothing there
    (tmp_path / "other").mkdir()
    (tmp_path / "other" / "in.granxr").write_text(deck + "# another\n")
    assert resume_state(tmp_path / "other", deck) is None  # another deck
    (tmp_path / "noscene").mkdir()
    (tmp_path / "noscene" / "in.granxr").write_text(deck)
    assert resume_state(tmp_path / "noscene", deck) is None  # no scene.toml, no restarts


# LIGGGHTS writes its log in blocks of about 4 kB: with a thermo row every 20 steps a block
# holds about 1000 steps, so a run of FINE steps in stage b is seen (and killed) partway.
# On an idle machine LIGGGHTS runs these 50 grains at ~150 steps per ms, and the killer sees
# a log past 2500 only some 1000 steps (or, for two partitions, the slower one's) later:
# FINE is long enough that the run is still going when it is killed
FINE = 32000


def fine_scene():
    """:func:`scene` with a thermo row every 20 steps."""
    return scene().replace(thermo_every=20)


# the partition backend: two runs in one LIGGGHTS job (-partition 2x1), a third queued
SHORT, PLONG = 1000, FINE
PARTITION = {"stages[2].steps": [SHORT, PLONG, PLONG], "seed": [1, 1, 2]}
PARTITION_SWEEP = f"""
import sys
sys.path.insert(0, {str(Path(__file__).parent)!r})
from test_sim_sweep_resume import PARTITION, fine_scene
from granxr.simulation import sweep
sweep(fine_scene(), PARTITION, mode="zip", workers=2, partition=True, root=sys.argv[1],
      progress=False)
"""


def _descendants(pid: int) -> list[int]:
    """``pid`` and every process below it (Linux /proc)."""
    parent = {}
    for entry in Path("/proc").iterdir():
        try:
            stat = (entry / "stat").read_bytes().rsplit(b")", 1)[1].split()
            parent[int(entry.name)] = int(stat[1])
        except (OSError, ValueError, IndexError):
            continue
    family, grew = {pid}, True
    while grew:
        more = {p for p, pp in parent.items() if pp in family} - family
        family |= more
        grew = bool(more)
    return sorted(family)


def _kill_all(pid: int) -> None:
    """What a crash of the node does: the sweep and every process it started, stopped at
    once (none can react) and then killed."""
    family = _descendants(pid)
    for sig in (signal.SIGSTOP, signal.SIGKILL):
        for p in family:
            try:
                os.kill(p, sig)
            except ProcessLookupError:
                pass


def _job_decks(root: Path) -> dict[str, int]:
    """The partition job decks in a sweep root (``in.granxr-partition-<first run>``), with
    their modification times."""
    return {p.name: p.stat().st_mtime_ns for p in sorted(root.glob("in.granxr-partition-*"))
            if (root / p.name.removeprefix("in.granxr-partition-")).is_dir()}  # fmt: skip


def _frames(result):
    return {"frames": result.open()["particles"].sizes["frame"],
            "rows": result.log.sizes["step"], "inserted": result.inserted,
            "lost": result.lost, "first_atoms_step": int(result.atoms.step[0])}  # fmt: skip


@pytest.mark.liggghts
@pytest.mark.timeout(120)
def test_partition_sweep_resumes_killed_runs_outside_the_merged_job(tmp_path):
    root = tmp_path / "runs"
    short, long, fresh = (
        root / f"steps={n}_seed={s}"
        for n, s in zip(PARTITION["stages[2].steps"], PARTITION["seed"], strict=True)
    )
    proc = subprocess.Popen([sys.executable, "-c", PARTITION_SWEEP, str(root)])
    try:
        deadline = time.monotonic() + 90
        # both partitions of the first job past the restart file at the end of a (2000)
        while (
            time.monotonic() < deadline
            and min(_logged_step(short / "log.liggghts"), _logged_step(long / "log.liggghts"))
            < 2500
        ):
            assert proc.poll() is None, "the sweep ended before it was killed"
            time.sleep(0.02)
        _kill_all(proc.pid)
        proc.wait()
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    killed_at = _logged_step(long / "log.liggghts")
    assert 2500 <= killed_at < 2000 + PLONG, "the long run was not killed partway"
    assert not (fresh / "log.liggghts").exists()  # the queued run never started
    time.sleep(0.5)
    assert _logged_step(long / "log.liggghts") == killed_at  # nothing runs on
    jobs = _job_decks(root)
    assert list(jobs) == [f"in.granxr-partition-{short.name}"]  # the killed job's deck

    tree = sweep(fine_scene(), PARTITION, mode="zip", workers=2, partition=True, root=root,
                 analyze=_frames, progress=False)  # fmt: skip
    assert list(tree.ds.status.values) == ["ok", "ok", "ok"]
    assert tree.ds.resumed_from.values.tolist() == [2000, 2000, -1]
    for d, n in ((short, SHORT), (long, PLONG)):  # resumed alone, from the restart file
        log = read_log(d / "part-1" / "log.liggghts")
        assert int(log["step"].values[0]) == 2000 and int(log["step"].values[-1]) == 2000 + n
        assert "read_restart" in (d / "part-1" / "in.granxr").read_text()
    # the run that never started ran in a partition job of its own, from step 0; the
    # killed job was not run again
    after, new = _job_decks(root), f"in.granxr-partition-{fresh.name}"
    assert new in after and after == {**jobs, new: after[new]}
    assert "read_restart" not in (root / new).read_text()
    assert int(read_log(fresh / "log.liggghts")["step"].values[0]) == 0
    assert not (fresh / PARTS).exists()
    # analyze sees the resumed run whole: the frames and thermo rows of an uninterrupted run
    final = tree["final"].ds
    assert final.frames.values.tolist() == [(2000 + n) / 500 + 1 for n in (SHORT, PLONG, PLONG)]
    assert final.rows.values[1] == final.rows.values[2]
    # and counts it whole: the 50 grains the run inserted before it was killed, from step 0
    assert final.inserted.values.tolist() == [50, 50, 50] and final.lost.values.tolist() == [0] * 3
    assert final.first_atoms_step.values.tolist() == [0, 0, 0]
    np.testing.assert_array_equal(
        open_run(long)["particles"].timestep.values,
        open_run(fresh)["particles"].timestep.values,
    )
