"""Oblique collisions against LIGGGHTS 3.8: tangential history, torques and spins, step by step.

Stored traces (``tests/data/golden/oblique_*.dump`` from ``in.oblique``) always run; the same
deck is also run live when LIGGGHTS is installed.
"""

from __future__ import annotations

import json
import math
import os
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

from granxr.simulation.contact import Hertz, Hooke, collide

GOLDEN = Path(__file__).parent / "data" / "golden"
META = json.loads((GOLDEN / "meta_oblique.json").read_text())


def read_dump(path: Path) -> np.ndarray:
    """(step, atom, [id, x, y, vx, vy, omegaz, fx, fy])."""
    lines = path.read_text().splitlines()
    natoms = int(lines[lines.index("ITEM: NUMBER OF ATOMS") + 1])
    return np.array(
        [
            [[float(v) for v in lines[i + k].split()] for k in range(1, natoms + 1)]
            for i, line in enumerate(lines)
            if line.startswith("ITEM: ATOMS")
        ]
    )


def replay(m):
    cls = Hertz if m["model"] == "hertz" else Hooke
    model = cls(
        radius=1e-3,
        youngs_modulus=1e8,
        poisson_ratio=0.3,
        density=2500.0,
        restitution=m["e_in"],
        friction=m["friction"],
        characteristic_velocity=1.0,
    )
    v0 = math.hypot(m["v_n"], m["v_t"])
    return collide(
        model,
        v0,
        angle=math.atan2(m["v_t"], m["v_n"]),
        dt=m["dt"],
        gap=2 * m["x0"] - 2e-3,
        record=True,
    )


def compare(out, trace):
    n = min(out.sizes["step"], len(trace))
    assert n > 30  # the whole contact
    v_i, v_j = out.v_i.values[:n], out.v_j.values[:n]
    w_max = np.max(np.abs(trace[:, :, 5]))
    assert w_max > 10.0  # the contact spun the spheres up
    # body i is LIGGGHTS atom 2 (at +x), body j atom 1
    np.testing.assert_allclose(v_i[:, 0], trace[:n, 1, 3], rtol=0, atol=1e-13)
    np.testing.assert_allclose(v_i[:, 1], trace[:n, 1, 4], rtol=0, atol=1e-13)
    np.testing.assert_allclose(v_j[:, 1], trace[:n, 0, 4], rtol=0, atol=1e-13)
    np.testing.assert_allclose(out.omega_i.values[:n], trace[:n, 1, 5], rtol=0, atol=1e-13 * w_max)
    np.testing.assert_allclose(out.omega_j.values[:n], trace[:n, 0, 5], rtol=0, atol=1e-13 * w_max)
    # after the contact both fly freely: the last LIGGGHTS step equals our final state
    np.testing.assert_allclose(out.v_i.values[-1, :2], trace[-1, 1, 3:5], rtol=0, atol=1e-13)


@pytest.mark.parametrize("m", META, ids=[m["tag"] for m in META])
def test_oblique_trace_replay(m):
    compare(replay(m), read_dump(GOLDEN / f"{m['tag']}.dump"))


@pytest.mark.liggghts
def test_oblique_live_liggghts(tmp_path):
    m = META[1]  # Hooke, sliding (mu = 0.05): the Coulomb cap is active
    shutil.copy(GOLDEN / "in.oblique", tmp_path / "in.oblique")
    args = {
        "e": m["e_in"],
        "mu": m["friction"],
        "model": m["model"],
        "dt": repr(m["dt"]),
        "x0": m["x0"],
        "vt1": -m["v_t"] / 2,
        "vt2": m["v_t"] / 2,
        "n": m["steps"],
    }
    cmd = ["liggghts", "-in", "in.oblique", "-log", "log.oblique", "-screen", "none"]
    for key, value in args.items():
        cmd += ["-var", key, str(value)]
    env = {**os.environ, "OMPI_ALLOW_RUN_AS_ROOT": "1", "OMPI_ALLOW_RUN_AS_ROOT_CONFIRM": "1"}
    subprocess.run(
        cmd,
        cwd=tmp_path,
        check=True,
        timeout=120,
        env=env,
        stdin=subprocess.DEVNULL,
        capture_output=True,
    )
    compare(replay(m), read_dump(tmp_path / "out.dump"))


SUB = json.loads((GOLDEN / "meta_submodels.json").read_text())


def replay_submodel(m):
    cls = Hertz if m["model"] == "hertz" else Hooke
    model = cls(
        radius=m["radius"],
        other_radius=m["other_radius"],
        youngs_modulus=1e8,
        poisson_ratio=0.3,
        density=2500.0,
        restitution=m["e"],
        friction=m["mu"],
        characteristic_velocity=1.0,
        rolling_friction=m["mur"],
        rolling_damping=m["etar"],
        cohesion_energy_density=m["ced"],
        rolling=None if m["rolling"] == "off" else m["rolling"],
        cohesion=None if m["cohesion"] == "off" else m["cohesion"],
    )
    if m["wall"]:
        gap = m["x0"] - m["radius"]
    else:  # atom 1 (radius other_radius) at -x0, atom 2 (radius) at +x2
        gap = m["x2"] + m["x0"] - m["radius"] - m["other_radius"]
    v0 = math.hypot(m["v_n"], m["v_t"])
    return collide(
        model,
        v0,
        angle=math.atan2(m["v_t"], m["v_n"]),
        dt=m["dt"],
        gap=gap,
        record=True,
        wall=m["wall"],
    )


@pytest.mark.parametrize("m", SUB, ids=[m["tag"] for m in SUB])
def test_rolling_and_cohesion_trace_replay(m):
    # rolling resistance (EPSD, EPSD2, CDT) and cohesion (SJKR, SJKR2) for walls and for
    # unequal spheres, whose spins differ so that the relative rotation is not zero
    out = replay_submodel(m)
    trace = read_dump(GOLDEN / f"{m['tag']}.dump")
    n = min(out.sizes["step"], len(trace))
    assert n > 30
    w_max = np.max(np.abs(trace[:, :, 5]))
    assert w_max > 10.0
    if m["wall"]:
        np.testing.assert_allclose(out.v_i.values[:n, :2], trace[:n, 0, 3:5], rtol=0, atol=1e-13)
        np.testing.assert_allclose(
            out.omega_i.values[:n], trace[:n, 0, 5], rtol=0, atol=1e-13 * w_max
        )
    else:  # unequal masses: compare the relative velocity and both spins
        v_rel = out.v_i.values[:n, :2] - out.v_j.values[:n, :2]
        np.testing.assert_allclose(v_rel, trace[:n, 1, 3:5] - trace[:n, 0, 3:5], rtol=0, atol=2e-12)
        np.testing.assert_allclose(
            out.omega_i.values[:n], trace[:n, 1, 5], rtol=0, atol=1e-12 * w_max
        )
        np.testing.assert_allclose(
            out.omega_j.values[:n], trace[:n, 0, 5], rtol=0, atol=1e-12 * w_max
        )
