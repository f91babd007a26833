"""Sweep faults and deck security not covered by ``test_sim_*.py``.

``test_sim_sweep.py`` already kills one run of a sweep with SIGKILL next to a failing deck
(both reported with their logs, resume reruns only those two) and kills the sweep process
itself (no finished run lost, no LIGGGHTS left running); ``test_sim_deck.py`` refuses injected
scene values. Here: sweep *parameter values* that would inject commands are refused before any
run directory exists; a damaged completion marker makes a run rerun, never count as done; and,
with LIGGGHTS, the dump of a run killed with its sweep opens with exactly its complete frames,
and the resumed run writes a whole new one.
"""

from __future__ import annotations

import json
import math
import signal
import subprocess
import sys
import time
import warnings
from pathlib import Path

import numpy as np
import pytest

import granxr
from granxr.errors import SceneError
from granxr.io.dump.index import TruncatedFrameWarning
from granxr.simulation import sweep
from granxr.simulation.distributions import Lognormal
from granxr.simulation.runner import MARKER, deck_digest, is_complete
from granxr.simulation.scene import example_scene


@pytest.mark.parametrize(
    ("path", "value"),
    [
        ("species[0].name", "ok\nshell touch pwned"),
        ("species[0].name", "python"),
        ("name", "a\ninclude other.in"),
        ("stages[0].name", "a&b"),
        ("species[0].material.restitution", "0.5 & shell ls"),
        ("species[0].material.restitution", float("nan")),
        ("stages[0].steps", "100\nshell ls"),
        ("dt", "1e-5 ${x}"),
        ("dt", float("inf")),
        ("seed", "1 # comment"),
        ("boundary", "f f f\nshell ls"),
        ("species[0].__class__", 1),
        ("species[0].material.__dict__", 1),
    ],
)
def test_sweep_values_that_could_inject_are_refused_before_any_run(tmp_path, path, value):
    root = tmp_path / "runs"
    with pytest.raises(SceneError):
        sweep(example_scene(), {path: [value]}, root=root, progress=False)
    assert not root.exists() or not any(root.iterdir()), "a run directory was made"


@pytest.mark.parametrize(("mu", "sigma"), [(1000.0, 1.0), (-1000.0, 1.0), (0.0, 400.0)])
def test_a_lognormal_radius_out_of_float_range_is_a_scene_error(tmp_path, mu, sigma):
    with pytest.raises(SceneError, match="finite and > 0"):
        Lognormal(mu, sigma)
    root = tmp_path / "runs"
    value = {"kind": "lognormal", "mu": mu, "sigma": sigma}
    with pytest.raises(SceneError, match="Lognormal"):
        sweep(example_scene(), {"species[0].radius": [value]}, root=root, progress=False)
    assert not root.exists() or not any(root.iterdir()), "a run directory was made"


@pytest.mark.parametrize(
    "marker",
    [
        b"",
        b"\x00garbage\xff",
        b"[1, 2]",
        b'{"status": "failed"}',
        b'{"status": "ok", "deck_sha256": "0"}',
        b'{"status": "ok"',
    ],
)
def test_a_damaged_completion_marker_never_counts_as_done(tmp_path, marker):
    deck = example_scene().to_deck()
    (tmp_path / MARKER).write_bytes(marker)
    assert not is_complete(tmp_path, deck)
    good = {"status": "ok", "deck_sha256": deck_digest(deck)}
    (tmp_path / MARKER).write_text(json.dumps(good))
    assert is_complete(tmp_path, deck)
    assert not is_complete(tmp_path, deck + "\n# edited by hand\n")


SWEEP = """
import sys
from granxr.simulation.scene import example_scene
from granxr.simulation import sweep
sweep(example_scene(), {"stages[0].steps": [2000, 80000]}, workers=1, root=sys.argv[1],
      progress=False)
"""
EVERY = 500  # dump interval of the example scene


def _frames_on_disk(path: Path) -> int:
    try:
        return path.read_bytes().count(b"ITEM: TIMESTEP")
    except OSError:
        return 0


@pytest.mark.liggghts
@pytest.mark.timeout(120)
def test_the_dump_of_a_run_killed_with_its_sweep_opens_and_resume_rewrites_it(tmp_path):
    root = tmp_path / "runs"
    proc = subprocess.Popen([sys.executable, "-c", SWEEP, str(root)])
    long_dump = root / "steps=80000" / "post" / "particles_fill.dump"
    deadline = time.monotonic() + 90
    while time.monotonic() < deadline and _frames_on_disk(long_dump) < 10:
        time.sleep(0.02)
    proc.send_signal(signal.SIGKILL)  # the sweep dies mid-run; LIGGGHTS dies with it
    proc.wait()
    time.sleep(0.3)
    assert (root / "steps=2000" / MARKER).exists()
    assert not (root / "steps=80000" / MARKER).exists()

    # the killed run's dump: its complete frames, in order, with a warning if one was cut
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        partial = granxr.open_trajectory(long_dump, dt=1e-5).load()
    assert {w.category for w in caught} <= {TruncatedFrameWarning}
    n = partial.sizes["frame"]
    assert 10 <= n < 80000 // EVERY + 1
    np.testing.assert_array_equal(partial.timestep.values, np.arange(n) * EVERY)
    present = ~np.isnan(partial.x.values)
    assert np.array_equal(present.sum(axis=1), partial.natoms.values)
    assert np.isfinite(partial.vx.values[present]).all()
    stamp = (root / "steps=2000" / MARKER).stat().st_mtime_ns

    tree = sweep(example_scene(), {"stages[0].steps": [2000, 80000]}, workers=1, root=root,
                 progress=False)  # fmt: skip
    assert list(tree.ds.status.values) == ["cached", "ok"]
    assert (root / "steps=2000" / MARKER).stat().st_mtime_ns == stamp
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # a whole file: no truncated frame
        full = granxr.open_trajectory(long_dump, dt=1e-5)
    assert full.sizes["frame"] == 80000 // EVERY + 1
    # the rerun repeats the killed run's frames exactly (same deck, same seeds)
    same = full.x.isel(frame=slice(0, n - 1)).sel(particle=partial.particle)
    np.testing.assert_array_equal(same.values, partial.x.isel(frame=slice(0, n - 1)).values)
    assert math.isfinite(float(tree["final"].ds.KinEng.values[1]))
