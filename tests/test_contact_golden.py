"""Validation A: replay the golden LIGGGHTS 3.8 per-step traces (two-sphere head-on collisions)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from granxr.simulation.contact import Hertz, Hooke, collide

GOLDEN = Path(__file__).parent / "data" / "golden"
META = json.loads((GOLDEN / "meta.json").read_text())


def read_dump(path: Path) -> np.ndarray:
    """(step, atom, [id, x, vx, fx]) from the two-atom dumps written by in.collide."""
    lines = path.read_text().splitlines()
    steps = []
    for i, line in enumerate(lines):
        if line.startswith("ITEM: ATOMS"):
            steps.append([[float(v) for v in lines[i + k].split()] for k in (1, 2)])
    return np.array(steps)


def case_id(m):
    return f"{m['model']}-e{m['e_in']}-limit{m['limit']}"


@pytest.fixture(params=META, ids=case_id)
def golden(request):
    m = request.param
    tag = f"{m['model']}_{m['limit']}_E1e+08_e{m['e_in']}_N{m['N']}_p{m['phi']}"
    trace = read_dump(GOLDEN / f"{tag}.dump")
    cls = Hooke if m["model"] == "hooke" else Hertz
    model = cls(
        radius=1e-3,
        youngs_modulus=m["E"],
        poisson_ratio=0.3,
        density=2500.0,
        restitution=m["e_in"],
        friction=0.5,
        characteristic_velocity=1.0,
        limit_force=m["limit"] == "on",
        tangential="history",
    )
    x0 = trace[0, 1, 1]  # atom 2 starts at +x0, atom 1 at -x0 (deck in.collide)
    out = collide(model, 1.0, dt=m["dt"], gap=2.0 * x0 - 2e-3, record=True)
    return m, trace, out


def test_per_step_velocity_matches_liggghts(golden):
    m, trace, out = golden
    # body i sits at +x: LIGGGHTS atom 2; body j is atom 1
    v_i = out.v_i.sel(spatial="x").values
    v_j = out.v_j.sel(spatial="x").values
    n = len(v_i)
    assert n >= m["nsteps_contact"] + 3  # the whole contact is covered
    v0 = 1.0
    assert np.max(np.abs(v_i - trace[:n, 1, 2])) / v0 <= 1e-13
    assert np.max(np.abs(v_j - trace[:n, 0, 2])) / v0 <= 1e-13
    # after the recorded series the particles fly freely: LIGGGHTS' last step equals ours
    assert abs(v_i[-1] - trace[-1, 1, 2]) / v0 <= 1e-13


def test_per_step_force_matches_liggghts(golden):
    m, trace, out = golden
    f = out.normal_force.values
    n = len(f)
    f_max = np.max(np.abs(trace[:, 1, 3]))
    assert np.max(np.abs(f - trace[:n, 1, 3])) <= 1e-12 * f_max


def test_final_restitution_and_outcomes(golden):
    m, _, out = golden
    assert float(out.restitution) == pytest.approx(m["e"], abs=1e-12)
    # meta counts the steps with a non-zero force (fewer than overlapping ones with limitForce)
    assert int(np.count_nonzero(out.normal_force.values)) == m["nsteps_contact"]
    assert int(out.contact_steps) >= m["nsteps_contact"]
    assert float(out.max_overlap) == pytest.approx(m["dmax"], rel=1e-12)
    assert float(out.max_force) == pytest.approx(m["Fmax"], rel=1e-12)
    assert float(out.energy_ratio) == pytest.approx(m["KEratio"], rel=1e-12)
    assert float(out.steps_per_contact) == pytest.approx(m["N"], rel=1e-9)


def test_phase_reproduces_golden_onset(golden):
    # phase = 0.25 puts the first overlap at 0.75 v0 dt, as in the golden runs
    m, _, _ = golden
    cls = Hooke if m["model"] == "hooke" else Hertz
    model = cls(
        radius=1e-3,
        youngs_modulus=m["E"],
        restitution=m["e_in"],
        characteristic_velocity=1.0,
        limit_force=m["limit"] == "on",
    )
    out = collide(model, 1.0, steps_per_contact=m["N"], phase=m["phi"], record=True)
    assert float(out.dt) == pytest.approx(m["dt"], rel=1e-9)
    first = out.overlap.values[out.overlap.values > 0][0]
    assert first / (1.0 * m["dt"]) == pytest.approx(m["first_overlap_frac"], abs=1e-9)
    assert float(out.restitution) == pytest.approx(m["e"], abs=1e-9)
