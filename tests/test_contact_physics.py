"""Validation B: converged collisions against closed forms (reference tolerances 1e-4)."""

from __future__ import annotations

import math

import numpy as np
import pytest
import xarray as xr

from granxr.errors import ContactModelError
from granxr.simulation.contact import JKR, Hertz, Hooke, ThorntonNing, collide
from granxr.simulation.contact import _physics as phys
from granxr.simulation.contact.kernels import jkr_contact_radius, jkr_force

BASE = dict(
    radius=1e-3, youngs_modulus=1e8, poisson_ratio=0.3, density=2500.0, characteristic_velocity=1.0
)
MASS = phys.sphere_mass(2500.0, 1e-3)


def test_hertz_elastic_closed_forms():
    m = Hertz(restitution=1.0, tangential=None, **BASE)
    c = m.effective()
    d_max = phys.hertz_max_overlap(c["E_eff"], c["R_eff"], c["m_eff"], 1.0)
    t_c = 2.8682657 * (c["m_eff"] ** 2 / (c["R_eff"] * c["E_eff"] ** 2 * 1.0)) ** 0.2
    f_max = phys.hertz_max_force(c["E_eff"], c["R_eff"], d_max)
    assert t_c == pytest.approx(8.118081e-5, rel=1e-6) and d_max == pytest.approx(
        2.758179e-5, rel=1e-6
    )
    ref = collide(m, 1.0, integrator="adaptive")
    vv = collide(m, 1.0, steps_per_contact=2000, phase=0.5)
    for out in (ref, vv):
        assert float(out.contact_time) == pytest.approx(t_c, rel=1e-4)
        assert float(out.max_overlap) == pytest.approx(d_max, rel=1e-4)
        assert float(out.max_force) == pytest.approx(f_max, rel=1e-4)
    # the adaptive reference conserves energy to < 1e-8
    assert abs(float(ref.restitution) - 1.0) < 1e-8


@pytest.mark.parametrize("e", [0.5, 0.7, 0.9])
def test_linear_spring_dashpot(e):
    m = Hooke(restitution=e, tangential=None, **BASE)
    c = m.constants()
    lsd = phys.lsd_outcomes(c["k_n"], c["gamma_n"], c["m_eff"], 1.0)
    assert float(c["k_n"]) == pytest.approx(6882.62, rel=1e-6)
    assert float(lsd["restitution"]) == pytest.approx(e, rel=1e-12)
    out = collide(m, 1.0, integrator="adaptive")
    assert float(out.restitution) == pytest.approx(e, abs=1e-4)
    assert float(out.contact_time) == pytest.approx(float(lsd["contact_time"]), rel=1e-4)
    assert float(out.max_overlap) == pytest.approx(float(lsd["max_overlap"]), rel=1e-4)
    vv = collide(m, 1.0, steps_per_contact=4000, phase=0.3)
    assert abs(float(vv.restitution) - e) < 2e-4
    # limitForce: Schwager-Poeschel force-zero restitution
    lim = collide(m.replace(limit_force=True), 1.0, integrator="adaptive")
    assert float(lim.restitution) == pytest.approx(float(lsd["force_zero_restitution"]), abs=1e-4)
    assert float(lim.force_time) == pytest.approx(float(lsd["force_zero_time"]), rel=1e-4)
    # the overlap lasts longer: the bodies fly apart from the force zero on
    assert float(lim.contact_time) > float(lim.force_time)
    vv_lim = collide(m.replace(limit_force=True), 1.0, steps_per_contact=4000, phase=0.3)
    assert float(vv_lim.contact_time) == pytest.approx(float(lim.contact_time), rel=1e-3)
    assert float(vv_lim.force_time) == pytest.approx(float(lim.force_time), rel=1e-3)


def test_force_zero_restitution_table():
    for e, e_f in ((0.5, 0.550283), (0.7, 0.718201), (0.9, 0.902026)):
        for cls in (Hooke, Hertz):  # the same e_F for both laws
            out = collide(
                cls(restitution=e, limit_force=True, tangential=None, **BASE),
                1.0,
                integrator="adaptive",
            )
            assert float(out.restitution) == pytest.approx(e_f, abs=1e-6)


@pytest.mark.parametrize("e", [0.1, 0.5, 0.9])
def test_hertz_tsuji_damping_reproduces_input_restitution(e):
    m = Hertz(restitution=e, tangential=None, **BASE)
    assert float(collide(m, 1.0, integrator="adaptive").restitution) == pytest.approx(e, abs=1e-4)
    # velocity independent
    out = collide(m, xr.DataArray([0.1, 3.0], dims="v0"), integrator="adaptive")
    np.testing.assert_allclose(out.restitution.values, e, atol=1e-4)


def test_hertz_damped_contact_time_table():
    for e, t_c, d_max in ((0.5, 8.876054e-5, 2.171986e-5), (0.9, 8.207933e-5, 2.646733e-5)):
        m = Hertz(restitution=e, tangential=None, **BASE)
        assert float(m.contact_time(1.0)) == pytest.approx(t_c, rel=1e-6)
        out = collide(m, 1.0, integrator="adaptive")
        assert float(out.max_overlap) == pytest.approx(d_max, rel=1e-5)


@pytest.mark.parametrize(
    ("ratio", "e"), [(1.01, 0.999976), (2, 0.930626), (10, 0.658558), (100, 0.374299)]
)
def test_thornton_restitution_curve(ratio, e):
    m = ThorntonNing(yield_stress=2e6, tangential=None, **BASE)
    v_y = float(m.constants()["v_yield"])
    assert float(phys.thornton_restitution(ratio)) == pytest.approx(e, abs=1e-6)
    out = collide(m, ratio * v_y, integrator="adaptive")
    assert float(out.restitution) == pytest.approx(e, abs=1e-4)


def test_thornton_wall_pair_factor_and_fixed_step():
    m = ThorntonNing(yield_stress=2e6, tangential=None, **BASE)
    v_pair, v_wall = float(m.constants()["v_yield"]), float(m.constants(wall=True)["v_yield"])
    assert v_wall / v_pair == pytest.approx(2.0, rel=1e-12)
    # Thornton's "1.56" sphere-wall constant
    c = m.constants(wall=True)
    assert v_wall == pytest.approx(
        1.5605 * math.sqrt(2e6**5 / (float(c["E_eff"]) ** 4 * 2500)), rel=1e-4
    )
    out = collide(m, 10 * v_wall, wall=True, steps_per_contact=2000)
    assert float(out.restitution) == pytest.approx(0.658558, abs=1e-4)
    # below yield the contact is elastic
    assert float(collide(m, 0.5 * v_pair, integrator="adaptive").restitution) == pytest.approx(
        1, abs=1e-8
    )


def test_jkr_closed_forms():
    w = 0.05
    m = JKR(surface_energy=w, restitution=1.0, tangential=None, **BASE)
    c = m.constants()
    f_c = 1.5 * math.pi * w * c["R_eff"]
    assert float(c["F_pulloff"]) == pytest.approx(f_c, rel=1e-14)
    # force-controlled pull-off at a_c, displacement-controlled detachment at a_f, F(0) = -8/9 F_c
    assert float(jkr_force(c["a_pulloff"], c)) == pytest.approx(-f_c, rel=1e-12)
    assert float(jkr_force(c["a_detach"], c)) == pytest.approx(-5.0 / 9.0 * f_c, rel=1e-12)
    a0 = jkr_contact_radius(np.array([0.0]), c)
    assert float(jkr_force(a0, c)[0]) == pytest.approx(-8.0 / 9.0 * f_c, rel=1e-10)
    e, r = float(c["E_eff"]), float(c["R_eff"])
    d_of_a = lambda a: a * a / r - math.sqrt(2 * math.pi * w * a / e)  # noqa: E731
    assert d_of_a(float(c["a_pulloff"])) == pytest.approx(float(c["delta_pulloff"]), rel=1e-12)
    assert d_of_a(float(c["a_detach"])) == pytest.approx(float(c["delta_detach"]), rel=1e-12)
    assert float(c["delta_detach"]) / float(c["delta_pulloff"]) == pytest.approx(2.08, abs=0.01)
    # a(delta) inverts delta(a) on the stable branch
    deltas = np.array([1e-7, 1e-6, 1e-5, 0.5 * float(c["delta_detach"])])
    a = jkr_contact_radius(deltas, c)
    np.testing.assert_allclose([d_of_a(x) for x in a], deltas, rtol=1e-9, atol=1e-18)
    # adhesion dissipates nothing with e = 1 but the detachment hysteresis: e < 1, fixed = adaptive
    ref = float(collide(m, 0.05, integrator="adaptive").restitution)
    fixed = collide(m, 0.05, steps_per_contact=4000)
    assert ref < 1.0 and float(fixed.restitution) == pytest.approx(ref, abs=1e-4)
    adaptive = collide(m, 0.05, integrator="adaptive")
    assert float(fixed.contact_time) == pytest.approx(float(adaptive.contact_time), rel=1e-3)


@pytest.mark.parametrize("wall", [False, True])
def test_gross_sliding_impulses(wall):
    # spin-driven sliding contact, total tangential force capped at mu |F_n|
    mu, v_n, spin = 0.1, 0.01, 20.0
    m = Hooke(restitution=0.5, friction=mu, limit_force=True, tangential="history_capped", **BASE)
    out = collide(m, v_n, spin=spin, steps_per_contact=2000, record=True, wall=wall)
    e = float(out.restitution)
    j_n = (MASS if wall else MASS / 2) * (1 + e) * v_n
    dv = float(out.v_i.sel(spatial="y")[-1] - out.v_i.sel(spatial="y")[0])
    dw = float(out.omega_i[-1] - out.omega_i[0])
    assert dv == pytest.approx(mu * j_n / MASS, rel=2e-4)
    assert dw == pytest.approx(-2.5 * mu * j_n / (MASS * 1e-3), rel=5e-4)
    # LIGGGHTS' own variant (dashpot uncapped) gives a larger impulse: documented behaviour
    lig = collide(
        m.replace(tangential="history"),
        v_n,
        spin=spin,
        steps_per_contact=2000,
        record=True,
        wall=wall,
    )
    dv_lig = float(lig.v_i.sel(spatial="y")[-1] - lig.v_i.sel(spatial="y")[0])
    assert dv_lig > 1.05 * dv


def test_linear_tangential_spring_reverses_slip():
    m = Hooke(restitution=1.0, friction=1e3, kt_to_kn=2 / 7, tangential_damping=False, **BASE)
    with pytest.warns(UserWarning, match="gained energy"):  # e_in = 1: e > 1 by round-off
        out = collide(m, 0.01, spin=1.0, steps_per_contact=2000)
    assert float(out.restitution) == pytest.approx(1.0, abs=1e-4)
    assert float(out.tangential_restitution) == pytest.approx(1.0, abs=1e-4)


def test_pair_antisymmetry_and_momentum():
    # swapping the bodies reverses the force and swaps the torques
    m = Hertz(
        restitution=0.7,
        friction=0.3,
        rolling="epsd",
        rolling_friction=0.1,
        rolling_damping=0.3,
        **BASE,
    )
    k = m.kernel()
    rng = np.random.default_rng(1)
    n = rng.normal(size=(5, 3))
    n /= np.linalg.norm(n, axis=1)[:, None]
    v, wi, wj = rng.normal(size=(5, 3)), rng.normal(size=(5, 3)), rng.normal(size=(5, 3))
    d = rng.uniform(1e-6, 2e-5, 5)
    a = k(d, n, v, wi, wj, k.new_history(5), 1e-6)
    b = k(d, -n, -v, wj, wi, k.new_history(5), 1e-6)
    np.testing.assert_allclose(a.force, -b.force, rtol=1e-12, atol=1e-18)
    np.testing.assert_allclose(a.torque_i, b.torque_j, rtol=1e-12, atol=1e-18)
    # angular momentum about the centre of mass of an oblique, spinning collision is
    # conserved to round-off by the velocity Verlet scheme (torques balance x x F exactly)
    out = collide(m, 1.0, angle=0.5, spin=300.0, steps_per_contact=200, record=True)
    c = m.effective()
    x, v = out.position.values, out.v_i.values - out.v_j.values
    l_z = (
        c["m_eff"] * (x[:, 0] * v[:, 1] - x[:, 1] * v[:, 0])
        + c["I_i"] * out.omega_i.values
        + c["I_j"] * out.omega_j.values
    )
    assert np.ptp(l_z) <= 1e-12 * np.max(np.abs(l_z))
    assert np.ptp(out.omega_i.values) > 1.0  # the contact did exert torques
    ke = out.kinetic_energy.values
    assert np.all(np.isfinite(ke)) and ke[-1] < ke[0]


def test_bad_model_input():
    with pytest.raises(ContactModelError, match="restitution"):
        Hertz(restitution=1.5).effective()
    with pytest.raises(ContactModelError, match="unknown rolling"):
        Hertz(rolling="magic")
    with pytest.raises(ContactModelError, match="unknown material"):
        Hertz(youngs=1e8)
    with pytest.raises(ContactModelError, match="dt or steps_per_contact"):
        collide(Hertz(), 1.0, dt=1e-6, steps_per_contact=20)
    with pytest.raises(ContactModelError):
        ThorntonNing(surface_energy=-0.1).constants()  # a negative work of adhesion


# ------------------------------------------------ damped Hertz contact time: one table for all e
def _stratified_restitutions():
    """e over LIGGGHTS' range 0.05 < e <= 1, refined toward both ends (e -> 0.05 and e -> 1)."""
    ends = np.geomspace(1e-9, 0.1, 9)
    return np.unique(np.concatenate([0.05 + ends, 1.0 - ends, np.linspace(0.06, 0.99, 12), [1.0]]))


def test_hertz_damped_time_table_equals_the_ode_solve():
    e = _stratified_restitutions()
    beta = phys.log_beta(e)
    table = phys.hertz_damped_time_factor(beta)  # one vectorised evaluation
    for k, b in enumerate(beta):
        factor, rebound = phys.hertz_damped_time_ode(float(b))
        assert table[k] == pytest.approx(factor, rel=1e-12, abs=0), e[k]
        # the solve itself: LIGGGHTS' damping is the exact calibration, so e comes back (to
        # the ODE's global error, 2.3e-12 at e = 1 where the exact answer is known)
        assert rebound == pytest.approx(e[k], abs=5e-12), e[k]
    assert table[-1] == 1.0 and np.all(np.diff(table) < 1e-15)  # e = 1 elastic; damping lengthens
    assert phys.hertz_damped_time_factor(float(beta[3])) == table[3]  # scalars alike


def test_hertz_damped_time_below_the_table_is_refused():
    with pytest.raises(ContactModelError, match="beta"):
        phys.hertz_damped_time_factor(phys.log_beta(0.01))
    with pytest.raises(ContactModelError, match="beta"):
        phys.hertz_damped_time_factor(np.nan)


def test_hertz_batch_of_1000_distinct_restitutions():
    # was one ODE solve per distinct e (25 s for this batch); now one table evaluation
    e = xr.DataArray(np.random.default_rng(0).uniform(0.2, 0.95, 1000), dims="c")
    m = Hertz(restitution=e, tangential=None, **BASE)
    out = collide(m, 1.0, steps_per_contact=20)
    c = m.effective()
    t_c = phys.hertz_contact_time(c["E_eff"], c["R_eff"], c["m_eff"], 1.0)
    factor = phys.hertz_damped_time_factor(phys.log_beta(e.values))
    np.testing.assert_allclose(out.dt.values, t_c * factor / 20, rtol=1e-15)
    np.testing.assert_allclose(out.restitution, e, atol=0.02)  # N = 20: the scheme's error
    assert len(out.attrs["model"]) < 200  # the batch is summarised, not printed


@pytest.mark.parametrize("seed", range(3))
def test_tangential_damping_off_removes_the_dashpot_for_every_normal_law(seed):
    """tangential_damping=False: the tangential force is the spring alone (LIGGGHTS' off).

    With zero history the spring is zero, so the tangential force must vanish; with the
    dashpot on it is -gamma_t v_slip, not zero. (Before, only Hooke honoured the flag.)
    """
    rng = np.random.default_rng(seed)
    n = 50
    normal = np.tile([0.0, 0.0, 1.0], (n, 1))
    v_rel = np.column_stack([rng.normal(0, 0.1, (n, 2)), np.zeros(n)])  # tangential only
    delta = rng.uniform(1e-7, 1e-5, n)
    zeros = np.zeros((n, 3))
    base = dict(radius=1e-3, youngs_modulus=1e8, friction=0.5, characteristic_velocity=1.0)
    for cls in (Hooke, Hertz):
        forces = {}
        for damping in (True, False):
            kernel = cls(tangential_damping=damping, **base).kernel()
            out = kernel(delta, normal, v_rel, zeros, zeros, kernel.new_history(n), 0.0)
            forces[damping] = out.force[:, :2]
        assert np.abs(forces[True]).min() > 0, cls.__name__
        np.testing.assert_array_equal(forces[False], 0.0)
