"""Validation C (convergence orders over the contact-onset phase) and D (stress tests).

The restitution error of a discrete scheme depends on where in a time step the contact starts
(the onset phase, in [0, 1)). It is not smooth in the phase: the predicted-velocity scheme on
Hooke has a band 1 - phase < ~0.17/N with an error of ~-0.70/N, RK4 on Hooke one of width
~0.34/N around phase 1/2 (where its midpoint stages enter the contact) with ~+-0.23/N. Random
phase samples miss such bands by luck, so the orders here come from a deterministic
quadrature over the phase (``granxr.simulation.contact.phases``: Gauss-Legendre panels graded
geometrically toward 0, 1/2 and 1), and each order is checked both for the RMS over the phase
and for the worst phase.
"""

from __future__ import annotations

import warnings

import numpy as np
import pytest
import xarray as xr

from granxr.errors import ContactModelError
from granxr.simulation.contact import Hertz, Hooke, collide
from granxr.simulation.contact.phases import phase_quadrature

BASE = dict(
    radius=1e-3,
    youngs_modulus=1e8,
    poisson_ratio=0.3,
    density=2500.0,
    characteristic_velocity=1.0,
    tangential=None,
)
N = xr.DataArray([20, 40, 80, 160, 320], dims="N")

_nodes, _weights = phase_quadrature()
PHASES = xr.DataArray(_nodes, dims="phase")  # 248 deterministic phases
WEIGHTS = xr.DataArray(_weights, dims="phase")


def phase_mean(x):
    """Mean over the onset phase (quadrature)."""
    return (WEIGHTS * x).sum("phase")


def order(model, integrator, e_ref):
    """RMS-over-phase and worst-phase errors per N, and their fitted orders over N."""
    out = collide(model, 1.0, steps_per_contact=N, phase=PHASES, integrator=integrator)
    err = out.restitution - e_ref
    rms = np.sqrt(phase_mean(err**2)).values
    worst = np.abs(err).max("phase").values
    logn = np.log(N.values)
    return {
        "p_rms": -np.polyfit(logn, np.log(rms), 1)[0],
        "p_worst": -np.polyfit(logn, np.log(worst), 1)[0],
        "local_rms": -np.diff(np.log(rms)) / np.log(2),  # N doubles
        "rms": rms,
        "worst": worst,
        "worst_phase": PHASES.values[np.abs(err).argmax("phase").values],
        "err": err,
        "out": out,
    }


def test_phase_quadrature_is_exact_for_cubics_and_resolves_the_narrow_bands():
    phi, w = PHASES.values, WEIGHTS.values
    assert np.all((phi > 0) & (phi < 1))
    for k in range(4):
        assert (w * phi**k).sum() == pytest.approx(1 / (k + 1), rel=1e-12)
    # measure of a band of width c = 0.17/N at 0, on each side of 1/2 and at 1: within 10 %
    for c in 0.17 / N.values:
        for band in (phi < c, np.abs(phi - 0.5) < c / 2, 1 - phi < c):
            assert w[band].sum() == pytest.approx(c, rel=0.1)


# Orders measured with this quadrature at integer N (fit over N = 20..320; a finer rule with
# 2208 nodes changes them by < 0.02). Tolerances: +-0.05 on each order.
def test_liggghts_scheme_is_first_order_with_damping_and_biased_low():
    r = order(Hooke(restitution=0.5, **BASE), "liggghts", 0.5)
    assert r["p_rms"] == pytest.approx(1.01, abs=0.05)  # measured 1.013
    assert r["p_worst"] == pytest.approx(1.04, abs=0.05)  # measured 1.041
    bias = phase_mean(r["err"]).values
    assert np.all(bias < 0)
    assert np.all(np.abs(bias) <= 0.15 / N.values)  # measured 0.105/N .. 0.122/N
    h = order(Hertz(restitution=0.5, **BASE), "liggghts", 0.5)
    assert h["p_rms"] == pytest.approx(1.10, abs=0.05)  # measured 1.097
    assert h["p_worst"] == pytest.approx(1.11, abs=0.05)  # measured 1.110


def test_predicted_velocity_on_hooke_is_order_one_and_a_half_rms_and_first_order_worst():
    r = order(Hooke(restitution=0.5, **BASE), "predicted", 0.5)
    # worst phase: first order, an error of -0.70/N in the band 1 - phase < 0.17/N
    assert r["p_worst"] == pytest.approx(1.0, abs=0.05)  # measured 1.033
    np.testing.assert_allclose(N.values * r["worst"], 0.70, atol=0.07)  # 0.767 .. 0.698
    assert np.all(1 - r["worst_phase"] < 0.2 / N.values)
    # RMS: band error 0.70/N over a width 0.17/N -> RMS ~ 0.29 N^-1.5 once the rest is smaller;
    # the fitted order over N = 20..320 is 1.67 and the local order falls toward 1.5
    assert r["p_rms"] == pytest.approx(1.67, abs=0.05)  # measured 1.674
    assert np.all(np.diff(r["local_rms"]) < 0.03)  # measured 1.83, 1.73, 1.60, 1.54
    assert r["local_rms"][-1] == pytest.approx(1.55, abs=0.1)
    assert N.values[-1] ** 1.5 * r["rms"][-1] == pytest.approx(0.31, abs=0.03)


@pytest.mark.parametrize("integrator", ["predicted", "rk4"])
@pytest.mark.parametrize("fraction", [0.25, 0.5])
def test_at_a_general_number_of_steps_per_contact_the_schemes_are_first_order(integrator, fraction):
    # the RMS order 1.5 above holds only at integer N, where the onset and end errors cancel;
    # a fractional part of 1/4..3/4 leaves first order, RMS and worst phase alike
    # (measured 1.01 / 1.06-1.10 predicted, 1.00 / 0.99-1.01 rk4)
    n = N + fraction
    out = collide(
        Hooke(restitution=0.5, **BASE),
        1.0,
        steps_per_contact=n,
        phase=PHASES,
        integrator=integrator,
    )
    err = out.restitution - 0.5
    rms = np.sqrt(phase_mean(err**2)).values
    worst = np.abs(err).max("phase").values
    logn = np.log(n.values)
    assert -np.polyfit(logn, np.log(rms), 1)[0] == pytest.approx(1.0, abs=0.05)
    assert -np.polyfit(logn, np.log(worst), 1)[0] == pytest.approx(1.05, abs=0.1)


def test_symplectic_euler_gives_the_liggghts_outcome():
    m = Hertz(restitution=0.5, **BASE)
    a = collide(m, 1.0, steps_per_contact=20, phase=PHASES, integrator="liggghts")
    b = collide(m, 1.0, steps_per_contact=20, phase=PHASES, integrator="euler")
    # equal to round-off (up to 2.5e-14 over these phases: the update order differs)
    np.testing.assert_allclose(a.restitution, b.restitution, rtol=0, atol=1e-13)
    # the same positions, so the same overlap duration (each step reports the state it ends
    # in; Euler's contact time was one step longer when it reported its step start)
    np.testing.assert_allclose(a.contact_time / a.dt, b.contact_time / b.dt, rtol=0, atol=1e-6)


def test_rk4_orders_and_four_evaluations_per_step():
    # Hooke: the worst phase (|phase - 1/2| < 0.17/N, where the midpoint stages enter the
    # contact) is first order, the RMS over the phase order 1.5 (band width ~ 1/N)
    r = order(Hooke(restitution=0.5, **BASE), "rk4", 0.5)
    assert r["p_worst"] == pytest.approx(1.0, abs=0.05)  # measured 1.004
    np.testing.assert_allclose(N.values * r["worst"], 0.23, atol=0.01)  # 0.234 .. 0.231
    assert np.all(np.abs(r["worst_phase"] - 0.5) < 0.3 / N.values)
    assert r["p_rms"] == pytest.approx(1.49, abs=0.05)  # measured 1.490
    # Hertz (e = 0.9): the non-smooth onset limits both to ~1.25
    h = order(Hertz(restitution=0.9, **BASE), "rk4", 0.9)
    assert h["p_rms"] == pytest.approx(1.27, abs=0.05)  # measured 1.275
    assert h["p_worst"] == pytest.approx(1.25, abs=0.05)  # measured 1.250
    assert h["rms"][-1] < 2e-5 and h["worst"][-1] < 1e-4  # measured 1.35e-5, 8.4e-5
    out = h["out"]
    assert np.all(out.force_evaluations / out.contact_steps == 4)


@pytest.mark.parametrize("wall", [False, True])
@pytest.mark.parametrize("e", [0.1, 0.5, 0.9])
def test_rk4_contact_time_when_the_contact_starts_at_a_step_boundary(e, wall):
    # contact starting a sliver after (1e-9) or before (1 - 1e-9) a step boundary, at integer
    # N, ends a sliver from one as well. RK4's last stage (x + dt k3) may still overlap when
    # the step-end overlap is already gone; when the contact flag came from that stage, the
    # end was seen one step late and the contact time was 0.5 dt too long. Against the
    # closed-form spring-dashpot overlap duration: within RK4's own error (< 0.02 dt here)
    from granxr.simulation.contact import _physics as phys

    m = Hooke(restitution=e, **BASE)
    c = m.kernel(wall=wall).constants
    t_c = float(phys.lsd_outcomes(c["k_n"], c["gamma_n"], c["m_eff"])["contact_time"])
    phase = xr.DataArray([1e-9, 1 - 1e-9], dims="phase")
    n = xr.DataArray([5.0, 10.0, 40.0, 100.0, 300.0], dims="N")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # e = 0.1 at N = 5 undershoots: flagged, not the point
        out = collide(m, 1.0, steps_per_contact=n, phase=phase, integrator="rk4", wall=wall)
    np.testing.assert_array_less(abs(out.contact_time - t_c) / out.dt, 0.02)
    assert not bool(out.stuck.any() | out.pass_through.any())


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
        assert float(phase_mean(out.energy_gain)) >= 0.45  # measured 0.91, 0.78, 0.50
        assert any("gained energy" in str(w.message) for w in caught)
    assert bool(((out.restitution > 1) == out.energy_gain).all())


def test_strong_damping_undershoots_and_is_flagged():
    # e = 0.06 at N = 10: LIGGGHTS' scheme undershoots by 50-88 % (reference measurement)
    with pytest.warns(UserWarning, match="below 0.9 of the exact restitution"):
        low = collide(Hooke(restitution=0.06, **BASE), 1.0, steps_per_contact=10, phase=PHASES)
    assert np.all(np.isfinite(low.restitution.values)) and not bool(low.stuck.any())
    assert float(low.restitution.max()) < 0.5 * 0.06
    assert bool(low.undershoot.all()) and not bool(low.few_steps.any())
    np.testing.assert_allclose(low.restitution_exact, 0.06, rtol=1e-12)
    # at N = 50 the undershoot is 12-17 %: still flagged; the predicted-velocity scheme is not
    with pytest.warns(UserWarning, match="below 0.9"):
        mid = collide(Hooke(restitution=0.06, **BASE), 1.0, steps_per_contact=50, phase=0.5)
    assert bool(mid.undershoot)
    conv = collide(Hooke(restitution=0.06, **BASE), 1.0, steps_per_contact=2000, phase=0.5,
                   integrator="predicted")  # fmt: skip
    assert not bool(conv.undershoot) and float(conv.restitution) == pytest.approx(0.06, abs=5e-4)
    # below LIGGGHTS' floor (e = 0.01 sticks numerically at N = 10) the input is refused
    with pytest.raises(ContactModelError, match="0.05 < coefficientRestitution <= 1 required"):
        collide(Hooke(restitution=0.01, **BASE), 1.0, steps_per_contact=10)


def test_no_separation_within_max_contact_times_is_stuck():
    with pytest.warns(UserWarning, match="did not separate"):
        out = collide(Hooke(restitution=0.5, **BASE), 1.0, steps_per_contact=10,
                      phase=PHASES, max_contact_times=0.5)  # fmt: skip
    assert bool(out.stuck.all()) and np.all(out.restitution.values == 0.0)
    assert not bool(out.undershoot.any())  # stuck is its own flag


def test_step_cap_is_an_error_not_a_silent_stop():
    m = Hooke(restitution=0.5, **BASE)
    with pytest.raises(ContactModelError, match="step cap"):
        collide(m, 1.0, steps_per_contact=1e6, max_contact_times=30)  # 3e7 steps
    out = collide(m, 1.0, steps_per_contact=1e4, max_contact_times=2, phase=0.5)
    assert not bool(out.stuck) and float(out.restitution) == pytest.approx(0.5, abs=1e-4)


def test_few_steps_flag_and_phase_scatter():
    # N = 3 at e = 0.5: anything from 0.27 to 0.78 across the onset phase, flagged
    with pytest.warns(UserWarning, match="fewer than 5 steps per contact"):
        out = collide(Hooke(restitution=0.5, **BASE), 1.0, steps_per_contact=3, phase=PHASES)
    assert float(out.restitution.min()) < 0.3 and float(out.restitution.max()) > 0.75
    assert bool(out.few_steps.all())
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # some phases still undershoot by > 10 % at N = 5.5
        ok = collide(Hooke(restitution=0.5, **BASE), 1.0, steps_per_contact=5.5, phase=PHASES)
    assert not bool(ok.few_steps.any())


def test_high_speed_pass_through_is_guarded():
    m = Hooke(restitution=0.9, **BASE)
    dt = float(collide(m, 1.0, steps_per_contact=20).dt)
    with pytest.warns(UserWarning, match="passed through"):
        out = collide(m, xr.DataArray([10.0, 200.0], dims="v0"), dt=dt)
    assert bool(out.large_overlap.isel(v0=0)) and not bool(out.pass_through.isel(v0=0))
    assert bool(out.pass_through.isel(v0=1))
    assert np.isfinite(float(out.restitution.isel(v0=0)))
    # through each other: no rebound, so no restitution, energy ratio or contact time
    for key in ("restitution", "energy_ratio", "contact_time", "tangential_restitution"):
        assert np.isnan(float(out[key].isel(v0=1))), key
    assert float(out.max_overlap.isel(v0=1)) > 1e-3  # what happened is still reported


BAD = [
    ("youngs_modulus", {"youngs_modulus": np.nan}),
    ("youngs_modulus", {"youngs_modulus": -1e8}),
    ("youngs_modulus", {"youngs_modulus": 0.0}),
    ("youngs_modulus", {"youngs_modulus": np.inf}),
    ("radius", {"radius": 0.0}),
    ("radius", {"radius": np.nan}),
    ("density", {"density": -2500.0}),
    ("density", {"density": np.inf}),
    ("poisson_ratio", {"poisson_ratio": np.nan}),
    ("poisson_ratio", {"poisson_ratio": 0.6}),
    ("poisson_ratio", {"poisson_ratio": -0.1}),
    ("restitution", {"restitution": np.nan}),
    ("restitution", {"restitution": 0.05}),
    ("restitution", {"restitution": 1.2}),
]


@pytest.mark.parametrize("model_cls", [Hooke, Hertz])
@pytest.mark.parametrize(("name", "bad"), BAD)
def test_bad_model_numbers_name_the_parameter(model_cls, name, bad):
    values = {**BASE, **bad}
    with pytest.raises(ContactModelError, match=name):
        collide(model_cls(**values), 1.0, steps_per_contact=20)


def test_liggghts_limits_in_its_words():
    with pytest.raises(ContactModelError, match=r"0 <= poissonsRatio <= 0.5 required"):
        collide(Hertz(**{**BASE, "poisson_ratio": 0.51}), 1.0)
    with pytest.raises(ContactModelError, match=r"0.05 < coefficientRestitution <= 1 required"):
        collide(Hertz(**{**BASE, "restitution": 0.0}), 1.0)
    e = xr.DataArray([0.5, 0.04], dims="e")  # a batch names the offending values
    with pytest.raises(ContactModelError, match=r"got \[0.04\]"):
        collide(Hertz(restitution=e, **BASE), 1.0)
    wall = {"youngs_modulus": 2e11, "poisson_ratio": 0.7}
    with pytest.raises(ContactModelError, match="other poisson_ratio"):
        collide(Hertz(radius=1e-3, other=wall, tangential=None), 1.0, wall=True)
    assert float(collide(Hertz(**{**BASE, "poisson_ratio": 0.5}), 1.0).restitution) > 0


@pytest.mark.parametrize(
    ("name", "kwargs"),
    [
        ("phase", {"phase": np.nan}),
        ("phase", {"phase": 1.0}),
        ("phase", {"phase": -0.1}),
        ("gap", {"gap": np.nan}),
        ("gap", {"gap": -1e-6}),
        ("gap", {"gap": np.inf}),
        ("dt", {"dt": 0.0}),
        ("dt", {"dt": -1e-6}),
        ("dt", {"dt": np.nan}),
        ("dt", {"dt": np.inf}),
        ("steps_per_contact", {"steps_per_contact": 0.0}),
        ("steps_per_contact", {"steps_per_contact": np.nan}),
        ("steps_per_contact", {"steps_per_contact": np.inf}),
        ("v0", {"v0": np.nan}),
        ("v0", {"v0": 0.0}),
        ("angle", {"angle": np.nan}),
        ("angle", {"angle": np.pi / 2}),
        ("spin", {"spin": np.inf}),
    ],
)
def test_bad_collision_arguments_name_the_parameter(name, kwargs):
    args = {"v0": 1.0, **kwargs}
    with pytest.raises(ContactModelError, match=rf"^{name}"):
        collide(Hertz(**BASE), **args)


def test_large_overlap_flag_for_hertz_at_high_speed():
    with pytest.warns(UserWarning, match="10% of the radius"):
        out = collide(Hertz(restitution=0.5, **BASE), 10.0, steps_per_contact=50)
    assert bool(out.large_overlap) and float(out.max_overlap) / 1e-3 > 0.1
