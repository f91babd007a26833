"""calibrate(): recovery on a closed-form model, bad input, failed runs, NetCDF, resume, and
a validation on real LIGGGHTS heaps."""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest
import xarray as xr

from granxr.errors import SceneError, SweepError
from granxr.simulation import observables
from granxr.simulation.calibration import RESULT_FILE, calibrate
from granxr.simulation.calibration_scenes import HEAP_CENTER, heap_scene
from granxr.simulation.calibration_synthetic import repose_angle, synthetic_model, synthetic_sweep
from granxr.simulation.scene import example_scene

FRICTION = "species[0].material.friction"
RESTITUTION = "species[0].material.restitution"
PRIOR = {FRICTION: (0.05, 1.0)}


def _target(mu=0.4, sigma=0.5):
    return {"angle": (float(repose_angle(mu)), sigma)}


def _fit(tmp_path, **kw):
    kw.setdefault("run_sweep", synthetic_sweep())
    kw.setdefault("targets", _target())
    kw.setdefault("parameters", PRIOR)
    return calibrate(
        example_scene(),
        kw.pop("parameters"),
        kw.pop("targets"),
        None,
        root=tmp_path,
        progress=False,
        **kw,
    )


def _final(fit):
    return fit.isel(iteration=-1).sel(parameter="friction")


@pytest.mark.parametrize("random_state", [0, 1, 2])
@pytest.mark.parametrize(("method", "budget"), [("gp", 48), ("smc", 72)])
def test_recovers_friction_within_its_credible_interval(tmp_path, method, budget, random_state):
    fit = _fit(tmp_path, method=method, budget=budget, random_state=random_state, batch=4)
    last = _final(fit)
    assert float(last.lower) < 0.4 < float(last.upper)
    assert abs(float(last.estimate) - 0.4) < 0.05
    # the interval is informative: far narrower than the prior
    assert float(last.upper - last.lower) < 0.4
    assert int(fit.runs[-1]) <= budget and fit.attrs["status"] == "budget"
    # every set ran for every seed, and the runs are all counted
    assert fit.sizes["run"] == 3 * fit.sizes["set"] == int(fit.runs[-1])
    # the interval of the GP is close to the analytic posterior (noise 0.8 deg, sigma 0.5)
    if method == "gp":
        slope = 38.0 / 0.25 * math.exp(-0.4 / 0.25)
        half = 1.96 * math.hypot(0.5, 0.8) / slope
        assert float(last.upper - last.lower) == pytest.approx(2 * half, rel=0.5)


def test_model_noise_is_the_spread_across_seeds(tmp_path):
    fit = _fit(tmp_path, budget=60, seeds=(1, 2, 3, 4))
    assert float(fit.model_noise.sel(target="angle")) == pytest.approx(0.8, rel=0.3)
    spread = fit.spread.sel(target="angle")
    direct = [np.std(fit.observed.sel(target="angle").values[fit.run_set.values == s], ddof=1)
              for s in range(fit.sizes["set"])]  # fmt: skip
    np.testing.assert_allclose(spread.values, direct)


def test_one_seed_warns_that_the_noise_is_zero(tmp_path):
    with pytest.warns(RuntimeWarning, match="one seed"):
        fit = _fit(tmp_path, budget=8, seeds=(1,))
    assert float(fit.model_noise[0]) == 0.0


def test_tol_stops_early_when_the_estimate_settles(tmp_path):
    fit = _fit(tmp_path, budget=300, tol=0.02)
    assert fit.attrs["status"] == "converged" and int(fit.runs[-1]) < 300
    assert "tol" in fit.attrs["message"]


def _never(*args, **kwargs):
    raise AssertionError("a run was started")


@pytest.mark.parametrize(
    ("path", "bounds"),
    [(FRICTION, (-0.1, 0.5)), (RESTITUTION, (0.0, 0.9)), (RESTITUTION, (0.5, 1.2))],
)
def test_bounds_outside_the_material_range_are_refused_before_any_run(tmp_path, path, bounds):
    with pytest.raises(SceneError, match=r"out of range"):
        _fit(tmp_path, parameters={path: bounds}, run_sweep=_never)
    assert not any(tmp_path.iterdir())


@pytest.mark.parametrize(
    ("kw", "match"),
    [
        ({"parameters": {FRICTION: (0.5, 0.1)}}, "low < high"),
        ({"parameters": {"seed": (1, 5)}}, "seed path"),
        ({"parameters": {"species[0].material.colour": (0, 1)}}, "colour"),
        ({"targets": {"angle": (30.0, 0.0)}}, "sigma > 0"),
        ({"targets": {"angle": (float("nan"), 1.0)}}, "finite"),
        ({"seeds": (1, 1)}, "distinct"),
        ({"budget": 5}, "initial design"),
        ({"method": "bayes"}, "method"),
        ({"credible": 1.5}, "credible"),
        ({"batch": 0}, "batch"),
    ],
)
def test_bad_arguments_are_refused_before_any_run(tmp_path, kw, match):
    with pytest.raises((SweepError, SceneError), match=match):
        _fit(tmp_path, run_sweep=_never, **kw)


def test_an_unreachable_target_says_so_with_the_closest_runs(tmp_path):
    with pytest.warns(RuntimeWarning, match="outside what the prior reaches") as record:
        fit = _fit(tmp_path, targets={"angle": (60.0, 0.5)}, budget=24)
    assert fit.attrs["status"] == "unreachable"
    assert int(fit.reachable.sel(target="angle")) == 0
    message = next(str(w.message) for w in record if "outside" in str(w.message))
    assert "closest sets" in message and "friction=" in message
    # the closest sets named are the highest frictions run (the angle grows with friction)
    top = f"friction={fit.value.max().item():.4g}"
    assert top in message


def test_failed_runs_are_recorded_and_excluded(tmp_path):
    model = synthetic_model()

    def flaky(values, seed):
        if seed == 2 and values[FRICTION] > 0.5:
            raise RuntimeError("ERROR: Lost atoms")
        if seed == 3 and values[FRICTION] < 0.2:
            return {"angle": float("nan")}
        return model(values, seed)

    with pytest.warns(RuntimeWarning, match="excluded"):
        fit = _fit(tmp_path, run_sweep=synthetic_sweep(flaky), budget=30)
    failed = fit.run_status.values == "failed"
    assert failed.any() and (fit.usable.values[failed] == 0).all()
    assert all("Lost atoms" in e for e in fit.run_error.values[failed])
    nan = np.isnan(fit.observed.sel(target="angle").values) & ~failed
    assert nan.any() and (fit.usable.values[nan] == 0).all()
    assert all("not a finite number" in e for e in fit.run_error.values[nan])
    # a set's statistics count its usable runs only; the budget counts every run
    counts = [int(fit.usable.values[fit.run_set.values == s].sum())
              for s in range(fit.sizes["set"])]  # fmt: skip
    assert fit.n_usable.values.tolist() == counts
    assert int(fit.runs[-1]) == fit.sizes["run"]
    last = _final(fit)
    assert float(last.lower) < 0.4 < float(last.upper)


def test_no_usable_run_raises_with_the_partial_result(tmp_path):
    def broken(values, seed):
        raise RuntimeError("ERROR: bad deck")

    with pytest.raises(SweepError, match="no usable run") as info:
        _fit(tmp_path, run_sweep=synthetic_sweep(broken), budget=30)
    assert (info.value.result.run_status.values == "failed").all()


def test_a_target_that_analyze_does_not_return_is_an_error(tmp_path):
    with pytest.raises(SweepError, match="no value for target"):
        _fit(tmp_path, targets={"height": (1.0, 0.1)})


def test_the_result_is_written_to_netcdf(tmp_path):
    fit = _fit(tmp_path, budget=18)
    with xr.open_dataset(tmp_path / RESULT_FILE) as back:
        xr.testing.assert_identical(back.load(), fit)


def test_two_parameters_and_two_targets(tmp_path):
    from granxr.simulation.calibration_synthetic import packing

    mu, mur = 0.3, 0.2
    targets = {"angle": (float(repose_angle(mu, mur)), 0.5),
               "packing": (float(packing(mu, mur)), 0.002)}  # fmt: skip
    prior = {FRICTION: (0.05, 1.0), "species[0].material.rolling_friction": (0.0, 0.5)}
    fit = _fit(tmp_path, parameters=prior, targets=targets, budget=60, batch=3)
    last = fit.isel(iteration=-1)
    for name, truth in (("friction", mu), ("rolling_friction", mur)):
        p = last.sel(parameter=name)
        assert float(p.lower) < truth < float(p.upper), name


# ------------------------------------------------------------------------ observables


def test_observables_of_a_system_tree_and_analyzer():
    from granxr.testing import make_trajectory

    ds = make_trajectory(n_particles=30, n_frames=2, seed=0)
    tree = xr.DataTree.from_dict({"particles": ds})
    ke = observables.final_kinetic_energy()
    assert ke(tree) == ke(ds) == pytest.approx(float(ds.gran.kinetic_energy().total[-1]))
    z = observables.mean_coordination()(tree)
    assert z == pytest.approx(float(ds.isel(frame=[-1]).gran.coordination().mean()))
    with pytest.raises(TypeError, match="non-empty mapping"):
        observables.analyzer({})
    with pytest.raises(TypeError, match="not callable"):
        observables.analyzer({"a": 1})
    with pytest.raises(KeyError, match="no /particles"):
        ke(xr.DataTree())


# --------------------------------------------------------------------------- LIGGGHTS


def _synthetic_analyze(interrupt_at=None):
    """A sweep analyze that reads the run's scene (no output parsing): the closed-form angle
    plus seeded noise; raises KeyboardInterrupt (a kill) on the call ``interrupt_at``."""
    model = synthetic_model()
    calls = []

    def analyze(result):
        calls.append(result.workdir)
        if interrupt_at is not None and len(calls) == interrupt_at:
            raise KeyboardInterrupt
        values = {FRICTION: result.scene.get_path(FRICTION)}
        return {"angle": model(values, result.scene.seed)["angle"]}

    return analyze


@pytest.mark.liggghts
@pytest.mark.timeout(300)
def test_a_killed_calibration_resumes_where_it_stopped(tmp_path):
    scene = example_scene().replace_path("stages[0].steps", 200)
    kw = {"seeds": (1, 2), "budget": 12, "batch": 2, "initial": 2, "progress": False}
    reference = calibrate(scene, PRIOR, _target(), _synthetic_analyze(), root=tmp_path / "ref",
                          **kw)  # fmt: skip
    root = tmp_path / "cal"
    with pytest.raises(KeyboardInterrupt):  # killed while analysing the second iteration
        calibrate(scene, PRIOR, _target(), _synthetic_analyze(interrupt_at=6), root=root, **kw)
    assert not (root / RESULT_FILE).exists()
    resumed = calibrate(scene, PRIOR, _target(), _synthetic_analyze(), root=root, **kw)
    status = resumed.run_status.values
    # the first two iterations (8 runs) had finished: they are reused, the rest is run
    assert (status[:8] == "cached").all() and (status[8:] == "ok").all()
    np.testing.assert_array_equal(resumed.value.values, reference.value.values)
    np.testing.assert_allclose(resumed.estimate.values, reference.estimate.values)


@pytest.mark.liggghts
@pytest.mark.timeout(300)
def test_liggghts_heap_friction_is_recovered_from_a_wide_prior(tmp_path):
    """A 180-grain heap poured at friction 0.4 (its angle over 3 other seeds is the
    target) is calibrated from friction in (0.05, 1.0): 0.4 lies in the 95 % interval,
    and the interval excludes the low frictions whose heaps are visibly flatter."""
    from granxr.simulation import sweep

    scene = heap_scene()
    angle = {"angle": observables.angle_of_repose(center=HEAP_CENTER)}
    made = sweep(scene, {FRICTION: [0.4] * 3, "seed": [101, 102, 103]}, mode="zip",
                 root=tmp_path / "target", analyze=observables.analyzer(angle),
                 progress=False)  # fmt: skip
    measured = made["final"].angle.values
    assert (made.ds.status.values == "ok").all() and np.isfinite(measured).all()
    target = {"angle": (float(measured.mean()), float(measured.std(ddof=1)) / math.sqrt(3))}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # lost particles off the floor (free boundaries)
        fit = calibrate(scene, PRIOR, target, angle, seeds=(1, 2), budget=16, batch=2,
                        initial=4, root=tmp_path / "cal", progress=False)  # fmt: skip
    last = _final(fit)
    assert (fit.run_status.values == "ok").all()
    assert float(last.lower) < 0.4 < float(last.upper)
    assert float(last.lower) > 0.1


def test_the_bundled_real_calibration_of_the_notebook_is_a_valid_result():
    """tests/data/calibration/heap.nc is what notebooks/10-calibration.ipynb shows without
    LIGGGHTS: the heap calibrations it made with LIGGGHTS (12 runs each, all usable)."""
    from pathlib import Path

    path = Path(__file__).parent / "data" / "calibration" / "heap.nc"
    assert path.stat().st_size < 200_000
    with xr.open_datatree(path) as tree:
        fits = {name: tree[name].to_dataset().load() for name in ("sliding", "rolling")}
    for name, truth in (("sliding", 0.4), ("rolling", 0.3)):
        fit = fits[name]
        last = fit.isel(iteration=-1, parameter=0)
        assert fit.attrs["method"] == "gp" and fit.attrs["status"] == "budget"
        assert (fit.run_status.values == "ok").all() and int(fit.runs[-1]) == 12
        assert float(last.lower) < truth < float(last.upper), name
        np.testing.assert_allclose(fit.posterior_weight.sum("point"), 1.0, rtol=1e-5)
    assert fits["sliding"].parameter.item() == "friction"
    assert fits["rolling"].parameter.item() == "rolling_friction"
    # the same target (heaps at friction 0.4, rolling friction 0.3) for both
    assert fits["sliding"].target_value.item() == fits["rolling"].target_value.item()
    assert float(fits["sliding"].isel(iteration=-1, parameter=0).lower) > 0.1
