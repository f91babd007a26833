"""Calibration: fit DEM parameters to measured bulk behaviour, with credible intervals.

:func:`calibrate` chooses parameter sets iteratively from the results so far and runs each
set for several seeds through :func:`granxr.simulation.sweep` (one sweep per iteration,
``root/iteration-000``, ``root/iteration-001``...). The spread of an observable across
seeds is the model noise. Two methods are available:

- ``"gp"`` (default): a Gaussian-process surrogate per target (Matérn 5/2, hyperparameters
  by maximum marginal likelihood) turns the runs into a posterior over the whole prior box;
  the next parameter sets maximise the posterior-weighted surrogate variance (greedy batch,
  the variance updated for the sets already chosen).
- ``"smc"``: sequential Bayesian importance resampling as in GrainLearning: importance
  weights of every run so far (against the mixture of the proposals that drew them), and a
  truncated Gaussian mixture of the (tempered) weighted sets as the next proposal.

``benchmarks/bench_calibration.py`` measures both on a closed-form forward model; the GP
reaches a given accuracy with several times fewer runs, hence the default
(``docs/calibration.md`` has the table). On a tiny real LIGGGHTS heap
(``benchmarks/bench_calibration_real.py``), whose angle is noisy against its range,
the GP needs as many runs as a grid sweep or more (grid / GP 0.4-0.9).

Runs complete with the same deck are cached by the sweep, and the choice of the next runs
is deterministic (``random_state``), so a killed calibration re-run with the same ``root``
reruns only what was missing.

Examples
--------
>>> from granxr.simulation.calibration_synthetic import repose_angle, synthetic_sweep
>>> from granxr.simulation.scene import example_scene
>>> import tempfile
>>> target = float(repose_angle(0.4))
>>> fit = calibrate(example_scene(), {"species[0].material.friction": (0.05, 1.0)},
...                 {"angle": (target, 0.5)}, analyze=None, seeds=(1, 2, 3), budget=36,
...                 root=tempfile.mkdtemp(), run_sweep=synthetic_sweep(), progress=False)
>>> last = fit.isel(iteration=-1).sel(parameter="friction")
>>> bool(last.lower < 0.4 < last.upper), fit.attrs["status"]
(True, 'budget')
"""

from __future__ import annotations

import json
import math
import os
import warnings
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from granxr.errors import SceneError, SweepError
from granxr.simulation.calibration_methods import (
    _ess,
    _GPMethod,
    _round,
    _SMCMethod,
    _sobol,
    _State,
    weighted_quantile,
)
from granxr.simulation.scene import Scene

__all__ = ["calibrate", "weighted_quantile", "RESULT_FILE"]

#: the result file that :func:`calibrate` writes into its ``root``
RESULT_FILE = "calibration.nc"
_METHODS = ("gp", "smc")
_CLOSEST = 3  # closest parameter sets named for an unreachable target


# ------------------------------------------------------------------------------- running


def _check_inputs(scene, parameters, targets, seeds, seed_path, budget, batch, initial,
                  method, credible, tol):  # fmt: skip
    if not isinstance(scene, Scene):
        raise SweepError(f"calibrate needs a Scene, got {type(scene).__name__}")
    if not parameters:
        raise SweepError("calibrate needs at least one parameter {path: (low, high)}")
    if not targets:
        raise SweepError("calibrate needs at least one target {name: (value, sigma)}")
    if method not in _METHODS:
        raise SweepError(f"method must be one of {_METHODS}, got {method!r}")
    for path, bounds in parameters.items():
        if path == seed_path:
            raise SweepError(f"{path!r} is the seed path; it cannot be calibrated")
        try:
            low, high = (float(b) for b in bounds)
        except (TypeError, ValueError):
            raise SweepError(f"parameter {path!r} needs (low, high), got {bounds!r}") from None
        if not (math.isfinite(low) and math.isfinite(high) and low < high):
            raise SweepError(f"parameter {path!r} needs finite bounds low < high, "
                             f"got ({low!r}, {high!r})")  # fmt: skip
        scene.get_path(path)
        for value in (low, high):
            try:
                scene.replace_path(path, value)
            except SceneError as exc:
                raise SceneError(f"parameter {path!r}: the bound {value!r} is not valid for "
                                 f"the scene: {exc}") from None  # fmt: skip
    for name, spec in targets.items():
        try:
            value, sigma = (float(v) for v in spec)
        except (TypeError, ValueError):
            raise SweepError(f"target {name!r} needs (value, sigma), got {spec!r}") from None
        if not (math.isfinite(value) and math.isfinite(sigma) and sigma > 0):
            raise SweepError(f"target {name!r} needs a finite value and sigma > 0, "
                             f"got ({value!r}, {sigma!r})")  # fmt: skip
    seeds = list(seeds)
    if not seeds or len(set(seeds)) != len(seeds):
        raise SweepError(f"seeds must be a non-empty list of distinct values, got {seeds!r}")
    for s in seeds:
        scene.replace_path(seed_path, s)
    for label, n in (("budget", budget), ("batch", batch), ("initial", initial)):
        if isinstance(n, bool) or not isinstance(n, int) or n < 1:
            raise SweepError(f"{label} must be a positive integer, got {n!r}")
    if initial < 2:
        raise SweepError(f"initial must be at least 2 parameter sets, got {initial}")
    if budget < initial * len(seeds):
        raise SweepError(
            f"budget={budget} runs is less than the initial design "
            f"({initial} sets x {len(seeds)} seeds = {initial * len(seeds)} runs)"
        )
    if not 0 < credible < 1:
        raise SweepError(f"credible must be in (0, 1), got {credible!r}")
    if tol is not None and not (isinstance(tol, (int, float)) and tol > 0):
        raise SweepError(f"tol must be a positive number or None, got {tol!r}")
    return seeds


def _run_iteration(state, new_sets, iteration, *, scene, paths, seeds, seed_path, analyze,
                   run_sweep, root, sweep_kw):  # fmt: skip
    """Run every new set for every seed (one sweep), and record each run."""
    params: dict[str, list] = {p: [] for p in paths}
    params[seed_path] = []
    first = len(state.sets)
    for theta in new_sets:
        state.sets.append(theta)
        state.set_iteration.append(iteration)
        for seed in seeds:
            for p, v in zip(paths, theta, strict=True):
                params[p].append(float(v))
            params[seed_path].append(seed)
    folder = Path(root) / f"iteration-{iteration:03d}"
    tree = run_sweep(scene, params, mode="zip", root=folder, errors="report", analyze=analyze,
                     resume=True, **sweep_kw)  # fmt: skip
    ds = tree.ds
    final = tree["final"].to_dataset() if "final" in tree.children else None
    n = ds.sizes["run"]
    if n != len(new_sets) * len(seeds):
        raise SweepError(f"the sweep in {folder} returned {n} runs, expected "
                         f"{len(new_sets) * len(seeds)}")  # fmt: skip
    analysis = ds["analysis_error"].values if "analysis_error" in ds else [""] * n
    ok_runs = 0
    for j in range(n):
        status = str(ds.status.values[j])
        error = str(ds.error.values[j])
        if analysis[j]:
            error = f"analyze: {analysis[j]}"
        observed = np.full(len(state.names), np.nan)
        if final is not None:
            for t, name in enumerate(state.names):
                if name in final:
                    observed[t] = float(final[name].values[j])
        usable = status in ("ok", "cached") and not analysis[j]
        if usable:
            ok_runs += 1
            if not np.isfinite(observed).all():
                bad = [m for m, v in zip(state.names, observed, strict=True) if not np.isfinite(v)]
                usable = False
                error = f"observable {', '.join(bad)} is not a finite number"
        state.runs.append({"set": first + j // len(seeds), "seed": seeds[j % len(seeds)],
                           "name": f"{folder.name}/{ds.name.values[j]}", "status": status,
                           "error": error, "workdir": str(ds.workdir.values[j]),
                           "observed": observed, "usable": usable})  # fmt: skip
    if final is not None and ok_runs:
        missing = [t for t in state.names if t not in final]
        if missing:
            given = sorted(k for k in final.data_vars)
            raise SweepError(f"analyze returned no value for target(s) {missing} in {folder} "
                             f"(the runs have {given})")  # fmt: skip
    elif ok_runs and final is None:
        raise SweepError(f"analyze returned nothing for the runs in {folder}")


def _summary(method, state, credible, rng):
    points, w, _ = method.posterior(state, rng)
    theta = state.physical(points)
    tail = (1 - credible) / 2
    est = theta.T @ w
    lo = np.array([weighted_quantile(theta[:, j], w, [tail])[0] for j in range(theta.shape[1])])
    hi = np.array([weighted_quantile(theta[:, j], w, [1 - tail])[0]
                   for j in range(theta.shape[1])])  # fmt: skip
    return points, w, est, lo, hi


def calibrate(
    scene: Scene,
    parameters: Mapping[str, tuple[float, float]],
    targets: Mapping[str, tuple[float, float]],
    analyze: Callable | Mapping[str, Callable] | None,
    *,
    seeds: Sequence[int] = (1, 2, 3),
    seed_path: str = "seed",
    budget: int = 60,
    batch: int = 2,
    initial: int | None = None,
    method: str = "gp",
    credible: float = 0.95,
    tol: float | None = None,
    root: str | os.PathLike = "calibration/",
    workers: int = 2,
    nprocs_per_run: int = 1,
    client: Any = None,
    partition: bool = False,
    timeout: float | None = None,
    random_state: int = 0,
    run_sweep: Callable | None = None,
    progress: bool | None = None,
):
    """Fit scene parameters to measured targets, choosing each next run from the results.

    Parameters
    ----------
    scene : Scene
        The base scene.
    parameters : mapping
        Parameter path → ``(low, high)``: a uniform prior, e.g.
        ``{"species[0].material.friction": (0.05, 1.0)}``. Both bounds are applied to the
        scene before any run, so a value outside the material's valid range (friction < 0,
        restitution outside (0, 1]) is refused with :class:`~granxr.errors.SceneError`.
    targets : mapping
        Observable name → ``(measured value, its standard deviation)``.
    analyze : callable or mapping
        How each run is measured: a mapping ``{name: f(system) -> number}`` of observables
        (:mod:`granxr.simulation.observables`, or any function of the run's system
        DataTree), or the sweep's ``analyze(result) -> {name: number}``. Every target name
        must be among what it returns. ``None`` only with a ``run_sweep`` that measures.
    seeds : sequence of int
        Every parameter set runs once per seed; the spread across seeds is the model noise
        (pooled over the sets). With one seed the noise is taken as zero (with a warning).
    seed_path : str
        The scene path the seeds go to (the scene's ``seed``, from which LIGGGHTS'
        insertion seeds derive).
    budget : int
        The most LIGGGHTS runs (parameter sets × seeds, failed runs included).
    batch : int
        Parameter sets per iteration after the first.
    initial : int, optional
        Parameter sets of the first, space-filling (Sobol) iteration; default
        ``max(4, 2 * len(parameters) + 2)``.
    method : {"gp", "smc"}
        Gaussian-process surrogate (default) or sequential importance resampling (see the
        module notes and ``docs/calibration.md`` for the measured comparison).
    credible : float
        Probability of the credible intervals (central).
    tol : float, optional
        Stop early once the estimate and both interval bounds of every parameter moved by
        less than ``tol`` times its prior width in one iteration (status ``converged``).
    root : path
        The calibration directory: ``root/iteration-NNN/<run>`` and the result
        ``root/calibration.nc`` (replaced on every call). Re-running with the same ``root``
        reuses every completed run.
    workers, nprocs_per_run, client, partition, timeout
        Where and how runs execute, as in :func:`granxr.simulation.sweep`.
    random_state : int
        Seed of the design and of the method's random choices.
    run_sweep : callable, optional
        The sweep function (default :func:`granxr.simulation.sweep`); another function
        with its signature and result, e.g.
        :func:`granxr.simulation.calibration_synthetic.synthetic_sweep`, exercises the
        method on a closed-form model without LIGGGHTS.
    progress : bool, optional
        The sweeps' progress bars.

    Returns
    -------
    xarray.Dataset
        Coordinates ``parameter``, ``target``, ``set`` (parameter sets), ``run``, ``iteration``
        and ``point`` (posterior points). Variables: ``value(set, parameter)``,
        ``set_iteration(set)``, ``mean``/``spread(set, target)`` over usable seeds,
        ``n_usable(set)``; per run ``run_set``, ``run_seed``, ``run_name``, ``run_status``,
        ``run_error``, ``run_workdir``, ``usable`` and ``observed(run, target)``;
        ``target_value``, ``target_sigma``, ``model_noise``, ``reachable`` per target;
        per iteration ``estimate``, ``lower``, ``upper`` (credible bounds) ``(iteration,
        parameter)``, ``predicted(iteration, target)``, ``runs(iteration)`` (cumulative),
        ``ess(iteration)``; the prior ``prior_low``, ``prior_high(parameter)``; the
        posterior ``posterior_point(point, parameter)`` with
        ``posterior_weight(iteration, point)``. ``attrs["status"]``: ``converged``,
        ``budget`` or ``unreachable``; ``attrs["message"]`` says why.

    Raises
    ------
    SceneError
        A parameter bound or seed the scene refuses (before any run).
    SweepError
        Bad arguments (before any run); a target that ``analyze`` does not return; no usable
        run at all (the partial result is in the exception's ``result``).

    Warns
    -----
    RuntimeWarning
        Runs failed or gave no finite observable (they are excluded and listed in
        ``run_status``/``run_error``); a target outside what the prior reaches (naming the
        closest runs); one seed only.

    Examples
    --------
    >>> import tempfile
    >>> from granxr.simulation.calibration_synthetic import repose_angle, synthetic_sweep
    >>> from granxr.simulation.scene import example_scene
    >>> fit = calibrate(example_scene(), {"species[0].material.friction": (0.05, 1.0)},
    ...                 {"angle": (float(repose_angle(0.3)), 0.5)}, analyze=None,
    ...                 budget=30, root=tempfile.mkdtemp(), run_sweep=synthetic_sweep(),
    ...                 progress=False)
    >>> fit.sizes["set"], int(fit.runs[-1]), fit.attrs["method"]
    (10, 30, 'gp')
    >>> abs(float(fit.estimate.isel(iteration=-1).sel(parameter="friction")) - 0.3) < 0.05
    True
    """
    from granxr.simulation.sweeps import coordinate_names

    if initial is None:
        initial = max(4, 2 * len(parameters) + 2)
    seeds = _check_inputs(scene, parameters, targets, seeds, seed_path, budget, batch,
                          initial, method, credible, tol)  # fmt: skip
    if analyze is None and run_sweep is None:
        raise SweepError("calibrate needs analyze= (observables of each run)")
    if isinstance(analyze, Mapping):
        from granxr.simulation.observables import analyzer

        analyze = analyzer(analyze)
    if run_sweep is None:
        from granxr.simulation.sweeps import sweep as run_sweep
    if len(seeds) == 1:
        warnings.warn("calibrate: one seed per parameter set, so the model noise is taken "
                      "as zero; the credible intervals hold the target's sigma only",
                      RuntimeWarning, stacklevel=2)  # fmt: skip
    paths = list(parameters)
    lows = [float(parameters[p][0]) for p in paths]
    highs = [float(parameters[p][1]) for p in paths]
    state = _State(lows, highs, {t: tuple(map(float, v)) for t, v in targets.items()},
                   len(seeds))  # fmt: skip
    rng = np.random.default_rng(random_state)
    d = len(paths)
    algo = _GPMethod(d, random_state) if method == "gp" else _SMCMethod(d, random_state)
    sweep_kw = {"workers": workers, "nprocs_per_run": nprocs_per_run, "client": client,
                "partition": partition, "timeout": timeout, "progress": progress}  # fmt: skip
    root = Path(root).absolute()
    history: list[dict[str, Any]] = []
    unit_sets = _sobol(initial, d, random_state)
    proposal = None
    status, message = "budget", ""
    iteration = 0
    # every pass spends at least len(seeds) runs of the budget, so the loop is bounded
    while True:
        new = np.asarray([[_round(v) for v in state.physical(u)] for u in unit_sets])
        state.proposals.append((len(new), proposal))
        _run_iteration(state, new, iteration, scene=scene, paths=paths, seeds=seeds,
                       seed_path=seed_path, analyze=analyze, run_sweep=run_sweep, root=root,
                       sweep_kw=sweep_kw)  # fmt: skip
        fit_rng = np.random.default_rng([random_state, iteration])
        points, w, est, lo, hi = _summary(algo, state, credible, fit_rng)
        history.append({"weights": w, "points": points, "estimate": est, "lower": lo,
                        "upper": hi, "runs": len(state.runs), "ess": _ess(w),
                        "predicted": algo.predict(state, state.unit(est))})  # fmt: skip
        if not any(r["usable"] for r in state.runs):
            message = f"no usable run in {root}"
            result = _result(state, history, paths, coordinate_names(paths), seeds, seed_path,
                             algo.name, "failed", message, credible, budget, root,
                             random_state)  # fmt: skip
            exc = SweepError(
                f"calibrate: {message}; first error: "
                f"{state.runs[0]['error'] or state.runs[0]['status']}"
            )
            exc.result = result
            raise exc
        if tol is not None and len(history) > 1:
            prev, cur = history[-2], history[-1]
            width = state.highs - state.lows
            moved = max(np.max(np.abs(cur[k] - prev[k]) / width)
                        for k in ("estimate", "lower", "upper"))  # fmt: skip
            if moved < tol:
                status = "converged"
                message = f"estimate and interval moved by {moved:.3g} < tol={tol} of the prior"
                break
        k = min(batch, (budget - len(state.runs)) // len(seeds))
        if k < 1:
            message = f"budget of {budget} runs spent ({len(state.runs)} runs)"
            break
        iteration += 1
        if algo.name == "gp":
            unit_sets, proposal = algo.propose(state, w, k, rng, iteration), None
        else:
            unit_sets, proposal = algo.propose(state, w, k, rng, iteration)
    failed = [r for r in state.runs if not r["usable"]]
    if failed:
        warnings.warn(f"calibrate: {len(failed)} of {len(state.runs)} runs excluded "
                      f"(failed or no finite observable), e.g. {failed[0]['name']}: "
                      f"{failed[0]['error'] or failed[0]['status']}",
                      RuntimeWarning, stacklevel=2)  # fmt: skip
    unreachable = _unreachable(state, paths)
    if unreachable:
        status = "unreachable"
        message = "; ".join(unreachable)
        warnings.warn(f"calibrate: {message}", RuntimeWarning, stacklevel=2)
    result = _result(state, history, paths, coordinate_names(paths), seeds, seed_path,
                     algo.name, status, message, credible, budget, root,
                     random_state)  # fmt: skip
    from granxr.io.export.netcdf import write_netcdf

    write_netcdf(result, root / RESULT_FILE, overwrite=True, progress=False)
    return result


def _unreachable(state: _State, paths) -> list[str]:
    """A message per target that no parameter set comes within 2 sigma of."""
    from granxr.simulation.sweeps import coordinate_names

    mean, _, count = state.set_stats()
    ok = count > 0
    if not ok.any():
        return []
    noise = state.model_noise()
    names = coordinate_names(paths)
    out = []
    for t, name in enumerate(state.names):
        m = mean[ok, t]
        sd = math.sqrt(state.sigma[t] ** 2 + noise[t] ** 2)
        if m.min() - 2 * sd <= state.value[t] <= m.max() + 2 * sd:
            continue
        order = np.argsort(np.abs(m - state.value[t]))[:_CLOSEST]
        sets = np.flatnonzero(ok)[order]
        closest = ", ".join(
            "(" + ", ".join(f"{names[p]}={state.sets[i][j]:.4g}" for j, p in enumerate(paths))
            + f": {name}={mean[i, t]:.4g})" for i in sets
        )  # fmt: skip
        out.append(f"target {name!r} = {state.value[t]:.4g} ± {state.sigma[t]:.3g} is outside "
                   f"what the prior reaches (the runs gave {m.min():.4g} to {m.max():.4g}, "
                   f"model noise {noise[t]:.3g}); closest sets: {closest}")  # fmt: skip
    return out


def _result(state, history, paths, names, seeds, seed_path, method, status, message,
            credible, budget, root, random_state):  # fmt: skip
    import xarray as xr

    mean, spread, count = state.set_stats()
    noise = state.model_noise()
    pnames = [names[p] for p in paths]
    n_points = max(len(h["weights"]) for h in history)
    weights = np.zeros((len(history), n_points))
    for i, h in enumerate(history):
        weights[i, : len(h["weights"])] = h["weights"]
    points = history[-1]["points"]
    runs = state.runs
    reach = np.ones(len(state.names), dtype=bool)
    for t, name in enumerate(state.names):
        reach[t] = not any(f"target {name!r}" in m for m in _unreachable(state, paths))

    def per_iter(key):
        return (("iteration", "parameter"), np.array([h[key] for h in history]))

    ds = xr.Dataset(
        {
            "value": (("set", "parameter"), np.asarray(state.sets, dtype=float)),
            "set_iteration": ("set", np.asarray(state.set_iteration, dtype=np.int64)),
            "mean": (("set", "target"), mean),
            "spread": (("set", "target"), spread),
            "n_usable": ("set", count.astype(np.int64)),
            "run_set": ("run", np.array([r["set"] for r in runs], dtype=np.int64)),
            "run_seed": ("run", np.array([r["seed"] for r in runs], dtype=np.int64)),
            "run_name": ("run", np.array([r["name"] for r in runs], dtype=str)),
            "run_status": ("run", np.array([r["status"] for r in runs], dtype=str)),
            "run_error": ("run", np.array([r["error"] for r in runs], dtype=str)),
            "run_workdir": ("run", np.array([r["workdir"] for r in runs], dtype=str)),
            "usable": (
                "run",
                np.array([r["usable"] for r in runs], dtype=np.int8),
                {"long_name": "1 if the run counts, 0 if excluded"},
            ),
            "observed": (("run", "target"), np.array([r["observed"] for r in runs])),
            "prior_low": ("parameter", state.lows),
            "prior_high": ("parameter", state.highs),
            "target_value": ("target", state.value),
            "target_sigma": ("target", state.sigma),
            "model_noise": (
                "target",
                noise,
                {"long_name": "pooled standard deviation across seeds"},
            ),
            "reachable": ("target", reach.astype(np.int8)),
            "estimate": per_iter("estimate"),
            "lower": per_iter("lower"),
            "upper": per_iter("upper"),
            "predicted": (
                ("iteration", "target"),
                np.array([h["predicted"] for h in history]),
                {"long_name": "observables predicted at the estimate"},
            ),
            "runs": ("iteration", np.array([h["runs"] for h in history], dtype=np.int64)),
            "ess": ("iteration", np.array([h["ess"] for h in history])),
            "posterior_point": (("point", "parameter"), state.physical(points)),
            "posterior_weight": (("iteration", "point"), weights),
        },  # fmt: skip
        coords={
            "parameter": np.asarray(pnames, dtype=str),
            "parameter_path": ("parameter", np.asarray(paths, dtype=str)),
            "target": np.asarray(state.names, dtype=str),
            "iteration": np.arange(len(history)),
            "set": np.arange(len(state.sets)),
            "run": np.arange(len(runs)),
            "point": np.arange(len(points)),
        },
        attrs={
            "method": method,
            "status": status,
            "message": message,
            "credible": float(credible),
            "budget": int(budget),
            "seeds": json.dumps(
                [int(s) if isinstance(s, (int, np.integer)) else str(s) for s in seeds]
            ),  # fmt: skip
            "seed_path": seed_path,
            "root": str(root),
            "random_state": int(random_state),
        },
    )
    return ds
