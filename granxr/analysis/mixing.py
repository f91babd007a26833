"""Mixing of binary mixtures: Danckwerts' intensity and scale of segregation, Lacey's index.

The domain is cut into a regular grid of sample cells; the concentration of
component A in a cell is its share of the particles (by number, volume or
mass) whose centres lie in the cell. Cells holding fewer than ``min_count``
particles are left out. With ``p`` the overall concentration, ``a_c`` the
cell concentrations and ``sigma^2`` their variance (cells weighted by their
content, which is Danckwerts' point-sample variance):

* intensity of segregation ``I = sigma^2 / (p (1 - p))`` — 1 when fully
  segregated, about ``1/n`` (n particles per cell) for a random mixture
  (Danckwerts, Appl. Sci. Res. A3, 1952);
* Lacey index ``M = (sigma_0^2 - sigma^2) / (sigma_0^2 - sigma_R^2)`` with
  ``sigma_0^2 = p (1 - p)`` and ``sigma_R^2 = p (1 - p) / n`` — 0 segregated,
  1 random (Lacey, J. Appl. Chem. 4, 1954);
* scale of segregation ``S = integral of R(r) dr`` up to the first zero of the
  correlation coefficient ``R(r)`` of the concentration between cells ``r``
  apart — a length, the size of unmixed clumps (Danckwerts, 1952).

All three are per frame and lazy on dask-backed Datasets.

Examples
--------
>>> from granxr.testing import make_trajectory
>>> from granxr.analysis.mixing import lacey_index
>>> ds = make_trajectory(n_particles=400, n_frames=1, seed=0)
>>> 0.6 < float(lacey_index(ds, bins=2)[0]) < 1.4  # random types: well mixed
True
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Literal

import numpy as np
import xarray as xr

from granxr.analysis import _frames as fr

__all__ = ["segregation_intensity", "lacey_index", "scale_of_segregation"]


def _edges(ds: xr.Dataset, bins, range) -> list[np.ndarray]:
    counts = np.broadcast_to(np.asarray(bins), (3,))
    if range is None:
        first = fr.first_box_params(
            ds, "mixing measures", hint="or give range= (three (lo, hi) pairs)"
        )
        range = [(first[k], first[3 + k]) for k in np.arange(3)]
    if len(range) != 3:
        raise ValueError(f"range must hold three (lo, hi) pairs, got {range!r}")
    if np.any(counts < 1):
        raise ValueError(f"bins must be >= 1, got {bins!r}")
    return [
        np.linspace(float(lo), float(hi), int(n) + 1)
        for (lo, hi), n in zip(range, counts, strict=True)
    ]


def _cell_sums(x, y, z, a, w, edges):
    """Total weight and weight of component A per cell, shape (nx, ny, nz) each."""
    pos = np.stack([x, y, z], axis=1)
    ok = np.all(np.isfinite(pos), axis=1) & np.isfinite(w)
    total = np.histogramdd(pos[ok], bins=edges, weights=w[ok])[0]
    count = np.histogramdd(pos[ok], bins=edges)[0]
    comp = np.histogramdd(pos[ok], bins=edges, weights=(w * a)[ok])[0]
    return total, comp, count


def _variance_frame(x, y, z, a, w, *, edges, min_count, what):
    total, comp, count = _cell_sums(x, y, z, a, w, edges)
    use = (count >= min_count) & (total > 0)
    if not np.any(use):
        return np.nan
    conc = comp[use] / total[use]
    weight = total[use]
    p = np.sum(comp[use]) / np.sum(weight)
    var = np.sum(weight * (conc - p) ** 2) / np.sum(weight)
    s0 = p * (1.0 - p)
    if s0 == 0:
        return np.nan
    if what == "intensity":
        return var / s0
    n_mean = count[use].mean()
    sr = s0 / n_mean
    return (s0 - var) / (s0 - sr) if s0 > sr else np.nan


def _component_arrays(ds, component, var, by):
    if by not in ("number", "volume", "mass"):
        raise ValueError(f"by must be 'number', 'volume' or 'mass', got {by!r}")
    fr.require_variables(ds, [*fr.AXES, var], "mixing measures")
    is_a = (ds[var] == component).astype(float)
    w = fr.particle_weights(ds, by, "mixing measures", argument="by")
    return [*fr.coordinates(ds), is_a, w]


def _per_frame_scalar(func, arrays, kwargs):
    return fr.per_frame(func, arrays, [["particle"]] * len(arrays), kwargs=kwargs)


def segregation_intensity(
    ds: xr.Dataset,
    *,
    component: int = 1,
    var: str = "type",
    bins: int | Sequence[int] = 5,
    range: Sequence[tuple[float, float]] | None = None,
    by: Literal["number", "volume", "mass"] = "number",
    min_count: int = 1,
) -> xr.DataArray:
    """Danckwerts' intensity of segregation per frame (1 segregated, ~1/n random).

    Parameters
    ----------
    ds : xarray.Dataset
        Particles Dataset with ``x, y, z`` and the variable ``var``.
    component : int
        Value of ``var`` that marks component A; every other value is B.
    var : str
        Variable telling the components apart (``type`` by default).
    bins : int or sequence of 3 int
        Sample cells along x, y, z.
    range : sequence of three (lo, hi), optional
        Extent of the grid; default the box of the first frame.
    by : {'number', 'volume', 'mass'}
        What the concentration measures.
    min_count : int
        Cells with fewer particles are left out.

    Returns
    -------
    xarray.DataArray
        ``(frame)``, dimensionless.

    Examples
    --------
    >>> import numpy as np, xarray as xr
    >>> x = np.array([[0.1, 0.2, 0.3, 0.6, 0.7, 0.8]])  # type 1 left, type 2 right
    >>> ds = xr.Dataset({"x": (("frame", "particle"), x), "y": (("frame", "particle"), x * 0),
    ...                  "z": (("frame", "particle"), x * 0),
    ...                  "type": (("frame", "particle"), [[1, 1, 1, 2, 2, 2]])})
    >>> float(segregation_intensity(ds, bins=(2, 1, 1), range=[(0, 1), (-1, 1), (-1, 1)])[0])
    1.0
    """
    arrays = _component_arrays(ds, component, var, by)
    out = _per_frame_scalar(
        _variance_frame,
        arrays,
        {"edges": _edges(ds, bins, range), "min_count": int(min_count), "what": "intensity"},
    )
    out.attrs.update(long_name="intensity of segregation", units="1", component=component, by=by)
    return fr.frame_coords(ds, out.rename("segregation_intensity"))


def lacey_index(
    ds: xr.Dataset,
    *,
    component: int = 1,
    var: str = "type",
    bins: int | Sequence[int] = 5,
    range: Sequence[tuple[float, float]] | None = None,
    by: Literal["number", "volume", "mass"] = "number",
    min_count: int = 1,
) -> xr.DataArray:
    """Lacey mixing index per frame (0 segregated, 1 random).

    ``n`` in ``sigma_R^2 = p (1 - p) / n`` is the mean number of particles in
    the cells used. Parameters as in :func:`segregation_intensity`.

    Returns
    -------
    xarray.DataArray
        ``(frame)``, dimensionless.

    Examples
    --------
    >>> import numpy as np, xarray as xr
    >>> x = np.array([[0.1, 0.2, 0.3, 0.6, 0.7, 0.8]])
    >>> ds = xr.Dataset({"x": (("frame", "particle"), x), "y": (("frame", "particle"), x * 0),
    ...                  "z": (("frame", "particle"), x * 0),
    ...                  "type": (("frame", "particle"), [[1, 1, 1, 2, 2, 2]])})
    >>> float(lacey_index(ds, bins=(2, 1, 1), range=[(0, 1), (-1, 1), (-1, 1)])[0])
    0.0
    """
    arrays = _component_arrays(ds, component, var, by)
    out = _per_frame_scalar(
        _variance_frame,
        arrays,
        {"edges": _edges(ds, bins, range), "min_count": int(min_count), "what": "lacey"},
    )
    out.attrs.update(long_name="Lacey mixing index", units="1", component=component, by=by)
    return fr.frame_coords(ds, out.rename("lacey_index"))


def _correlation_frame(x, y, z, a, w, *, edges, min_count, r_edges):
    """Correlation coefficient R(r) of cell concentrations, and its integral, for one frame."""
    total, comp, count = _cell_sums(x, y, z, a, w, edges)
    use = (count >= min_count) & (total > 0)
    nr = len(r_edges) - 1
    out = np.full(nr + 1, np.nan)
    if use.sum() < 2:
        return out
    conc = np.where(use, comp / np.where(use, total, 1.0), 0.0)
    p = conc[use].mean()
    var = conc[use].var()
    if var == 0:
        return out
    f = np.where(use, conc - p, 0.0)
    m = use.astype(float)
    # all lags at once by zero-padded FFT autocorrelation: sum_x f(x) f(x + lag)
    shape = [2 * s for s in f.shape]
    axes = (0, 1, 2)
    F = np.fft.rfftn(f, shape, axes=axes)
    M = np.fft.rfftn(m, shape, axes=axes)
    num = np.fft.irfftn(F * np.conj(F), shape, axes=axes)
    den = np.fft.irfftn(M * np.conj(M), shape, axes=axes)
    lags = [np.fft.fftfreq(s, 1.0 / s) for s in shape]  # integer lags, negative half wrapped
    size = [e[1] - e[0] for e in edges]
    grid = np.meshgrid(*[lag * h for lag, h in zip(lags, size, strict=True)], indexing="ij")
    dist = np.sqrt(sum(g**2 for g in grid))
    valid = den > 0.5  # at least one pair of used cells at that lag
    which = np.digitize(dist[valid], r_edges) - 1
    inside = (which >= 0) & (which < nr)
    num_r = np.bincount(which[inside], weights=num[valid][inside], minlength=nr)
    den_r = np.bincount(which[inside], weights=den[valid][inside], minlength=nr)
    with np.errstate(invalid="ignore", divide="ignore"):
        corr = num_r / den_r / var
    out[:nr] = corr
    # integrate R from 0 (R = 1) to its first zero, linearly between bin centres
    centres = 0.5 * (r_edges[1:] + r_edges[:-1])
    rs = np.concatenate([[0.0], centres])
    cs = np.concatenate([[1.0], np.where(np.isfinite(corr), corr, 0.0)])
    neg = np.flatnonzero(cs <= 0)
    if len(neg):
        k = neg[0]
        r0 = rs[k - 1] + (rs[k] - rs[k - 1]) * cs[k - 1] / (cs[k - 1] - cs[k])
        rs = np.concatenate([rs[:k], [r0]])
        cs = np.concatenate([cs[:k], [0.0]])
    out[nr] = np.trapezoid(cs, rs)
    return out


def scale_of_segregation(
    ds: xr.Dataset,
    *,
    component: int = 1,
    var: str = "type",
    bins: int | Sequence[int] = 10,
    range: Sequence[tuple[float, float]] | None = None,
    by: Literal["number", "volume", "mass"] = "number",
    min_count: int = 1,
    r_bins: int | None = None,
) -> xr.Dataset:
    """Danckwerts' scale of segregation and the concentration correlogram, per frame.

    ``R(r)`` is the correlation coefficient of the concentrations of two cells
    whose centres are ``r`` apart (over all pairs of used cells, by FFT);
    ``scale = integral of R(r) dr`` from 0 (where R = 1) to the first zero
    of R. Large for big unmixed clumps; about half a cell or less for a random
    mixture, whose concentrations are uncorrelated beyond one cell. Lags are
    not wrapped across periodic faces (the grid is treated as bounded).

    Parameters
    ----------
    ds : xarray.Dataset
        Particles Dataset.
    component, var, bins, range, by, min_count
        As in :func:`segregation_intensity` (finer default grid).
    r_bins : int, optional
        Distance bins for ``R(r)``, of the width of the smallest cell side;
        default: up to half the largest grid extent.

    Returns
    -------
    xarray.Dataset
        ``correlation(frame, r)`` and ``scale(frame)`` (a length).

    Examples
    --------
    >>> from granxr.testing import make_trajectory
    >>> ds = make_trajectory(n_particles=2000, n_frames=1, seed=0)
    >>> out = scale_of_segregation(ds, bins=5)
    >>> bool(out.scale[0] < 0.002)  # random types: at most about one cell of 2 mm
    True
    """
    arrays = _component_arrays(ds, component, var, by)
    edges = _edges(ds, bins, range)
    step = min(e[1] - e[0] for e in edges)
    extent = max(e[-1] - e[0] for e in edges)
    nr = int(r_bins) if r_bins is not None else max(2, int(np.ceil(0.5 * extent / step)))
    r_edges = (np.arange(nr + 1) + 0.5) * step  # first bin centred on one cell
    out = fr.per_frame(
        _correlation_frame,
        arrays,
        [["particle"]] * len(arrays),
        output_core_dims=["_r"],
        output_sizes={"_r": nr + 1},
        kwargs={"edges": edges, "min_count": int(min_count), "r_edges": r_edges},
    )
    units = ds["x"].attrs.get("units", "m")
    corr = (
        out.isel(_r=slice(0, nr))
        .rename(_r="r")
        .assign_coords(r=("r", 0.5 * (r_edges[1:] + r_edges[:-1]), {"units": units}))
    )
    corr.attrs.update(long_name="concentration correlation coefficient", units="1")
    scale = out.isel(_r=nr, drop=True)
    scale.attrs.update(long_name="scale of segregation", units=units)
    result = xr.Dataset({"correlation": corr, "scale": scale})
    result.attrs.update(component=component, by=by)
    return result.assign_coords({k: v for k, v in ds.coords.items() if v.dims == ("frame",)})
