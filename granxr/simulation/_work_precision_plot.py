"""The work-precision plot (:func:`plot_work_precision`): error against LIGGGHTS CPU time,
with the time-step rules marked on each curve.

Re-exported by :mod:`granxr.simulation.timestep_benchmark`, its public home.
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from granxr.simulation._work_precision_dts import RAYLEIGH_FRACTION


def _marks(ds):
    """(label, dt) of the advice and the Rayleigh rule."""
    return [
        ("recommend_timestep", ds.attrs.get("recommend_timestep_dt", math.nan)),
        (f"{ds.attrs.get('rayleigh_fraction', RAYLEIGH_FRACTION):g} T_Rayleigh",
         ds.attrs.get("rayleigh_dt", math.nan)),
    ]  # fmt: skip


def _on_curve(dt_mark, dts, x, y):
    """The point of the (log-log) curve x(dt), y(dt) at dt_mark; None outside it."""
    keep = np.isfinite(x) & np.isfinite(y) & (x > 0) & (y > 0)
    if keep.sum() < 2 or not math.isfinite(dt_mark):
        return None
    ld, lx, ly = np.log(dts[keep]), np.log(x[keep]), np.log(y[keep])
    t = math.log(dt_mark)
    if not ld.min() <= t <= ld.max():
        return None
    return float(np.exp(np.interp(t, ld, lx))), float(np.exp(np.interp(t, ld, ly)))


def plot_work_precision(ds, observables: Sequence[str] | None = None, *, axes: Any = None) -> list:
    """Error against CPU time, one panel per observable, with the time-step rules marked.

    Each run is a faint point; the line joins the medians over seeds (cpu time, error) in
    order of dt, each labelled with its dt. The finest run (error 0 by definition) is drawn
    at its Richardson error estimate when the order is established, and left out otherwise.
    The ``recommend_timestep`` advice and the Rayleigh-fraction rule are marked where they
    fall on the curve (interpolated in log dt), or named in the legend as outside the
    measured range. With seeds, a dotted line is the median spread over seeds: errors
    below it are within the scatter of a chaotic system.

    Parameters
    ----------
    ds : xarray.Dataset
        A :func:`work_precision` result.
    observables : sequence of str, optional
        Which (default: all).
    axes : sequence of matplotlib Axes, optional
        One per observable; new ones by default.

    Returns
    -------
    list of matplotlib Axes

    Examples
    --------
    >>> import tempfile, warnings, matplotlib
    >>> matplotlib.use("Agg")
    >>> from granxr.simulation.scene import example_scene
    >>> from granxr.simulation.timestep_benchmark import work_precision
    >>> with warnings.catch_warnings():
    ...     warnings.simplefilter("ignore")
    ...     wp = work_precision(example_scene(), [1e-5, 2e-5, 4e-5], ["final_kinetic_energy"],
    ...                         root=tempfile.mkdtemp(), progress=False)
    >>> ax, = plot_work_precision(wp)
    >>> ax.get_xlabel(), ax.get_xscale(), ax.get_yscale()
    ('LIGGGHTS CPU time per run (s)', 'log', 'log')
    """
    import matplotlib.pyplot as plt
    from matplotlib.ticker import FuncFormatter, LogLocator

    names = list(observables) if observables is not None else json.loads(ds.attrs["observables"])
    for name in names:
        if f"{name}_error" not in ds:
            raise KeyError(f"{name!r} is not an observable of this result "
                           f"(it has {json.loads(ds.attrs['observables'])})")  # fmt: skip
    if axes is None:
        _, axes = plt.subplots(1, len(names), figsize=(4.6 * len(names), 5.4), squeeze=False,
                               layout="constrained")  # fmt: skip
        axes = axes[0]
    axes = list(np.atleast_1d(axes))
    if len(axes) != len(names):
        raise ValueError(f"need {len(names)} axes (one per observable), got {len(axes)}")
    dts = ds.dt.values
    for ax, name in zip(axes, names, strict=True):
        err, cpu = ds[f"{name}_error"], ds.cpu_time.where(ds.counted == 1)
        if "seed" in err.dims:
            ax.plot(cpu.values.ravel(), err.values.ravel(), ".", color="0.6", ms=4,
                    label="each run")  # fmt: skip
            err_m = err.median("seed", skipna=True).values
            cpu_m = cpu.median("seed", skipna=True).values
        else:
            err_m, cpu_m = err.values.astype(float), cpu.values.astype(float)
        y = err_m.copy()
        order = ds[f"{name}_order"]
        finest = float(ds[f"{name}_finest_error"])
        if order.attrs.get("established") and finest > 0:
            y[0] = finest
            ax.plot(cpu_m[:1], y[:1], "o", mfc="none", color="C0",
                    label="finest dt: Richardson estimate")  # fmt: skip
        else:
            y[0] = np.nan
        keep = np.isfinite(y) & np.isfinite(cpu_m) & (y > 0) & (cpu_m > 0)
        ax.plot(cpu_m[keep], y[keep], "o-", color="C0",
                label="median over seeds" if "seed" in err.dims else "error")  # fmt: skip
        for dt, xv, yv in zip(dts[keep], cpu_m[keep], y[keep], strict=True):
            ax.annotate(f"{dt:.2g}", (xv, yv), textcoords="offset points", xytext=(4, 4),
                        fontsize=7)  # fmt: skip
        if f"{name}_spread" in ds:
            spread = float(np.nanmedian(ds[f"{name}_spread"].values))
            if math.isfinite(spread) and spread > 0:
                ax.axhline(spread, color="0.4", ls=":", lw=1, label="spread over seeds")
        for (label, dt_mark), style in zip(_marks(ds), (("C3", "*"), ("C2", "D")),
                                           strict=True):  # fmt: skip
            point = _on_curve(dt_mark, dts, cpu_m, y)
            text = f"{label}: dt={dt_mark:.3g} s"
            if point is None:
                ax.plot([], [], style[1], color=style[0], label=f"{text} (outside the curve)")
            else:
                ax.plot(*point, style[1], color=style[0], ms=11, label=text)
        positive = keep.any() or ("seed" in err.dims and bool((err > 0).any()))
        if not positive:
            ax.text(0.5, 0.5, "no nonzero error to draw", transform=ax.transAxes, ha="center")
        ax.set(xscale="log", yscale="log" if positive else "linear", title=name,
               xlabel="LIGGGHTS CPU time per run (s)", ylabel=f"|error| of {name}")  # fmt: skip
        # minor ticks at 2 and 5 only, labelled plainly: no overlapping labels
        ax.xaxis.set_minor_locator(LogLocator(subs=(2.0, 5.0)))
        ax.xaxis.set_minor_formatter(FuncFormatter(lambda v, _: f"{v:g}"))
        # below the panel: the legend, titled with what the order test found
        legend = ax.legend(fontsize=7, loc="upper center", bbox_to_anchor=(0.5, -0.2),
                           title=_wrap(order.attrs.get("note", "")) or None,
                           title_fontsize=6.5, frameon=False)  # fmt: skip
        legend.get_title().set_color("0.3")
    return axes


def _wrap(text: str, width: int = 60) -> str:
    import textwrap

    return "\n".join(textwrap.wrap(text, width))
