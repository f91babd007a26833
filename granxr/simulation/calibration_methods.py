"""The pieces :func:`granxr.simulation.calibrate` is built on: weighted quantiles, the
Gaussian-process surrogate, the state of the runs so far, and the two methods (``"gp"``,
``"smc"``) that choose the next parameter sets.

Examples
--------
>>> weighted_quantile(np.array([1.0, 2.0, 3.0]), np.ones(3), [0.5]).tolist()
[2.0]
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Sequence
from typing import Any

import numpy as np

__all__ = ["weighted_quantile"]

_CANDIDATES = 4096  # surrogate posterior points (GP)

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
