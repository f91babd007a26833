"""Whole-scene work-precision: LIGGGHTS at several time steps, errors, order, failed runs."""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest

from granxr.errors import SweepError
from granxr.simulation.scene import Insertion, Output, Stage, example_scene
from granxr.simulation.timestep_benchmark import (
    _order_of,
    observed_order,
    plot_work_precision,
    rescaled_parameters,
    work_precision,
)

OBSERVABLES = ["final_kinetic_energy", "packing_fraction"]


def tiny_scene():
    """30 soft grains poured into the example box for 0.06 s (6000 steps of 1e-5 s): at a
    time step of 1 ms or more, more than a third of them are lost (every seed tried)."""
    scene = example_scene(stages=(Stage("insert", 6000, outputs=(Output("particles", 1000),),
                                        name="fill"),))  # fmt: skip
    return scene.replace_path("insertion.count", 30)


@pytest.fixture(scope="module")
def swept(tmp_path_factory):
    """One sweep of 3 time steps x 2 seeds, plus a time step so large that grains are lost."""
    root = tmp_path_factory.mktemp("wp")
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        wp = work_precision(tiny_scene(), [2e-5, 1e-5, 4e-5, 1e-3], OBSERVABLES, seeds=[1, 2],
                            root=root, progress=False)  # fmt: skip
    return wp, caught


@pytest.mark.liggghts
def test_structure_and_errors(swept):
    wp, _ = swept
    assert wp.dt.values.tolist() == [1e-5, 2e-5, 4e-5, 1e-3]  # sorted, finest first
    assert wp.seed.values.tolist() == [1, 2]
    for name in OBSERVABLES:
        assert wp[name].dims == ("dt", "seed")
        assert wp[f"{name}_error"].dims == ("dt", "seed")
        assert wp[f"{name}_spread"].dims == ("dt",)
        assert wp[f"{name}_order"].dims == ()
        assert "note" in wp[f"{name}_order"].attrs
        good = wp[f"{name}_error"].isel(dt=slice(0, 3))
        assert (good.isel(dt=0) == 0).all()  # the finest run is the reference
        assert np.isfinite(good).all() and (good >= 0).all()
        # the error is |value - value at the finest dt| of the same seed
        v = wp[name].values
        np.testing.assert_allclose(good.values, np.abs(v[:3] - v[0]))
    # the same simulated time at every dt
    assert wp.steps.values.tolist() == [6000, 3000, 1500, 60]
    assert (wp.cpu_time.isel(dt=slice(0, 3)) > 0).all()
    np.testing.assert_allclose(wp.fraction_rayleigh * wp.attrs["rayleigh_time"], wp.dt)
    assert wp.attrs["rayleigh_dt"] == pytest.approx(0.2 * wp.attrs["rayleigh_time"])
    # the advice is the scene's dt="auto"
    assert wp.attrs["recommend_timestep_dt"] == pytest.approx(_auto_dt(tiny_scene()), rel=1e-12)


def _auto_dt(scene):
    from granxr.simulation.deck import resolve_timestep

    return resolve_timestep(scene.replace(dt="auto"))[0]


@pytest.mark.liggghts
def test_cpu_time_is_the_logged_loop_time(swept):
    from granxr.io.log import read_log

    wp, _ = swept
    run = wp.isel(dt=1, seed=0)
    log = read_log(f"{run.workdir.item()}/log.liggghts")
    assert float(run.cpu_time) == pytest.approx(float((log.loop_time * log.nprocs).sum()))
    assert int(log.step[-1]) == 3000  # 6000 steps of 1e-5 s are 3000 of 2e-5 s


@pytest.mark.liggghts
def test_failed_runs_are_recorded_excluded_and_reported(swept):
    wp, caught = swept
    coarse = wp.sel(dt=1e-3)
    assert coarse.status.values.tolist() == ["lost_particles", "lost_particles"]
    assert (coarse.counted == 0).all() and (wp.counted.isel(dt=slice(0, 3)) == 1).all()
    for name in OBSERVABLES:
        assert np.isnan(coarse[name]).all() and np.isnan(coarse[f"{name}_error"]).all()
        assert np.isnan(coarse[f"{name}_spread"])
    assert wp.attrs["failed_runs"] == 2
    assert "dt=0.001 s, seed 1: lost_particles" in wp.attrs["failed"]
    messages = [str(w.message) for w in caught if w.category is RuntimeWarning]
    assert any("2 of 8 runs excluded" in m and "lost" in m for m in messages)


@pytest.mark.liggghts
def test_plot_marks_the_rules(swept):
    import matplotlib

    matplotlib.use("Agg")
    wp, _ = swept
    axes = plot_work_precision(wp)
    assert len(axes) == 2
    labels = [line.get_label() for line in axes[0].lines]
    assert any(lab.startswith("recommend_timestep: dt=") for lab in labels)
    assert any("T_Rayleigh: dt=" in lab for lab in labels)
    with pytest.raises(KeyError, match="not an observable"):
        plot_work_precision(wp, ["angle"])
    import matplotlib.pyplot as plt

    plt.close("all")


@pytest.mark.liggghts
def test_no_usable_finest_run_is_an_error(tmp_path):
    # every run at 1e-3 s loses grains, so nothing can be measured
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        with pytest.raises(SweepError, match="no usable run at the finest") as info:
            work_precision(tiny_scene(), [1e-3, 2e-3], ["final_kinetic_energy"],
                           root=tmp_path, progress=False)  # fmt: skip
    assert info.value.result.status.values.tolist() == ["lost_particles", "lost_particles"]


def test_an_observable_that_raises_is_excluded(tmp_path, monkeypatch):
    """Without LIGGGHTS: a fake sweep; the observable fails on one run."""
    import xarray as xr

    from granxr.simulation import sweeps

    def fake_sweep(scene, params, **kw):
        n = len(params["dt"])
        analyze = kw["analyze"]
        run = xr.Dataset({"status": ("run", ["ok"] * n), "error": ("run", [""] * n),
                          "elapsed": ("run", [1.0] * n),
                          "workdir": ("run", [str(tmp_path / f"r{i}") for i in range(n)]),
                          "analysis_error": ("run", ["", "", "ValueError: boom"])},
                         coords={"name": ("run", [f"r{i}" for i in range(n)])})  # fmt: skip
        del analyze
        final = xr.Dataset({"f": ("run", [1.0, 1.5, np.nan])})
        return xr.DataTree.from_dict({"/": run, "final": final})

    monkeypatch.setattr(sweeps, "sweep", fake_sweep)
    with pytest.warns(RuntimeWarning, match="1 of 3 runs excluded"):
        wp = work_precision(example_scene(), [1e-5, 2e-5, 4e-5], {"f": lambda system: 0.0},
                            root=tmp_path, progress=False)  # fmt: skip
    assert wp.counted.values.tolist() == [1, 1, 0]
    assert wp.message.values[2] == "analyze: ValueError: boom"
    assert wp.f_error.values[:2].tolist() == [0.0, 0.5] and math.isnan(wp.f_error.values[2])
    assert np.isnan(wp.cpu_time).all()  # no log: unknown, not zero
    assert not wp.f_order.attrs["established"]


@pytest.mark.parametrize(
    ("dts", "match"),
    [
        ([], "at least two time steps"),
        ([1e-5], "at least two time steps"),
        ([1e-5, 0.0], "finite and > 0"),
        ([1e-5, -2e-5], "finite and > 0"),
        ([1e-5, float("nan")], "finite and > 0"),
        ([1e-5, 1e-5], "repeat"),
        ("1e-5", "list of time steps"),
        ([1e-5, 3e-5], "not a whole number"),
    ],
)
def test_bad_time_steps(tmp_path, dts, match):
    with pytest.raises(SweepError, match=match):
        work_precision(example_scene(), dts, OBSERVABLES, root=tmp_path)
    assert not any(tmp_path.iterdir())  # refused before any run


@pytest.mark.parametrize(
    ("observables", "match"),
    [
        (["porosity"], "unknown observable 'porosity'"),
        ([], "at least one observable"),
        (["discharge_rate"], "needs a plane"),
        ({"ke": 3.0}, "not callable"),
        ({"bad name": lambda s: 0.0}, "identifier"),
        ([lambda s: 0.0], "mapping"),
    ],
)
def test_bad_observables(tmp_path, observables, match):
    with pytest.raises(SweepError, match=match):
        work_precision(example_scene(), [1e-5, 2e-5], observables, root=tmp_path)
    assert not any(tmp_path.iterdir())


def test_what_cannot_be_rescaled_is_refused(tmp_path):
    staged = example_scene(stages=(Stage("insert", 3000, name="fill", dt=2e-6),))
    with pytest.raises(SweepError, match="sets its own dt"):
        work_precision(staged, [1e-5, 2e-5], OBSERVABLES, root=tmp_path)
    extra = example_scene(stages=(Stage("insert", 3000, name="fill",
                                        extra_commands=("compute ke all ke/atom",)),))  # fmt: skip
    with pytest.raises(SweepError, match="extra_commands"):
        work_precision(extra, [1e-5, 2e-5], OBSERVABLES, root=tmp_path)
    with pytest.raises(SweepError, match="distinct"):
        work_precision(example_scene(), [1e-5, 2e-5], OBSERVABLES, seeds=[1, 1], root=tmp_path)


def test_rescaled_parameters_keep_the_simulated_time():
    rate = example_scene(insertion=Insertion("rate", region=example_scene().insertion.region,
                                             count=50, rate=5000.0))  # fmt: skip
    p = rescaled_parameters(rate, [1e-5, 2.5e-6])
    # the deck's default insert_every (5 ms) made explicit, then rescaled
    assert p["insertion.insert_every"] == [500, 2000]
    assert p["stages[0].steps"] == [3000, 12000]
    assert rate.replace_path("insertion.insert_every", 500).to_deck() == rate.to_deck()
    # thermo output may be rounded (it does not change the physics); outputs may not
    every600 = example_scene(stages=(Stage("insert", 3000, outputs=(Output("particles", 600),)),))
    p = rescaled_parameters(every600, [1e-5, 6e-5])
    assert p["stages[0].outputs[0].every"] == [600, 100] and p["thermo_every"] == [100, 17]


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_observed_order_recovers_a_known_order(seed):
    rng = np.random.default_rng(seed)
    p, f0, c = rng.uniform(0.5, 4.0), rng.normal(), rng.uniform(0.5, 2.0)
    h = np.sort(rng.uniform(0.1, 1.0, 3))
    assert observed_order(h, f0 + c * h**p) == pytest.approx(p, rel=1e-8)
    # the Richardson estimate of the finest value's error and the extrapolation
    dts = np.array([h[0], h[1], h[2], 2 * h[2]])
    values = (f0 + c * dts**p)[:, None]
    out = _order_of(list(dts), values, seeds_given=False)
    assert out["established"] == 1
    assert out["finest_error"] == pytest.approx(c * h[0] ** p, rel=1e-6)
    assert out["extrapolated"] == pytest.approx(f0, abs=1e-6 * c)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_order_within_seed_noise_is_not_established(seed):
    rng = np.random.default_rng(seed)
    dts = [1.0, 2.0, 4.0]
    values = 1.0 + 1e-3 * np.array(dts)[:, None] + rng.normal(0, 1.0, (3, 6))
    out = _order_of(dts, values, seeds_given=True)
    assert out["established"] == 0 and "not established" in out["note"]
    assert math.isnan(out["finest_error"])
    # differences that do not shrink: no order at all
    out = _order_of(dts, np.array([[1.0], [3.0], [2.0]]), seeds_given=False)
    assert math.isnan(out["order"]) and "monotonically" in out["note"]


def test_public_name_is_the_function():
    import granxr.simulation.timestep_benchmark  # noqa: F401
    from granxr import simulation

    assert simulation.work_precision.__name__ == "work_precision"
    assert callable(simulation.plot_work_precision)
