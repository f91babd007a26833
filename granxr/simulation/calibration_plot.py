"""Figures of a calibration (:func:`granxr.simulation.calibrate`): convergence and posterior.

matplotlib is imported when a figure is drawn, never on ``import granxr``.

Examples
--------
>>> import matplotlib
>>> matplotlib.use("Agg")
>>> from granxr.simulation.calibration_synthetic import example_calibration
>>> fit = example_calibration(0.4)
>>> len(plot_convergence(fit, truth={"friction": 0.4})), len(plot_posterior(fit))
(1, 1)
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np
import xarray as xr

__all__ = ["plot_convergence", "plot_posterior"]


def _panels(fit: xr.Dataset, axes: Any) -> list[tuple[Any, str]]:
    """``(axes, parameter name)`` pairs: one panel per parameter of ``fit``, on new axes or
    on the ``axes`` given (one per parameter)."""
    import matplotlib.pyplot as plt

    names = [str(p) for p in fit.parameter.values]
    if axes is None:
        _, axes = plt.subplots(1, len(names), figsize=(4.2 * len(names), 3.2), squeeze=False)
        axes = axes[0]
    axes = list(np.atleast_1d(axes))
    if len(axes) != len(names):
        raise ValueError(f"need {len(names)} axes (one per parameter), got {len(axes)}")
    return list(zip(axes, names, strict=True))


def plot_convergence(fit: xr.Dataset, *, truth: Mapping[str, float] | None = None,
                     axes: Any = None) -> list:  # fmt: skip
    """The estimate and its credible band against the number of runs, one panel per parameter.

    Parameters
    ----------
    fit : xarray.Dataset
        A :func:`~granxr.simulation.calibrate` result.
    truth : mapping, optional
        Known values by parameter name, drawn as dashed lines.
    axes : sequence of matplotlib Axes, optional
        One per parameter; new ones by default.

    Returns
    -------
    list of matplotlib Axes

    Examples
    --------
    >>> import matplotlib
    >>> matplotlib.use("Agg")
    >>> from granxr.simulation.calibration_synthetic import example_calibration
    >>> ax, = plot_convergence(example_calibration(0.4), truth={"friction": 0.4})
    >>> ax.get_xlabel()
    'LIGGGHTS runs'
    """
    panels = _panels(fit, axes)
    runs = fit.runs.values
    for ax, name in panels:
        p = fit.sel(parameter=name)
        ax.fill_between(runs, p.lower.values, p.upper.values, alpha=0.3,
                        label=f"{fit.attrs.get('credible', 0.95):.0%} interval")  # fmt: skip
        ax.plot(runs, p.estimate.values, "o-", label="estimate")
        if truth and name in truth:
            ax.axhline(truth[name], color="k", ls="--", lw=1, label="truth")
        ax.set_ylim(float(p.prior_low), float(p.prior_high))
        ax.set_xlabel("LIGGGHTS runs")
        ax.set_ylabel(name)
        ax.legend(fontsize="small")
    return [ax for ax, _ in panels]


def plot_posterior(fit: xr.Dataset, *, iteration: int = -1, bins: int = 40,
                   axes: Any = None) -> list:  # fmt: skip
    """Marginal posterior of each parameter (weighted histogram), the credible bounds, and
    the parameter sets run (ticks at the bottom).

    Parameters
    ----------
    fit : xarray.Dataset
        A :func:`~granxr.simulation.calibrate` result.
    iteration : int
        Which iteration's posterior (default the last).
    bins : int
        Histogram bins over the prior range.
    axes : sequence of matplotlib Axes, optional
        One per parameter.

    Returns
    -------
    list of matplotlib Axes

    Examples
    --------
    >>> import matplotlib.pyplot as plt
    >>> plt.switch_backend("Agg")
    >>> from granxr.simulation.calibration_synthetic import example_calibration
    >>> fig, ax = plt.subplots()
    >>> plot_posterior(example_calibration(0.3), iteration=0, axes=[ax])[0].get_ylabel()
    'posterior density'
    """
    panels = _panels(fit, axes)
    step = fit.isel(iteration=iteration)
    w = step.posterior_weight.values
    for ax, name in panels:
        p = step.sel(parameter=name)
        lo, hi = float(p.prior_low), float(p.prior_high)
        ax.hist(fit.posterior_point.sel(parameter=name).values, bins=bins, range=(lo, hi),
                weights=w, density=True, alpha=0.6)  # fmt: skip
        for bound in (float(p.lower), float(p.upper)):
            ax.axvline(bound, color="C1", ls=":")
        ax.axvline(float(p.estimate), color="C1", label="estimate")
        done = fit.set_iteration.values <= int(step.iteration)
        ax.plot(fit.value.sel(parameter=name).values[done], np.zeros(done.sum()), "|k", ms=12,
                label="sets run")  # fmt: skip
        ax.set_xlim(lo, hi)
        ax.set_xlabel(name)
        ax.set_ylabel("posterior density")
        ax.legend(fontsize="small")
    return [ax for ax, _ in panels]
