"""Sub-models: Kuwabara-Kono viscoelastic Hertz, SJKR/SJKR2 cohesion, rolling (CDT, EPSD)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from granxr.simulation.contact import Hertz, Hooke, KuwabaraKono, collide

BASE = dict(
    radius=1e-3, youngs_modulus=1e8, poisson_ratio=0.3, density=2500.0, characteristic_velocity=1.0
)


def kk_model(q, **kw):
    """Kuwabara-Kono model whose q at v = 1 m/s is ``q`` (A chosen accordingly)."""
    m = KuwabaraKono(dissipative_constant=1.0, restitution=1.0, tangential=None, **BASE, **kw)
    return m.replace(dissipative_constant=q / float(m.q(1.0)))


@pytest.mark.parametrize(
    ("q", "e_zero", "e_force"),
    [
        (0.01, 0.988545, 0.988547),
        (0.05, 0.944260, 0.944397),
        (0.1, 0.892148, 0.892859),
        (0.2, 0.797550, 0.800965),
        (0.5, 0.573825, 0.595252),
    ],
)
def test_kuwabara_kono_table(q, e_zero, e_force):
    m = kk_model(q)
    assert float(collide(m, 1.0, integrator="adaptive").restitution) == pytest.approx(
        e_zero, abs=1e-5
    )
    lim = collide(m.replace(limit_force=True), 1.0, integrator="adaptive")
    assert float(lim.restitution) == pytest.approx(e_force, abs=1e-5)


def test_kuwabara_kono_scaling():
    # e depends on q = beta v^(1/5) only: e(A, v) = e(A 2^(-1/5), 2 v)
    m = kk_model(0.2)
    a = float(m.constants()["A"])
    e1 = float(collide(m, 1.0, integrator="adaptive").restitution)
    e2 = float(
        collide(m.replace(dissipative_constant=a * 2**-0.2), 2.0, integrator="adaptive").restitution
    )
    assert e1 == pytest.approx(e2, abs=1e-8)
    # and the fixed-step LIGGGHTS scheme converges to it
    fixed = float(collide(m, 1.0, steps_per_contact=2000, phase=0.5).restitution)
    assert fixed == pytest.approx(e1, abs=2e-4)


def test_sjkr_forces_pair_and_wall():
    k_coh = 1e5
    m = Hertz(
        restitution=1.0, tangential=None, cohesion="sjkr", cohesion_energy_density=k_coh, **BASE
    )
    plain = Hertz(restitution=1.0, tangential=None, **BASE)
    delta = np.array([1e-7, 1e-6, 1e-5, -1e-6])
    zero = np.zeros(4)
    f, touch, _ = m.kernel().normal_force(delta, zero, {})
    f0, _, _ = plain.kernel().normal_force(delta, zero, {})
    r = 2e-3 - delta[:3]
    area = math.pi / 4 * (2e-3 - r) * r * r * (r + 2e-3) / r**2  # equal radii lens circle
    np.testing.assert_allclose(f[:3] - f0[:3], -k_coh * area, rtol=1e-12)
    # the lens circle: pi a^2 = pi delta (4R - delta) / 4, about 2 pi R* delta
    d3 = delta[:3]
    np.testing.assert_allclose(
        -(f[:3] - f0[:3]) / k_coh, math.pi * d3 * (4e-3 - d3) / 4, rtol=1e-10
    )
    assert f[3] == 0.0 and not touch[3]
    # wall: pi (R^2 - d^2), d the centre-wall distance
    fw, _, _ = m.kernel(wall=True).normal_force(delta[:3], zero[:3], {})
    fw0, _, _ = plain.kernel(wall=True).normal_force(delta[:3], zero[:3], {})
    np.testing.assert_allclose(
        fw - fw0, -k_coh * math.pi * (1e-6 - (1e-3 - delta[:3]) ** 2), rtol=1e-12
    )
    # SJKR2: 2 pi delta 2 R* for pairs, 2 pi R delta for walls
    m2 = m.replace(cohesion="sjkr2")
    f2, _, _ = m2.kernel().normal_force(delta[:3], zero[:3], {})
    np.testing.assert_allclose(f2 - f0[:3], -k_coh * 2 * math.pi * delta[:3] * 2 * 5e-4, rtol=1e-12)
    f2w, _, _ = m2.kernel(wall=True).normal_force(delta[:3], zero[:3], {})
    np.testing.assert_allclose(f2w - fw0, -k_coh * 2 * math.pi * 1e-3 * delta[:3], rtol=1e-12)


def test_cohesion_lowers_restitution_and_can_capture():
    e = []
    for k in (0.0, 1e6, 1e7):
        m = Hertz(
            restitution=0.9, tangential=None, cohesion="sjkr", cohesion_energy_density=k, **BASE
        )
        if k < 1e7:
            e.append(float(collide(m, 0.05, steps_per_contact=400, phase=0.5).restitution))
        else:
            with pytest.warns(UserWarning, match="did not separate"):
                out = collide(m, 0.05, steps_per_contact=400, phase=0.5, max_contact_times=10)
            assert bool(out.stuck) and float(out.restitution) == 0.0  # captured
    assert e[0] > e[1] + 0.3


def contact_arrays(n=4, seed=3):
    rng = np.random.default_rng(seed)
    normal = rng.normal(size=(n, 3))
    normal /= np.linalg.norm(normal, axis=1)[:, None]
    return (
        rng.uniform(1e-6, 1e-5, n),
        normal,
        np.zeros((n, 3)),
        rng.normal(0, 50, (n, 3)),
        rng.normal(0, 50, (n, 3)),
    )


def test_rolling_cdt_torque():
    mu_r = 0.2
    m = Hooke(restitution=1.0, tangential=None, rolling="cdt", rolling_friction=mu_r, **BASE)
    k = m.kernel()
    d, n, v, wi, wj = contact_arrays()
    out = k(d, n, v, wi, wj, k.new_history(4), 1e-6)
    w = wi - wj
    w_t = w - np.einsum("ij,ij->i", w, n)[:, None] * n
    expect = (
        -mu_r
        * 5e-4
        * (k.constants["k_n"] * d)[:, None]
        * w_t
        / np.linalg.norm(w_t, axis=1)[:, None]
    )
    np.testing.assert_allclose(out.torque_i, expect, rtol=1e-12)
    np.testing.assert_allclose(out.torque_j, -expect, rtol=1e-12)
    np.testing.assert_allclose(out.force, (k.constants["k_n"] * d)[:, None] * n, rtol=1e-12)


def test_rolling_epsd_spring_cap_and_damping():
    mu_r, eta = 0.2, 0.3
    m = Hooke(
        restitution=1.0,
        tangential=None,
        rolling="epsd",
        rolling_friction=mu_r,
        rolling_damping=eta,
        **BASE,
    )
    k = m.kernel()
    c = k.constants
    d, n, v, wi, wj = contact_arrays()
    dt = 1e-9  # small increment: the spring stays below the cap
    out = k(d, n, v, wi, wj, k.new_history(4), dt)
    w = wi - wj
    w_t = w - np.einsum("ij,ij->i", w, n)[:, None] * n
    k_r = 2.25 * c["k_n"] * mu_r**2 * c["R_eff"] ** 2
    spring = -k_r * w_t * dt
    mass = c["m_i"]
    i_r = 1.4 * (mass * 1e-6) ** 2 / (2 * mass * 1e-6)
    damp = -eta * 2 * math.sqrt(i_r * k_r) * w_t
    np.testing.assert_allclose(out.history["m_roll"], spring, rtol=1e-10)
    np.testing.assert_allclose(out.torque_i, spring + damp, rtol=1e-10)
    # a large increment saturates at mu_r R* |F_n|, with no dashpot
    big = k(d, n, v, wi, wj, k.new_history(4), 1.0)
    cap = mu_r * c["R_eff"] * c["k_n"] * d
    np.testing.assert_allclose(np.linalg.norm(big.torque_i, axis=1), cap, rtol=1e-12)


def test_rolling_resistance_slows_a_rolling_contact():
    # an oblique impact with rolling friction ends with less spin than without
    spins = []
    for mu_r in (0.0, 0.5):
        m = Hertz(
            restitution=0.5,
            friction=0.5,
            rolling="epsd",
            rolling_friction=mu_r,
            rolling_damping=0.3,
            **BASE,
        )
        out = collide(m, 0.5, angle=0.3, steps_per_contact=400, record=True, wall=True)
        spins.append(abs(float(out.omega_i[-1])))
    assert spins[1] < spins[0]
