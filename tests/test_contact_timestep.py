"""Time-step advice: Hertz contact time with the reduced mass, Rayleigh time, steps table."""

from __future__ import annotations

from types import SimpleNamespace

import pytest

from granxr.errors import ContactModelError
from granxr.simulation import recommend_timestep
from granxr.simulation.contact import Hertz, Hooke, collide
from granxr.simulation.contact.phases import onset_phases, phase_errors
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
    # the predicted-velocity scheme pays at strong damping (its band error near phase 1
    # keeps it close to LIGGGHTS' scheme at e = 0.5 once measured over the whole phase)
    low = steps_for_accuracy(1e-3, model="hooke", restitution=0.1)
    assert steps_for_accuracy(1e-3, model="hooke", integrator="predicted", restitution=0.1) < (
        low / 2
    )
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


# ------------------------------------------- the advice against collide, over the onset phase
BASE = dict(
    radius=1e-3,
    youngs_modulus=1e8,
    poisson_ratio=0.3,
    density=2500.0,
    characteristic_velocity=1.0,
    tangential=None,
)


def measured_error(model_cls, e, v0, dt, wall, error):
    """RMS or worst-phase restitution error of collide at this dt (the library's quadrature)."""
    phase, weight = onset_phases()
    out = collide(model_cls(restitution=e, **BASE), v0, dt=dt, phase=phase, wall=wall)
    return float(phase_errors(out.restitution, e, weight)[error])


@pytest.mark.parametrize("model_cls", [Hooke, Hertz])
@pytest.mark.parametrize("e", [0.1, 0.5, 0.9])
@pytest.mark.parametrize(
    ("error", "accuracy"), [("rms", 1e-3), ("worst", 1e-2), ("worst", 10**-2.5), ("worst", 1e-3)]
)
def test_advice_meets_the_accuracy_for_pairs_and_walls(model_cls, e, error, accuracy):
    # worst phase at 1e-2 for Hertz at e = 0.9 needs ~10 steps per contact: the error is a
    # sawtooth in N (teeth just below whole steps per contact), which the table's ladder
    # resolves below 30 steps (a 1.06 ladder advised 8.9 steps, with an error of 1.2e-2)
    mat = material()
    mat.restitution = e
    v_max = 0.5
    dt, rep = recommend_timestep(mat, 1e-3, v_max, accuracy=accuracy, model=model_cls.name,
                                 error=error)  # fmt: skip
    assert rep["restitution"] == e and rep["error"] == error
    assert rep["limiting_pair"] == ((0, 0), (0, 0))  # the pair (at 2 v_max) is the shortest
    # the pair at the advised dt: at most the accuracy, and not absurdly below it
    pair = measured_error(model_cls, e, 2 * v_max, dt, False, error)
    assert accuracy / 20 <= pair <= accuracy, pair
    # the particle on a wall of its own material (R* = r, m* = m, at v_max) lasts longer, so
    # it gets more steps at this dt; at its own advised steps it meets the accuracy as well
    wall = measured_error(model_cls, e, v_max, dt, True, error)
    assert accuracy / 20 <= wall <= accuracy, wall
    t_wall = rep["contact_times"][((0, 0), "wall")]
    n = steps_for_accuracy(accuracy, model=model_cls.name, restitution=e, error=error)
    own = measured_error(model_cls, e, v_max, t_wall / n, True, error)
    assert accuracy / 20 <= own <= accuracy, own


@pytest.mark.parametrize("e", [0.08, 0.25, 0.4, 0.8, 0.95])
def test_advice_between_the_measured_restitutions_is_conservative(e):
    # between table rows the larger neighbour is taken: still within the accuracy
    mat = material()
    mat.restitution = e
    dt, rep = recommend_timestep(mat, 1e-3, 0.5, accuracy=1e-3)
    err = measured_error(Hertz, e, 1.0, dt, False, "rms")
    assert 1e-3 / 20 <= err <= 1e-3, err


def test_restitution_changes_the_advice():
    n = {e: steps_for_accuracy(1e-3, model="hooke", restitution=e) for e in (0.1, 0.5, 0.9)}
    assert n[0.1] > n[0.5] > n[0.9]  # strong damping needs more steps (LIGGGHTS' scheme)
    assert steps_for_accuracy(1e-3, error="worst") > steps_for_accuracy(1e-3, error="rms")
    with pytest.raises(ContactModelError, match="0.05 < coefficientRestitution <= 1 required"):
        steps_for_accuracy(1e-3, restitution=0.03)
    with pytest.raises(ContactModelError, match="unknown error"):
        steps_for_accuracy(1e-3, error="max")
    # mixed species: the pair's restitution is the mean of the two materials' (as in the deck)
    soft, hard = material(), material()
    soft.restitution, hard.restitution = 0.1, 0.9
    _, rep = recommend_timestep([soft, hard], 1e-3, 0.5, walls=())
    assert rep["limiting_pair"] == ((0, 0), (0, 0)) and rep["restitution"] == 0.1
    _, mixed = recommend_timestep([hard, soft], 1e-3, 0.5, walls=())
    assert mixed["restitution"] == 0.1
    assert "at e = 0.1" in rep["criterion"]
