"""Time-step advice: Hertz contact time with the reduced mass, Rayleigh time, steps table."""

from __future__ import annotations

from types import SimpleNamespace

import pytest

from granxr.errors import ContactModelError
from granxr.simulation import recommend_timestep
from granxr.simulation.timestep import steps_for_accuracy


def material(E=1e8):
    return SimpleNamespace(
        youngs_modulus=E,
        poisson_ratio=0.3,
        density=2500.0,
        restitution=0.5,
        characteristic_velocity=1.0,
    )


@pytest.mark.parametrize(
    ("E", "t_c", "t_r"),
    [(1e7, 2.039170e-4, 8.6540e-5), (1e8, 8.118081e-5, 2.7366e-5), (1e9, 3.231866e-5, 8.6540e-6)],
)
def test_reference_table(E, t_c, t_r):
    # R = 1 mm pair at 1 m/s relative speed (v_max = 0.5 per particle)
    dt, rep = recommend_timestep(material(E), 1e-3, 0.5)
    assert rep["contact_time"] == pytest.approx(t_c, rel=2e-6)
    assert rep["rayleigh_time"] == pytest.approx(t_r, rel=1e-4)
    assert dt == pytest.approx(t_c / rep["steps_per_contact"])
    assert rep["fraction_rayleigh"] == pytest.approx(dt / rep["rayleigh_time"])


def test_smallest_species_and_pair_limit():
    _, one = recommend_timestep(material(), 1e-3, 0.5)
    _, two = recommend_timestep([material()], [1e-3, 2e-4], 0.5)
    assert two["contact_time"] < one["contact_time"]
    assert two["limiting_pair"] == ((0, 1), (0, 1))


def test_accuracy_and_integrator_change_steps():
    n = [steps_for_accuracy(a, model="hooke") for a in (1e-2, 1e-3, 1e-4)]
    assert n[0] < n[1] < n[2]
    assert steps_for_accuracy(1e-3, model="hooke", integrator="predicted") < n[1] / 3
    assert steps_for_accuracy(1e-5, model="hertz") > steps_for_accuracy(1e-4, model="hertz")
    assert steps_for_accuracy(1.0) == 5.0  # never below 5 steps per contact


def test_large_overlap_warns():
    with pytest.warns(UserWarning, match="overlap"):
        recommend_timestep(material(), 1e-3, 50.0)


def test_bad_input():
    with pytest.raises(ContactModelError, match="v_max"):
        recommend_timestep(material(), 1e-3, -1.0)
    with pytest.raises(ContactModelError, match="unknown model"):
        recommend_timestep(material(), 1e-3, 1.0, model="magic")
    with pytest.raises(ContactModelError, match="integrator"):
        recommend_timestep(material(), 1e-3, 1.0, integrator="gear9")


def test_check_timestep_guard_and_liggghts_numbers():
    import json
    from pathlib import Path

    from granxr.simulation.timestep import check_timestep

    meta = json.loads((Path(__file__).parent / "data" / "golden" / "meta.json").read_text())
    for m in meta:
        # LIGGGHTS evaluates its check at the last step: relative speed e * v0, so v_max = e/2
        rep = check_timestep(m["dt"], material(m["E"]), 1e-3, m["e"] / 2.0, min_steps=10)
        assert rep["fraction_rayleigh"] == pytest.approx(m["liggghts_frac_rayleigh"], rel=1e-6)
        assert rep["liggghts_fraction_hertz"] == pytest.approx(m["liggghts_frac_hertz"], rel=1e-6)
        # ours, with the reduced mass, is 2^0.4 larger (at the same speed, up to 2.87/2.868)
        true_frac = m["dt"] / rep["contact_time"]
        assert true_frac / rep["liggghts_fraction_hertz"] == pytest.approx(
            2**0.4 * 2.87 / 2.8682657, rel=1e-6
        )
    dt_ok = recommend_timestep(material(), 1e-3, 0.5)[1]["contact_time"] / 25
    assert check_timestep(dt_ok, material(), 1e-3, 0.5)["ok"]
    with pytest.warns(UserWarning, match="steps per contact"):
        rep = check_timestep(dt_ok * 2, material(), 1e-3, 0.5)
    assert not rep["ok"] and rep["steps_per_contact"] == pytest.approx(12.5)
