"""A sweep takes up a killed run from its last restart file, not from step 0 (issue 15,
item 1): the sweep process is killed (SIGKILL, LIGGGHTS dies with it) while its long run
is past a restart file; ``sweep(resume=True)`` then resumes that run through
:func:`~granxr.simulation.restart.resume_run` and records the step it resumed from."""

from __future__ import annotations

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
