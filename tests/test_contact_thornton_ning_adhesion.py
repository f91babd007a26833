"""Thornton & Ning (1998) adhesive elastic-plastic contact (``ThorntonNing(surface_energy>0)``)."""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest
import xarray as xr
from scipy.integrate import quad

from granxr.errors import ContactModelError
from granxr.simulation.contact import JKR, ThorntonNing, collide
from granxr.simulation.contact import _physics as phys
from granxr.simulation.contact.kernels import jkr_force

BASE = dict(radius=1e-3, youngs_modulus=1e8, poisson_ratio=0.3, density=2500.0)
W = 0.05  # work of adhesion [J m-2]
RATIO = 0.0143  # LIGGGHTS yield_ratio: a_y = 0.0143 R_i (p_y = 2 MPa without adhesion)


def _path(kernel, deltas):
    """Displacement-controlled force along an overlap path (history carried step to step)."""
    hist, forces, touch = kernel.new_history(1), [], []
    for d in deltas:
        f, t, ctx = kernel.normal_force(np.array([d]), np.zeros(1), hist)
        hist = {**hist, **ctx["hist"]}
        forces.append(float(f[0]))
        touch.append(bool(t[0]))
    return np.array(forces), np.array(touch)


def _quiet_collide(*args, **kwargs):
    with warnings.catch_warnings():  # the sticking flag warns; numpy warnings stay errors
        warnings.simplefilter("ignore", UserWarning)
        return collide(*args, **kwargs)


def test_zero_surface_energy_is_the_non_adhesive_law():
    plain = ThorntonNing(yield_stress=2e6, tangential=None, **BASE)
    zero = ThorntonNing(yield_stress=2e6, surface_energy=0.0, tangential=None, **BASE)
    assert zero.kernel().features == plain.kernel().features == ("thornton_ning",)
    v_y = float(plain.constants()["v_yield"])
    for ratio in (2.0, 10.0, 100.0):
        e = float(collide(zero, ratio * v_y, integrator="adaptive").restitution)
        assert e == pytest.approx(float(phys.thornton_restitution(ratio)), abs=1e-4)
        if ratio < 100:  # (at 100 v_y the overlap exceeds R/10: a flagged run)
            fixed = [collide(m, ratio * v_y, steps_per_contact=300) for m in (zero, plain)]
            assert float(fixed[0].restitution) == float(fixed[1].restitution)  # bit for bit
    # the adhesive branch itself tends to Thornton (1997) as w -> 0 (no jump at w = 0)
    tiny = zero.replace(surface_energy=1e-12)
    assert tiny.kernel().features == ("thornton_ning", "adhesion")
    for ratio in (2.0, 10.0):
        e_tiny = float(collide(tiny, ratio * v_y, integrator="adaptive").restitution)
        assert e_tiny == pytest.approx(float(phys.thornton_restitution(ratio)), abs=1e-4)


def test_without_yield_the_law_is_jkr_loading_and_unloading():
    tn = ThorntonNing(surface_energy=W, tangential=None, **BASE)  # yield_stress = inf
    jkr = JKR(surface_energy=W, restitution=1.0, tangential=None, **BASE)
    c = jkr.constants()
    f_c, d_f = float(c["F_pulloff"]), float(c["delta_detach"])
    up = np.linspace(1e-12, 4e-6, 200)
    down = np.linspace(4e-6, 1.2 * d_f, 400)
    path = np.concatenate([up, down, up])  # load, unload past detachment, reload
    f_tn, t_tn = _path(tn.kernel(), path)
    f_jkr, t_jkr = _path(jkr.kernel(), path)
    np.testing.assert_allclose(f_tn, f_jkr, rtol=1e-12, atol=1e-12 * f_c)
    np.testing.assert_array_equal(t_tn, t_jkr)
    # jump-in at first touch: -8/9 f_c; detachment at delta_f with -5/9 f_c
    assert f_tn[0] == pytest.approx(-8.0 / 9.0 * f_c, rel=1e-5)
    assert not t_tn[599] and f_tn[599] == 0.0 and np.all(t_tn[:398])
    f_end, t_end = _path(tn.kernel(), np.array([1e-7, d_f * (1 - 1e-10), d_f * (1 + 1e-10)]))
    assert f_end[1] == pytest.approx(-5.0 / 9.0 * f_c, rel=1e-4) and t_end.tolist() == [
        True,
        True,
        False,
    ]
    # elastic: the loading and unloading curves coincide above the detachment overlap
    np.testing.assert_allclose(f_tn[:200], f_tn[-200:], rtol=1e-12)
    # and collisions are those of JKR, step for step
    for v in (0.01, 0.1):
        a = collide(tn, v, steps_per_contact=300)
        b = collide(jkr, v, steps_per_contact=300)
        assert float(a.restitution) == pytest.approx(float(b.restitution), rel=1e-12)


def test_elastic_capture_velocity_and_restitution_from_the_detachment_work():
    # without yield, the only loss is the work to pull the neck from delta = 0 to delta_f:
    # dW = -int F d(delta), so v_c = sqrt(2 dW / m*) and e = sqrt(1 - (v_c / v)^2)
    tn = ThorntonNing(surface_energy=W, tangential=None, **BASE)
    c = tn.constants()
    r, e_s = float(c["R_eff"]), float(c["E_eff"])
    a_0, a_f = float(c["a_scale"]), float(c["a_detach"])

    def integrand(a):
        d_delta = 2 * a / r - 0.5 * math.sqrt(2 * math.pi * W / (e_s * a))
        return float(jkr_force(a, c)) * d_delta

    work = -quad(integrand, a_f, a_0, epsabs=0, epsrel=1e-12)[0]
    v_c = math.sqrt(2 * work / float(c["m_eff"]))
    below = _quiet_collide(
        tn,
        xr.DataArray(v_c * np.array([0.9, 1.1]), dims="v0"),
        steps_per_contact=200,
        max_contact_times=5,
    )
    assert below.stuck.values.tolist() == [True, False]
    v = xr.DataArray(v_c * np.array([1.5, 3.0, 10.0]), dims="v0")
    n = xr.DataArray([500, 2000], dims="N")
    out = collide(tn, v, steps_per_contact=n).restitution.transpose("N", "v0").values
    err = np.abs(out - np.sqrt(1 - (v_c / v.values) ** 2))
    # the detachment is seen a step late: first-order convergence to the closed form
    assert np.all(err[1] < 6e-4) and np.all(err[1] < err[0]) and err[0, 0] > 3 * err[1, 0]


def test_capture_then_rise_then_plastic_fall_and_below_non_adhesive():
    tn = ThorntonNing(surface_energy=W, yield_ratio=RATIO, tangential=None, **BASE)
    dry = tn.replace(surface_energy=0.0)
    v = xr.DataArray([0.002, 0.004, 0.006, 0.01, 0.02, 0.05, 0.2], dims="v0")
    with pytest.warns(UserWarning, match="sticking"):
        out = collide(tn, v, steps_per_contact=300, max_contact_times=12)
    e = out.restitution.values
    assert out.stuck.values.tolist() == [True] + [False] * 6 and e[0] == 0.0
    peak = int(np.argmax(e))
    assert 1 <= peak < 6
    assert np.all(np.diff(e[1 : peak + 1]) > 0) and np.all(np.diff(e[peak:]) < 0)
    # yielding has set in where e falls (the adhesion-free yield velocity is far below)
    assert float(tn.constants()["v_yield"]) < float(v[peak])
    e_dry = _quiet_collide(dry, v, steps_per_contact=300).restitution.values  # e = 1 + 1e-12
    assert np.all(e < e_dry)
    assert np.all(out.energy_ratio.values[1:] <= e_dry[1:] ** 2)


def test_plastic_adaptive_reference_matches_fixed_steps():
    tn = ThorntonNing(surface_energy=W, yield_ratio=RATIO, tangential=None, **BASE)
    for v in (0.01, 0.1):  # plastic: the contact lets go at delta > 0
        ref = collide(tn, v, integrator="adaptive")
        fixed = collide(tn, v, steps_per_contact=1000, phase=0.3)
        assert float(fixed.restitution) == pytest.approx(float(ref.restitution), abs=2e-4)
        assert float(fixed.max_overlap) == pytest.approx(float(ref.max_overlap), rel=1e-3)
        assert float(fixed.max_force) == pytest.approx(float(ref.max_force), rel=1e-3)


def test_elastic_adhesive_adaptive_reference():
    tn = ThorntonNing(surface_energy=W, tangential=None, **BASE)
    jkr = JKR(surface_energy=W, restitution=1.0, tangential=None, **BASE)
    ref = float(collide(jkr, 0.01, integrator="adaptive").restitution)
    assert float(collide(tn, 0.01, integrator="adaptive").restitution) == pytest.approx(ref)


def test_loading_cycles_dissipate_and_plastic_curve_is_continuous():
    tn = ThorntonNing(surface_energy=W, yield_ratio=RATIO, tangential=None, **BASE)
    c = tn.constants()
    d_y = float(c["delta_y"])
    k = tn.kernel()
    # across the yield point the loading force is continuous (JKR -> plastic)
    f, _ = _path(k, np.array([d_y * (1 - 1e-9), d_y * (1 + 1e-9)]))
    assert f[1] == pytest.approx(f[0], rel=1e-6) and f[0] == pytest.approx(float(c["F_y"]))
    for d_max in (0.5 * d_y, 3 * d_y, 30 * d_y):
        up = np.linspace(1e-12, d_max, 401)
        down = np.linspace(d_max, -2e-6, 801)
        fu, _ = _path(k, up)
        fd, td = _path(k, np.concatenate([up, down]))
        fd = fd[up.size :]
        assert np.all(np.isfinite(fd)) and fd[0] == pytest.approx(fu[-1], rel=1e-12)
        # work put in on loading >= work given back on unloading (both trapezoids)
        w_in = np.trapezoid(fu, up)
        w_out = -np.trapezoid(fd, down)
        assert w_in - w_out >= -1e-9 * abs(w_in)
        assert not td[-1]  # detached before delta = -2 um
    # collisions never gain energy
    v = xr.DataArray([0.005, 0.02, 0.1, 1.0], dims="v0")
    out = collide(tn, v, steps_per_contact=300)
    assert np.all(out.energy_ratio.values <= 1.0) and np.all(out.restitution.values <= 1.0)


@pytest.mark.parametrize("wall", [False, True])
def test_few_steps_per_contact_never_nan(wall):
    tn = ThorntonNing(surface_energy=W, yield_ratio=0.03, tangential=None, **BASE)
    v = xr.DataArray([0.003, 0.02, 0.5, 20.0], dims="v0")
    n = xr.DataArray([1, 2, 3, 5], dims="N")
    out = _quiet_collide(tn, v, steps_per_contact=n, wall=wall, max_contact_times=12)
    for key in ("max_overlap", "max_force"):
        assert np.all(np.isfinite(out[key].values)), key
    # NaN only where the bodies went through each other (no rebound to report)
    for key in ("restitution", "energy_ratio"):
        assert np.array_equal(np.isnan(out[key].values), out.pass_through.values), key
    # the kernel on random overlaps and histories stays finite too
    rng = np.random.default_rng(7)
    k = tn.kernel(wall=wall)
    d = rng.uniform(-5e-6, 5e-5, 1000)
    hist = {"delta_max": rng.uniform(0, 5e-5, 1000), "formed": rng.random(1000) < 0.5}
    f, _, ctx = k.normal_force(d, np.zeros(1000), hist)
    assert np.all(np.isfinite(f)) and np.all(np.isfinite(ctx["hist"]["delta_max"]))


def test_oblique_and_bad_input():
    tn = ThorntonNing(surface_energy=W, yield_ratio=RATIO, **BASE)  # tangential history on
    out = collide(tn, 0.05, angle=0.3, steps_per_contact=300)
    assert 0 < float(out.restitution) < 1 and np.isfinite(float(out.tangential_restitution))
    with pytest.raises(ContactModelError, match="surface_energy"):
        ThorntonNing(surface_energy=-0.1).constants()
    with pytest.raises(ContactModelError, match="pull-off"):  # yields before it can load
        ThorntonNing(surface_energy=5.0, yield_stress=2e5, **BASE).constants()
