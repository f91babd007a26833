"""The event-located adaptive reference always returns (issue 12: no loop without progress)."""

from __future__ import annotations

import math
import os

import numpy as np
import pytest
import xarray as xr

from granxr.errors import ContactModelError
from granxr.simulation.contact import JKR, Hertz, Hooke, ThorntonNing, collide
from granxr.simulation.contact import _physics as phys
from granxr.simulation.contact.integrators import adaptive_normal_collision

BASE = dict(
    radius=1e-3, youngs_modulus=1e8, poisson_ratio=0.3, density=2500.0, characteristic_velocity=1.0
)
W = 0.05  # work of adhesion [J m-2]
TN = ThorntonNing(yield_stress=2e6, tangential=None, **BASE)
V_Y = float(TN.constants()["v_yield"])  # ~0.029 m/s: the speed unit of the sweeps below
RATIOS = (0.5, 1.5, 10.0, 100.0, 1000.0)


def _solve(model, v0, **kwargs):
    return adaptive_normal_collision(model.kernel(), float(v0), **kwargs)


@pytest.mark.timeout(30)
def test_the_calls_that_hung_return_the_thornton_curve():
    # issue 12: the yield event fired again at its own restart time, for ever
    out = collide(TN, 100 * V_Y, integrator="adaptive")
    assert float(out.restitution) == pytest.approx(0.374299, abs=1e-4)
    ratios = np.array([2.0, 10.0, 100.0])
    zero = TN.replace(surface_energy=0.0)
    e = collide(zero, xr.DataArray(ratios * V_Y, dims="v0"), integrator="adaptive")
    np.testing.assert_allclose(e.restitution.values, phys.thornton_restitution(ratios), atol=1e-4)


@pytest.mark.timeout(30)
@pytest.mark.parametrize("ratio", [1.5, 100.0])
def test_the_adhesive_calls_that_hung_tend_to_the_thornton_curve(ratio):
    tiny = TN.replace(surface_energy=1e-12)  # the adhesive branch, tending to Thornton 1997
    e = float(collide(tiny, ratio * V_Y, integrator="adaptive").restitution)
    assert e == pytest.approx(float(phys.thornton_restitution(ratio)), abs=1e-4)


@pytest.mark.timeout(30)
@pytest.mark.parametrize("rtol", [1e-12, 1e-9])
def test_thornton_ning_yield_restart_never_stalls(rtol):
    # many restart points (a hair below or above delta_y, depending on rounding): each solve
    # is elastic loading -> plastic loading -> unloading, three segments, and ends
    for r in np.geomspace(1.05, 1000.0, 10):
        res = _solve(TN, r * V_Y, rtol=rtol)
        assert res["segments"] == 3 and not res["captured"]
        assert res["restitution"] == pytest.approx(
            float(phys.thornton_restitution(r)), abs=1e-4 if rtol == 1e-12 else 1e-3
        )
    # below yield: elastic loading -> unloading, energy conserved
    res = _solve(TN, 0.5 * V_Y, rtol=rtol)
    assert res["segments"] == 2 and res["restitution"] == pytest.approx(1.0, abs=1e-6)


@pytest.mark.timeout(30)
@pytest.mark.parametrize("ratio", RATIOS)
@pytest.mark.parametrize("surface_energy", [0.0, W])
def test_thornton_ning_speed_sweep(surface_energy, ratio):
    if surface_energy:
        model = ThorntonNing(surface_energy=W, yield_ratio=0.0143, tangential=None, **BASE)
    else:
        model = TN
    res = _solve(model, ratio * V_Y)
    e = res["restitution"]
    assert not res["captured"] and res["segments"] == (2 if ratio < 1 and not surface_energy else 3)
    assert math.isfinite(e) and 0 < e <= 1 + 1e-8
    dry = 1.0 if ratio < 1 else float(phys.thornton_restitution(ratio))
    if surface_energy:  # the neck takes energy on top of the plastic work
        assert e < dry - 1e-3
    else:
        assert e == pytest.approx(dry, abs=1e-8 if ratio < 1 else 1e-4)


@pytest.mark.timeout(30)
@pytest.mark.parametrize(
    ("model", "expected"),
    [
        (Hertz(restitution=0.5, tangential=None, **BASE), 0.5),
        (Hertz(restitution=0.5, limit_force=True, tangential=None, **BASE), 0.550283),
        (Hooke(restitution=0.7, tangential=None, **BASE), 0.7),
        (Hooke(restitution=0.7, limit_force=True, tangential=None, **BASE), 0.718201),
        (JKR(surface_energy=0.0, restitution=0.9, tangential=None, **BASE), 0.9),  # = Hertz
        (JKR(surface_energy=W, restitution=0.9, tangential=None, **BASE), None),
    ],
    ids=["hertz", "hertz-limit", "hooke", "hooke-limit", "jkr-w0", "jkr"],
)
def test_other_laws_speed_sweep(model, expected):
    out = [_solve(model, r * V_Y) for r in RATIOS]
    e = np.array([o["restitution"] for o in out])
    assert all(o["segments"] == 1 and not o["captured"] for o in out)
    assert np.all(np.isfinite(e)) and np.all((e > 0) & (e <= 1))
    if expected is None:  # adhesion: below the dashpot's e, less so the faster the impact
        assert np.all(e < 0.9) and np.all(np.diff(e) > 0)
        assert e[-1] == pytest.approx(0.9, abs=2e-3)
    else:  # speed independent (the Schwager-Poeschel force-zero values with limitForce)
        np.testing.assert_allclose(e, expected, atol=1e-4)


CAPTURING = {
    "thornton-ning": ThorntonNing(surface_energy=W, yield_ratio=0.0143, tangential=None, **BASE),
    "thornton-ning-elastic": ThorntonNing(surface_energy=W, tangential=None, **BASE),  # = JKR
    "jkr": JKR(surface_energy=W, restitution=0.9, tangential=None, **BASE),
}


@pytest.mark.timeout(30)
@pytest.mark.parametrize("name", list(CAPTURING))
def test_adhesive_capture_is_detected_and_agrees_with_fixed_steps(name):
    # below the capture speed the rebound turns round while the neck holds: the solve ends at
    # that turning point (captured, e = NaN) instead of oscillating until max_time
    model = CAPTURING[name]
    res = _solve(model, 0.002)
    assert res["captured"] and math.isnan(res["restitution"])
    assert res["max_overlap"] > 0 and res["max_force"] > 0 and res["nfev"] < 5000
    assert res["segments"] == {"thornton-ning": 3, "thornton-ning-elastic": 2, "jkr": 1}[name]
    if name != "thornton-ning-elastic":  # (the same law as JKR here)
        with pytest.warns(UserWarning, match="sticking"):
            fixed = collide(model, 0.002, steps_per_contact=300, max_contact_times=5)
        assert bool(fixed.stuck)  # fixed steps see the same capture
        assert float(fixed.max_overlap) == pytest.approx(res["max_overlap"], rel=1e-2)
    if name == "jkr":
        ref = collide(model, 0.002, integrator="adaptive")  # collide flags it as stuck
        assert bool(ref.stuck) and np.isnan(float(ref.restitution))
        res = _solve(model, 0.05)  # faster, the contact separates
        assert not res["captured"] and 0 < res["restitution"] < 1


@pytest.mark.timeout(30)
def test_evaluation_bound_raises_naming_the_parameters():
    with pytest.raises(ContactModelError, match="more than 40 force evaluations") as err:
        _solve(TN, 100 * V_Y, max_evaluations=40)
    msg = str(err.value)
    for part in (
        "'thornton_ning'",
        "yield_stress=2e+06 Pa",
        "delta_y=",
        "surface_energy=0",
        f"v0={100 * V_Y:.6g}",
        "rtol=1e-12",
    ):
        assert part in msg, part
    adhesive = ThorntonNing(surface_energy=W, yield_ratio=0.0143, tangential=None, **BASE)
    with pytest.raises(ContactModelError, match=r"surface_energy=0\.05 J m-2.*v0=0\.01"):
        _solve(adhesive, 0.01, max_evaluations=100)
    with pytest.raises(ContactModelError, match=r"'hertz'.*restitution=0\.5.*rtol=1e-10"):
        _solve(Hertz(restitution=0.5, tangential=None, **BASE), 1.0, rtol=1e-10, max_evaluations=10)
    # the bound is not reached in a normal solve, which reports its evaluations
    assert _solve(TN, 100 * V_Y)["nfev"] < 5000
    for bad in (0, 1.5, True):
        with pytest.raises(ContactModelError, match="max_evaluations"):
            _solve(TN, 1.0, max_evaluations=bad)
    with pytest.raises(ContactModelError, match="max_time"):
        _solve(TN, 1.0, max_time=0.0)
    with pytest.raises(ContactModelError, match="v0"):
        _solve(TN, float("nan"))


# ---------------------------------------------------------------- issue 12: other loops
def test_cell_grid_halving_loop_does_not_stop_on_an_int64_overflow():
    from granxr.analysis._cells import _layout

    n = 1_100_000  # 2n cells per dim would be (2.2e6)^3: past int64, np.prod wrapped negative
    pts = np.random.default_rng(0).random((n, 3))
    _, _, _, ncell = _layout(pts, np.zeros(3), np.eye(3), np.zeros(3, bool), 1e-9, np.ones(3))
    assert 1 <= math.prod(int(c) for c in ncell) <= 2 * n


def test_collide_step_loop_bound_is_validated_and_reported():
    model = Hertz(restitution=0.5, tangential=None, **BASE)
    for bad in (0.0, -1.0, float("nan"), float("inf")):
        with pytest.raises(ContactModelError, match="max_contact_times"):
            collide(model, 1.0, max_contact_times=bad)
    with pytest.warns(UserWarning, match="sticking"):  # stopped mid-contact: flagged
        out = collide(model, 1.0, max_contact_times=0.3)
    assert bool(out.stuck) and float(out.restitution) == 0.0
    assert not bool(collide(model, 1.0, max_contact_times=2).stuck)


def test_binary_frame_reader_refuses_a_chunk_length_that_steps_back(tmp_path):
    import struct

    from granxr.errors import DumpFormatError
    from granxr.io.dump.binary import index_binary, read_bin_frame
    from granxr.testing import make_trajectory, write_bin_dump

    cols = ["id", "type", "x", "y", "z", "radius"]
    path = write_bin_dump(make_trajectory(12, 2, seed=7), tmp_path / "d.bin", columns=cols)
    idx = index_binary(path, os.stat(path), columns=cols)
    assert read_bin_frame(idx, 1, ["x"])["x"].shape == (12,)
    raw = bytearray((tmp_path / "d.bin").read_bytes())
    raw[int(idx.offsets[1]) : int(idx.offsets[1]) + 4] = struct.pack("<i", -1)
    (tmp_path / "d.bin").write_bytes(bytes(raw))  # changed after indexing, same size
    with pytest.raises(DumpFormatError, match="bad chunk length") as err:
        read_bin_frame(idx, 1, ["x"])
    assert err.value.frame == 1 and "d.bin" in str(err.value)
