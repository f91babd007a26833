"""Validation C (convergence orders over random contact-onset phases) and D (stress tests)."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
import xarray as xr

from granxr.simulation.contact import Hertz, Hooke, collide

BASE = dict(
    radius=1e-3,
    youngs_modulus=1e8,
    poisson_ratio=0.3,
    density=2500.0,
    characteristic_velocity=1.0,
    tangential=None,
)
N = xr.DataArray([20, 40, 80, 160, 320], dims="N")
PHASES = xr.DataArray(np.random.default_rng(7).random(200), dims="phase")


def order(model, integrator, e_ref):
    out = collide(model, 1.0, steps_per_contact=N, phase=PHASES, integrator=integrator)
    err = out.restitution - e_ref
    rms = np.sqrt((err**2).mean("phase"))
    slope = np.polyfit(np.log(N.values), np.log(rms.values), 1)[0]
    return -slope, err, out


def test_liggghts_scheme_is_first_order_with_damping_and_biased_low():
    p, err, _ = order(Hooke(restitution=0.5, **BASE), "liggghts", 0.5)
    assert p >= 0.95
    bias = err.mean("phase").values
    assert np.all(bias < 0)
    assert np.all(np.abs(bias) <= 0.15 / N.values)
    p_hertz, _, _ = order(Hertz(restitution=0.5, **BASE), "liggghts", 0.5)
    assert p_hertz >= 0.95


def test_predicted_velocity_is_second_order_for_hooke():
    p, _, _ = order(Hooke(restitution=0.5, **BASE), "predicted", 0.5)
    assert p >= 1.9


def test_symplectic_euler_gives_the_liggghts_outcome():
    m = Hertz(restitution=0.5, **BASE)
    a = collide(m, 1.0, steps_per_contact=20, phase=PHASES[:20], integrator="liggghts")
    b = collide(m, 1.0, steps_per_contact=20, phase=PHASES[:20], integrator="euler")
    np.testing.assert_allclose(a.restitution, b.restitution, rtol=0, atol=1e-14)


def test_rk4_converges_and_counts_four_evaluations():
    m = Hertz(restitution=0.9, **BASE)
    p, err, out = order(m, "rk4", 0.9)
    assert p > 1.0 and float(np.sqrt((err**2).mean("phase"))[-1]) < 1e-4
    ratio = out.force_evaluations / out.contact_steps
    assert np.all(ratio == 4)


def test_batch_broadcasts_model_numbers_and_arguments():
    e = xr.DataArray([0.3, 0.6, 0.9], dims="e", coords={"e": [0.3, 0.6, 0.9]})
    v0 = xr.DataArray([0.5, 2.0], dims="v0")
    out = collide(Hertz(restitution=e, **BASE), v0, steps_per_contact=400, phase=0.5)
    assert out.restitution.dims == ("e", "v0") or set(out.restitution.dims) == {"e", "v0"}
    np.testing.assert_allclose(
        out.restitution.transpose("e", "v0"), np.broadcast_to(e.values[:, None], (3, 2)), atol=5e-3
    )
    one = collide(Hertz(restitution=0.6, **BASE), 2.0, steps_per_contact=400, phase=0.5)
    assert float(out.restitution.sel(e=0.6).isel(v0=1)) == pytest.approx(
        float(one.restitution), abs=1e-13
    )


# ----------------------------------------------------------------------------- D: stress
@pytest.mark.parametrize("steps", [1, 1.5, 2, 3, 5])
def test_few_steps_never_nan_and_flagged(steps):
    m = Hooke(restitution=0.9, **BASE)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        out = collide(m, 1.0, steps_per_contact=steps, phase=PHASES)
    for name in ("restitution", "contact_time", "max_overlap", "max_force", "energy_ratio"):
        assert np.all(np.isfinite(out[name].values)), name
    if steps <= 2:  # energy gain happens for many phases, and it is flagged and warned
        assert out.energy_gain.mean() > 0.3
        assert any("gained energy" in str(w.message) for w in caught)
    assert bool(((out.restitution > 1) == out.energy_gain).all())


def test_strong_damping_undershoots_and_sticks():
    # e = 0.06 at N = 10: LIGGGHTS' scheme undershoots by 50-88 % (reference measurement)
    low = collide(Hooke(restitution=0.06, **BASE), 1.0, steps_per_contact=10, phase=PHASES[:50])
    assert np.all(np.isfinite(low.restitution.values)) and not bool(low.stuck.any())
    assert float(low.restitution.max()) < 0.5 * 0.06
    # e = 0.01 at N = 10: numerically over-damped, no phase separates within 30 t_c
    m = Hooke(restitution=0.01, **BASE)
    with pytest.warns(UserWarning, match="did not separate"):
        out = collide(m, 1.0, steps_per_contact=10, phase=PHASES[:50], max_contact_times=30)
    assert bool(out.stuck.all()) and np.all(np.isfinite(out.restitution.values))
    # the predicted-velocity scheme separates and converges to the input value
    conv = collide(m, 1.0, steps_per_contact=2000, phase=0.5, integrator="predicted")
    assert not bool(conv.stuck) and float(conv.restitution) == pytest.approx(0.01, abs=5e-4)


def test_high_speed_pass_through_is_guarded():
    m = Hooke(restitution=0.9, **BASE)
    dt = float(collide(m, 1.0, steps_per_contact=20).dt)
    with pytest.warns(UserWarning, match="passed through"):
        out = collide(m, xr.DataArray([10.0, 200.0], dims="v0"), dt=dt)
    assert bool(out.large_overlap.isel(v0=0)) and not bool(out.pass_through.isel(v0=0))
    assert bool(out.pass_through.isel(v0=1))
    assert np.all(np.isfinite(out.restitution.values))


def test_large_overlap_flag_for_hertz_at_high_speed():
    with pytest.warns(UserWarning, match="10% of the radius"):
        out = collide(Hertz(restitution=0.5, **BASE), 10.0, steps_per_contact=50)
    assert bool(out.large_overlap) and float(out.max_overlap) / 1e-3 > 0.1
