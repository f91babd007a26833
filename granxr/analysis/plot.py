"""Quick matplotlib plots: histograms, time series, particle snapshots, image slices.

matplotlib is imported inside each function, so importing this module (or
``granxr``) does not load it. Every function draws on ``ax`` when given (a new
figure otherwise) and returns the Axes; labels come from the xarray
``long_name`` and ``units`` attributes.

Examples
--------
>>> import matplotlib
>>> matplotlib.use("Agg")
>>> from granxr.testing import make_trajectory
>>> from granxr.analysis.plot import snapshot
>>> ax = snapshot(make_trajectory(n_particles=20, n_frames=1).isel(frame=0), color="type")
>>> len(ax.collections)
1
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any, Literal

import numpy as np
import xarray as xr

if TYPE_CHECKING:  # matplotlib is imported only when a function draws
    from matplotlib.axes import Axes

__all__ = ["histogram", "time_series", "snapshot", "image"]

_AXES = ("x", "y", "z")


def _axes(ax: Axes | None) -> Axes:
    if ax is not None:
        return ax
    import matplotlib.pyplot as plt

    return plt.figure().add_subplot()


def _label(obj: Any, fallback: str = "") -> str:
    attrs = getattr(obj, "attrs", {})
    name = attrs.get("long_name") or getattr(obj, "name", None) or fallback
    units = attrs.get("units")
    return f"{name} ({units})" if units and units != "1" else str(name)


def histogram(
    data: xr.DataArray | np.ndarray,
    *,
    bins: int | np.ndarray = 50,
    ax: Axes | None = None,
    density: bool = False,
    log: bool = False,
    **kwargs: Any,
) -> Axes:
    """Histogram of all finite values (e.g. contact overlaps, radii, velocities).

    Parameters
    ----------
    data : xarray.DataArray or ndarray
        Values of any shape; NaN (absent particles) are dropped.
    bins : int or ndarray
        As in :func:`numpy.histogram`.
    ax : matplotlib Axes, optional
        Where to draw.
    density : bool
        Normalise to a probability density.
    log : bool
        Logarithmic count axis.
    **kwargs
        Passed to :meth:`matplotlib.axes.Axes.hist`.

    Returns
    -------
    matplotlib.axes.Axes

    Examples
    --------
    >>> import matplotlib
    >>> matplotlib.use("Agg")
    >>> from granxr.testing import make_trajectory
    >>> ax = histogram(make_trajectory(n_particles=50, n_frames=2).radius, bins=10)
    >>> len(ax.patches)
    10
    """
    ax = _axes(ax)
    values = np.asarray(data.values if isinstance(data, xr.DataArray) else data, float).ravel()
    values = values[np.isfinite(values)]
    ax.hist(values, bins=bins, density=density, log=log, **kwargs)
    ax.set_xlabel(_label(data, "value"))
    ax.set_ylabel("probability density" if density else "count")
    return ax


def time_series(
    data: xr.DataArray | xr.Dataset,
    *,
    x: Literal["time", "frame", "timestep"] | None = None,
    ax: Axes | None = None,
    **kwargs: Any,
) -> Axes:
    """Line plot of ``(frame)``-indexed results (one line per other coordinate value).

    Parameters
    ----------
    data : xarray.DataArray or Dataset
        A ``(frame)`` or ``(frame, other)`` array (e.g. ``wall_collisions``),
        or a Dataset whose ``(frame)`` variables are drawn as separate lines
        (e.g. ``kinetic_energy``).
    x : {'time', 'frame', 'timestep'}, optional
        Horizontal coordinate; default ``time`` when present, else ``frame``.
    ax : matplotlib Axes, optional
        Where to draw.
    **kwargs
        Passed to :meth:`matplotlib.axes.Axes.plot`.

    Returns
    -------
    matplotlib.axes.Axes

    Examples
    --------
    >>> import matplotlib
    >>> matplotlib.use("Agg")
    >>> from granxr.testing import make_trajectory
    >>> from granxr.analysis.temporal import kinetic_energy
    >>> ax = time_series(kinetic_energy(make_trajectory(n_particles=5, n_frames=4)))
    >>> len(ax.lines)
    3
    """
    ax = _axes(ax)
    if isinstance(data, xr.Dataset):
        lines = [
            (str(name), data[name]) for name in data.data_vars if data[name].dims == ("frame",)
        ]
        if not lines:
            raise ValueError("time_series needs (frame) variables in the Dataset")
    elif isinstance(data, xr.DataArray):
        if "frame" not in data.dims or data.ndim > 2:
            raise ValueError(
                f"time_series needs a (frame) or (frame, other) array, got {data.dims}"
            )
        if data.ndim == 1:
            lines = [(None, data)]
        else:
            other = next(d for d in data.dims if d != "frame")
            lines = [(f"{other}={v}", data.sel({other: v})) for v in data[other].values]
    else:
        raise TypeError(f"time_series needs an xarray object, got {type(data).__name__}")
    first = lines[0][1]
    if x is None:
        x = "time" if "time" in first.coords else "frame"
    if x not in first.coords:
        raise ValueError(f"no coordinate {x!r} to plot against; have {list(first.coords)}")
    given = kwargs.pop("label", None)
    for label, line in lines:
        label = given if given is not None and len(lines) == 1 else label
        ax.plot(np.asarray(line[x].values), np.asarray(line.values), label=label, **kwargs)
    ax.set_xlabel(_label(first[x], x))
    ax.set_ylabel(
        _label(first)
        if len(lines) == 1 or isinstance(data, xr.DataArray)
        else first.attrs.get("units", "")
    )
    if len(lines) > 1:
        ax.legend()
    return ax


def snapshot(
    ds: xr.Dataset,
    *,
    axis: Literal["x", "y", "z"] = "z",
    slab: tuple[float, float] | None = None,
    color: str | None = None,
    ax: Axes | None = None,
    cmap: str = "viridis",
    **kwargs: Any,
) -> Axes:
    """Projection of one frame onto a plane, every particle a circle of its radius.

    Parameters
    ----------
    ds : xarray.Dataset
        One frame (no ``frame`` dim, or a single frame) with ``x, y, z, radius``.
    axis : {'x', 'y', 'z'}
        Viewing direction (the axis projected away); the nearest particles are
        drawn on top.
    slab : (float, float), optional
        Only particles with centres in ``lo <= axis <= hi``.
    color : str, optional
        Variable to colour by (``"type"``, ``"vz"``, ...).
    ax : matplotlib Axes, optional
        Where to draw.
    cmap : str
        Colour map for ``color``.
    **kwargs
        Passed to :class:`matplotlib.collections.EllipseCollection`.

    Returns
    -------
    matplotlib.axes.Axes

    Examples
    --------
    >>> import matplotlib
    >>> matplotlib.use("Agg")
    >>> from granxr.testing import cubic_lattice
    >>> ax = snapshot(cubic_lattice("sc", cells=2).isel(frame=0), axis="y")
    >>> ax.get_xlabel(), ax.get_ylabel()
    ('x (m)', 'z (m)')
    """
    from matplotlib.collections import EllipseCollection

    if "frame" in ds.dims:
        if ds.sizes["frame"] != 1:
            raise ValueError("snapshot draws one frame; select it with ds.isel(frame=k)")
        ds = ds.isel(frame=0)
    k = _AXES.index(axis) if axis in _AXES else None
    if k is None:
        raise ValueError(f"axis must be 'x', 'y' or 'z', got {axis!r}")
    u, v = [d for d in range(3) if d != k]
    pos = np.stack([np.asarray(ds[a].values, float) for a in _AXES], axis=1)
    radius = np.asarray(ds["radius"].values, float)
    keep = np.all(np.isfinite(pos), axis=1) & np.isfinite(radius)
    if slab is not None:
        keep &= (pos[:, k] >= slab[0]) & (pos[:, k] <= slab[1])
    order = np.argsort(pos[keep, k])  # far first, near last (looking down the axis)
    p, r = pos[keep][order], radius[keep][order]
    ax = _axes(ax)
    circles = EllipseCollection(
        2 * r,
        2 * r,
        np.zeros_like(r),
        units="xy",
        offsets=p[:, [u, v]],
        offset_transform=ax.transData,
        cmap=cmap,
        **kwargs,
    )
    if color is not None:
        values = np.asarray(ds[color].values, float)[keep][order]
        circles.set_array(values)
        ax.figure.colorbar(circles, ax=ax, label=_label(ds[color], color))
    ax.add_collection(circles)
    if len(r):
        ax.set_xlim(np.min(p[:, u] - r), np.max(p[:, u] + r))
        ax.set_ylim(np.min(p[:, v] - r), np.max(p[:, v] + r))
    ax.set_aspect("equal")
    units = ds["x"].attrs.get("units", "m")
    ax.set_xlabel(f"{_AXES[u]} ({units})")
    ax.set_ylabel(f"{_AXES[v]} ({units})")
    return ax


def image(img: xr.DataArray, *, ax: Axes | None = None, cmap: str = "gray", **kwargs: Any) -> Axes:
    """Show a 2-D image (e.g. :func:`granxr.analysis.imaging.slice_image`) in physical units.

    Parameters
    ----------
    img : xarray.DataArray
        2-D ``(row_axis, column_axis)`` with evenly spaced coordinates.
    ax : matplotlib Axes, optional
        Where to draw.
    cmap : str
        Colour map.
    **kwargs
        Passed to :meth:`matplotlib.axes.Axes.imshow`.

    Returns
    -------
    matplotlib.axes.Axes

    Examples
    --------
    >>> import matplotlib
    >>> matplotlib.use("Agg")
    >>> from granxr.testing import cubic_lattice
    >>> from granxr.analysis.imaging import slice_image
    >>> img = slice_image(cubic_lattice("sc", cells=2).isel(frame=0), 0.25, 0.25,
    ...                   resolution=0.05)
    >>> [round(v, 6) + 0.0 for v in image(img).images[0].get_extent()]
    [0.0, 2.0, 0.0, 2.0]
    """
    if img.ndim != 2:
        raise ValueError(f"image needs a 2-D DataArray, got dims {img.dims}")
    row, col = img.dims
    ax = _axes(ax)

    def bounds(c):
        c = np.asarray(img[c].values, float) if c in img.coords else np.arange(img.sizes[c])
        step = c[1] - c[0] if len(c) > 1 else 1.0
        return float(c[0] - step / 2), float(c[-1] + step / 2)

    (x0, x1), (y0, y1) = bounds(col), bounds(row)
    ax.imshow(
        np.asarray(img.values, float),
        origin="lower",
        extent=[x0, x1, y0, y1],
        cmap=cmap,
        interpolation="nearest",
        **kwargs,
    )
    ax.set_xlabel(_label(img[col], col) if col in img.coords else col)
    ax.set_ylabel(_label(img[row], row) if row in img.coords else row)
    if "long_name" in img.attrs:
        ax.set_title(img.attrs["long_name"])
    return ax
