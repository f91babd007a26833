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
(``docs/calibration.md`` has the table).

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
from granxr.simulation.scene import Scene

__all__ = ["calibrate", "weighted_quantile", "RESULT_FILE"]

#: the result file that :func:`calibrate` writes into its ``root``
RESULT_FILE = "calibration.nc"
_METHODS = ("gp", "smc")
_CANDIDATES = 4096  # surrogate posterior points (GP)
_CLOSEST = 3  # closest parameter sets named for an unreachable target


# ----------------------------------------------------------------------------- helpers


def weighted_quantile(values: np.ndarray, weights: np.ndarray, q: Sequence[float]) -> np.ndarray:
    """Quantiles ``q`` of ``values`` under normalised ``weights`` (midpoint interpolation).

    Examples
    --------
    >>> weighted_quantile(np.array([1.0, 2.0, 3.0, 4.0]), np.ones(4), [0.5]).tolist()
    [2.5]
    >>> weighted_quantile(np.array([1.0, 2.0]), np.array([0.0, 1.0]), [0.1, 0.9]).tolist()
    [2.0, 2.0]
    """
    values = np.asarray(values, dtype=float)
    weights = np.asarray(weights, dtype=float)
    keep = weights > 0
    values, weights = values[keep], weights[keep]
    order = np.argsort(values)
    values, weights = values[order], weights[order]
    cum = (np.cumsum(weights) - 0.5 * weights) / weights.sum()
    return np.interp(np.asarray(q, dtype=float), cum, values)


def _ess(w: np.ndarray) -> float:
    s = w.sum()
    return float(s * s / np.sum(w * w)) if s > 0 else 0.0


def _normalise(logw: np.ndarray) -> np.ndarray:
    logw = np.where(np.isfinite(logw), logw, -np.inf)
    if not np.isfinite(logw).any():
        return np.zeros_like(logw)
    w = np.exp(logw - logw.max())
    return w / w.sum()


def _round(value: float) -> float:
    return float(f"{value:.6g}")


# ---------------------------------------------------------------------- Gaussian process


def _matern52(a: np.ndarray, b: np.ndarray, lengths: np.ndarray) -> np.ndarray:
    d = np.sqrt(np.sum(((a[:, None, :] - b[None, :, :]) / lengths) ** 2, axis=-1)) * math.sqrt(5)
    return (1.0 + d + d * d / 3.0) * np.exp(-d)


class _GP:
    """A zero-mean GP on standardised outputs, with known per-point noise plus a fitted
    nugget; Matérn 5/2 with one length per input (inputs in the unit cube)."""

    def __init__(self, x: np.ndarray, y: np.ndarray, noise: np.ndarray, rng, start=None) -> None:
        from scipy.optimize import minimize

        self.x = x
        self.shift = float(y.mean())
        self.scale = float(y.std()) or 1.0
        self.z = (y - self.shift) / self.scale
        self.noise = noise / self.scale**2
        d = x.shape[1]
        bounds = [(math.log(0.1), math.log(10.0))] + [(math.log(0.03), math.log(5.0))] * d
        bounds += [(math.log(1e-4), math.log(1.0))]
        starts = [np.array([0.0, *[math.log(0.3)] * d, math.log(1e-2)])]
        starts += [np.array([rng.uniform(lo, hi) for lo, hi in bounds])]
        if start is not None:  # the previous iteration's fit
            starts.append(np.clip(start, [b[0] for b in bounds], [b[1] for b in bounds]))
        best = None
        for p0 in starts:
            res = minimize(
                self._nll, p0, method="L-BFGS-B", bounds=bounds, options={"maxiter": 100}
            )
            if best is None or res.fun < best.fun:
                best = res
        self._set(best.x)

    def _unpack(self, p):
        return math.exp(2 * p[0]), np.exp(p[1:-1]), math.exp(2 * p[-1])

    def _factor(self, p, x, noise):
        amp, lengths, nugget = self._unpack(p)
        k = amp * _matern52(x, x, lengths) + np.diag(noise + nugget + 1e-10)
        return np.linalg.cholesky(k)

    def _nll(self, p) -> float:
        try:
            chol = self._factor(p, self.x, self.noise)
        except np.linalg.LinAlgError:
            return 1e25
        alpha = np.linalg.solve(chol, self.z)
        return float(0.5 * alpha @ alpha + np.log(np.diag(chol)).sum())

    def _set(self, p) -> None:
        self.p = p
        self.amp, self.lengths, self.nugget = self._unpack(p)
        self.chol = self._factor(p, self.x, self.noise)
        self.alpha = np.linalg.solve(self.chol.T, np.linalg.solve(self.chol, self.z))

    def predict(self, xs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Mean and variance (of the latent function) in output units."""
        ks = self.amp * _matern52(self.x, xs, self.lengths)
        mean = ks.T @ self.alpha
        v = np.linalg.solve(self.chol, ks)
        var = np.maximum(self.amp - np.sum(v * v, axis=0), 1e-12)
        return self.shift + self.scale * mean, var * self.scale**2

    def variance_with(self, xs: np.ndarray, extra: np.ndarray, extra_noise: float) -> np.ndarray:
        """Latent variance at ``xs`` once ``extra`` points are observed too (no outputs
        needed: a GP's variance depends on where it was observed only)."""
        x = np.vstack([self.x, extra])
        noise = np.concatenate([self.noise, np.full(len(extra), extra_noise / self.scale**2)])
        chol = self._factor(self.p, x, noise)
        v = np.linalg.solve(chol, self.amp * _matern52(x, xs, self.lengths))
        return np.maximum(self.amp - np.sum(v * v, axis=0), 1e-12) * self.scale**2


# ------------------------------------------------------------------------------ the state


class _State:
    """Everything known so far: parameter sets (unit cube), runs, and their observables."""

    def __init__(self, lows, highs, targets, n_seeds):
        self.lows, self.highs = np.asarray(lows, float), np.asarray(highs, float)
        self.names = list(targets)
        self.value = np.array([targets[t][0] for t in self.names], dtype=float)
        self.sigma = np.array([targets[t][1] for t in self.names], dtype=float)
        self.n_seeds = n_seeds
        self.sets: list[np.ndarray] = []  # physical values
        self.set_iteration: list[int] = []
        self.runs: list[dict[str, Any]] = []
        self.proposals: list[tuple[int, Any]] = []  # (number of sets drawn, proposal)

    def unit(self, theta: np.ndarray) -> np.ndarray:
        return (theta - self.lows) / (self.highs - self.lows)

    def physical(self, u: np.ndarray) -> np.ndarray:
        return self.lows + u * (self.highs - self.lows)

    def set_stats(self):
        """Per set: mean and spread over usable seeds, and their number."""
        n_sets, n_t = len(self.sets), len(self.names)
        obs = [[] for _ in range(n_sets)]
        for r in self.runs:
            if r["usable"]:
                obs[r["set"]].append(r["observed"])
        mean = np.full((n_sets, n_t), np.nan)
        spread = np.full((n_sets, n_t), np.nan)
        count = np.array([len(o) for o in obs], dtype=int)
        for i, o in enumerate(obs):
            if o:
                a = np.asarray(o)
                mean[i] = a.mean(axis=0)
                if len(o) > 1:
                    spread[i] = a.std(axis=0, ddof=1)
        return mean, spread, count

    def model_noise(self) -> np.ndarray:
        """Pooled standard deviation across seeds, per target (0 without replicates)."""
        mean, spread, count = self.set_stats()
        dof = np.clip(count - 1, 0, None)
        if dof.sum() == 0:
            return np.zeros(len(self.names))
        var = np.nansum(np.where(dof[:, None] > 0, spread**2, 0.0) * dof[:, None], axis=0)
        return np.sqrt(var / dof.sum())


# ------------------------------------------------------------------------------- methods


def _sobol(n: int, d: int, seed: int, skip: int = 0) -> np.ndarray:
    from scipy.stats import qmc

    sampler = qmc.Sobol(d, scramble=True, seed=seed)
    if skip:
        sampler.fast_forward(skip)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)  # "balance properties" for n != 2**m
        return sampler.random(n)


class _GPMethod:
    name = "gp"

    def __init__(self, d: int, random_state: int) -> None:
        self.candidates = _sobol(_CANDIDATES, d, random_state + 1)
        self.models: list[_GP] | None = None

    def posterior(self, state: _State, rng):
        mean, _, count = state.set_stats()
        ok = count > 0
        noise = state.model_noise()
        if ok.sum() < 2:
            self.models = None
            w = np.full(len(self.candidates), 1.0 / len(self.candidates))
            return self.candidates, w, np.full(len(state.names), np.nan)
        x = state.unit(np.asarray(state.sets))[ok]
        starts = [gp.p for gp in self.models] if self.models else [None] * len(state.names)
        self.models = [_GP(x, mean[ok, t], noise[t] ** 2 / count[ok], rng, starts[t])
                       for t in range(len(state.names))]  # fmt: skip
        logw = np.zeros(len(self.candidates))
        for t, gp in enumerate(self.models):
            mu, var = gp.predict(self.candidates)
            total = state.sigma[t] ** 2 + noise[t] ** 2 + var
            logw += -0.5 * (mu - state.value[t]) ** 2 / total - 0.5 * np.log(total)
        return self.candidates, _normalise(logw), None

    def predict(self, state: _State, u: np.ndarray) -> np.ndarray:
        if self.models is None:
            return np.full(len(state.names), np.nan)
        return np.array([float(gp.predict(u[None, :])[0][0]) for gp in self.models])

    def propose(self, state: _State, weights: np.ndarray, k: int, rng, iteration: int):
        if self.models is None:  # not enough usable sets yet: keep filling the box
            return _sobol(k, len(state.lows), iteration + 1000 * (len(state.sets) + 1))
        noise = state.model_noise()
        scale = state.sigma**2 + noise**2
        chosen: list[np.ndarray] = []
        taken = state.unit(np.asarray(state.sets))
        for _ in range(k):
            extra = np.vstack([taken, *chosen]) if chosen else taken
            score = np.zeros(len(self.candidates))
            for t, gp in enumerate(self.models):
                if chosen:
                    var = gp.variance_with(self.candidates, np.asarray(chosen),
                                           noise[t] ** 2 / state.n_seeds)  # fmt: skip
                else:
                    var = gp.predict(self.candidates)[1]
                score += var / scale[t]
            score *= weights
            # never a point on top of one already run or chosen
            dist = np.min(np.abs(self.candidates[:, None, :] - extra[None, :, :]).max(-1), 1)
            score[dist < 1e-6] = -1.0
            chosen.append(self.candidates[int(np.argmax(score))])
        return np.asarray(chosen)


class _SMCMethod:
    name = "smc"

    def __init__(self, d: int, random_state: int, ess_fraction: float = 0.5) -> None:
        self.d = d
        self.ess_fraction = ess_fraction
        self.usable: np.ndarray | None = None

    @staticmethod
    def _density(u: np.ndarray, proposal) -> np.ndarray:
        if proposal is None:  # the uniform prior on the unit cube
            return np.ones(len(u))
        from scipy.stats import norm

        centres, weights, h = proposal
        z = (u[:, None, :] - centres[None, :, :]) / h
        mass = norm.cdf((1 - centres) / h) - norm.cdf(-centres / h)
        comp = np.prod(norm.pdf(z) / (h * mass[None, :, :]), axis=-1)
        return comp @ weights

    def _log_likelihood(self, state: _State, mean, count) -> np.ndarray:
        noise = state.model_noise()
        logl = np.zeros(len(mean))
        for t in range(len(state.names)):
            total = state.sigma[t] ** 2 + noise[t] ** 2 * (1 + 1 / np.maximum(count, 1))
            logl += -0.5 * (mean[:, t] - state.value[t]) ** 2 / total - 0.5 * np.log(total)
        return logl

    def _weights(self, state: _State, beta: float = 1.0):
        mean, _, count = state.set_stats()
        ok = count > 0
        u = state.unit(np.asarray(state.sets))
        total = sum(n for n, _ in state.proposals)
        q = sum(n / total * self._density(u, p) for n, p in state.proposals)
        logw = beta * self._log_likelihood(state, mean, count) - np.log(q)
        logw[~ok] = -np.inf
        return u, _normalise(logw), mean, ok

    def posterior(self, state: _State, rng):
        u, w, mean, ok = self._weights(state)
        self._pred = np.nansum(np.where(ok[:, None], mean, 0.0) * w[:, None], axis=0)
        return u, w, None

    def predict(self, state: _State, u: np.ndarray) -> np.ndarray:
        return self._pred

    def propose(self, state: _State, weights: np.ndarray, k: int, rng, iteration: int):
        from scipy.stats import truncnorm

        n_ok = int(np.count_nonzero(weights))
        if n_ok < 2:
            return _sobol(k, self.d, iteration + 1000 * (len(state.sets) + 1)), None
        # temper the likelihood so the proposal rests on enough sets (GrainLearning's
        # adaptive sigma); bisection on the exponent, a bounded number of passes
        lo, hi = 0.0, 1.0
        u, w, _, _ = self._weights(state, 1.0)
        if _ess(w) < self.ess_fraction * n_ok:
            for _ in range(40):
                mid = 0.5 * (lo + hi)
                u, w, _, _ = self._weights(state, mid)
                lo, hi = (mid, hi) if _ess(w) >= self.ess_fraction * n_ok else (lo, mid)
            u, w, _, _ = self._weights(state, lo)
        mean = w @ u
        std = np.sqrt(np.maximum(w @ (u - mean) ** 2, 0.0))
        h = np.maximum(1.06 * std * max(_ess(w), 1.0) ** (-1 / (self.d + 4)), 0.02)
        keep = w > 0
        centres, cw = u[keep], w[keep] / w[keep].sum()
        pick = rng.choice(len(centres), size=k, p=cw)
        c = centres[pick]
        a, b = (0 - c) / h, (1 - c) / h
        draws = truncnorm.rvs(a, b, loc=c, scale=h, random_state=rng)
        return np.atleast_2d(draws), (centres, cw, np.broadcast_to(h, centres.shape).copy())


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
