"""Shape of a packing: centre of mass, radius of gyration, angle of repose, per frame.

This module also re-exports the structure functions that live in their own
modules, so ``granxr.analysis.structure.<name>`` keeps working:
:func:`~granxr.analysis.rdf.rdf` (:mod:`granxr.analysis.rdf`),
:func:`~granxr.analysis.packing.packing_fraction` and
:func:`~granxr.analysis.packing.density_profile` (:mod:`granxr.analysis.packing`),
and the test lattice :func:`granxr.testing.cubic_lattice`.

Every function takes a particles Dataset (DESIGN §2.1) and returns an xarray
object indexed by ``frame`` (when the input has one). Work is done frame by
frame (:func:`xarray.apply_ufunc` on dask), so dask-backed Datasets stay lazy.
Absent particles (NaN positions) are left out frame by frame.

Examples
--------
>>> from granxr.testing import make_trajectory
>>> from granxr.analysis.structure import center_of_mass
>>> ds = make_trajectory(n_particles=20, n_frames=2, seed=0)
>>> center_of_mass(ds).dims
('frame', 'spatial')
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Literal

import numpy as np
import xarray as xr

from granxr.analysis import _frames as fr
from granxr.analysis.packing import density_profile, packing_fraction
from granxr.analysis.rdf import rdf
from granxr.testing import cubic_lattice

__all__ = [
    "rdf",
    "radius_of_gyration",
    "center_of_mass",
    "packing_fraction",
    "density_profile",
    "angle_of_repose",
    "cubic_lattice",
]


def _wrap_frame(center, box_par, *, flags):
    box = fr.make_box(box_par, flags)
    return center if box is None else box.wrap(np.asarray(center, float)[None, :])[0]


def center_of_mass(
    ds: xr.Dataset, *, weights: Literal["mass", "volume"] | None = "mass", unwrap: bool = True
) -> xr.DataArray:
    """Centre of mass (or of volume, or of number) per frame.

    Parameters
    ----------
    ds : xarray.Dataset
        Particles Dataset with ``x``, ``y``, ``z`` and ``mass`` (or ``radius``).
    weights : {'mass', 'volume', None}
        ``'mass'`` uses the ``mass`` variable, or, when the dump has none (most
        LIGGGHTS dumps), ``density * 4/3 pi radius^3`` from the ``density`` and
        ``radius`` variables; without either a
        :class:`~granxr.errors.MissingVariableError` names the other choices.
        ``'volume'`` weighs by the sphere volumes from ``radius`` (the centre
        of mass for a uniform density), ``None`` weighs every particle equally.
    unwrap : bool
        Add image flags (``ix``, ``iy``, ``iz``) along periodic dimensions first,
        so a cluster split by a periodic face stays whole; the centre is then
        wrapped back into the box along the periodic dimensions.

    Returns
    -------
    xarray.DataArray
        ``(frame, spatial)``, inside the box along periodic dimensions.

    Examples
    --------
    >>> from granxr.testing import cubic_lattice
    >>> ds = cubic_lattice("sc", cells=2, spacing=1.0)
    >>> center_of_mass(ds, weights="volume").isel(frame=0).values.tolist()  # sites 0.25, 1.25
    [0.75, 0.75, 0.75]
    """
    w = fr.particle_weights(ds, weights, "center_of_mass")
    pos = fr.unwrapped(ds, unwrap)
    wv = w.variable  # arithmetic on Variables: see fr.summed_coords
    total = fr.particle_sum(wv)
    parts = [fr.particle_sum(p.variable * wv) / total for p in pos]
    com = xr.Variable.concat(parts, dim="spatial")
    com = com.transpose(*[d for d in com.dims if d != "spatial"], "spatial")
    coords = fr.summed_coords(ds, [w, *pos])
    coords["spatial"] = ("spatial", list(fr.AXES))
    com = xr.DataArray(com, coords=coords)
    flags = fr.periodic(ds)
    if unwrap and any(flags) and "box_lo" in ds and "box_hi" in ds:
        com = fr.per_frame(
            _wrap_frame,
            [com, fr.box_params(ds)],
            [["spatial"], ["box_param"]],
            output_core_dims=["spatial"],
            output_sizes={"spatial": 3},
            kwargs={"flags": flags},
        ).assign_coords(spatial=list(fr.AXES))
    com.attrs.update(
        long_name=f"centre of {weights or 'number'}", units=ds["x"].attrs.get("units", "m")
    )
    return fr.frame_coords(ds, com.rename("center_of_mass"))


def radius_of_gyration(
    ds: xr.Dataset, *, weights: Literal["mass", "volume"] | None = "mass", unwrap: bool = True
) -> xr.DataArray:
    """Radius of gyration ``sqrt(sum w |r - r_c|^2 / sum w)`` per frame.

    Point particles are assumed (each particle's own moment is not added).

    Parameters
    ----------
    ds : xarray.Dataset
        Particles Dataset.
    weights : {'mass', 'volume', None}
        As in :func:`center_of_mass`: ``'mass'`` is the ``mass`` variable, else
        ``density`` and ``radius``, else a
        :class:`~granxr.errors.MissingVariableError` naming the other choices.
    unwrap : bool
        Add image flags along periodic dimensions first.

    Returns
    -------
    xarray.DataArray
        ``(frame)``.

    Examples
    --------
    >>> from granxr.testing import cubic_lattice
    >>> ds = cubic_lattice("sc", cells=2, spacing=2.0)
    >>> round(float(radius_of_gyration(ds, weights=None)[0]), 6)  # corners of a cube of side 2
    1.732051
    """
    w = fr.particle_weights(ds, weights, "radius_of_gyration")
    pos = fr.unwrapped(ds, unwrap)
    wv = w.variable  # arithmetic on Variables: see fr.summed_coords
    total = fr.particle_sum(wv)
    sq = None
    for p in pos:
        c = fr.particle_sum(p.variable * wv) / total
        term = fr.particle_sum((p.variable - c) ** 2 * wv)
        sq = term if sq is None else sq + term
    rg = xr.DataArray(np.sqrt(sq / total), coords=fr.summed_coords(ds, [w, *pos]))
    rg.attrs.update(long_name="radius of gyration", units=ds["x"].attrs.get("units", "m"))
    return fr.frame_coords(ds, rg.rename("radius_of_gyration"))


# -- angle of repose ------------------------------------------------------------------------


def _repose_frame(x, y, z, r, *, up, kind, along, center, bins, fit):
    pos = np.stack([x, y, z], axis=1)
    ok = np.all(np.isfinite(pos), axis=1) & np.isfinite(r)
    pos, r = pos[ok], r[ok]
    if len(r) < 3:
        return np.nan
    height = pos[:, up] + r
    horizontal = [d for d in range(3) if d != up]
    if kind == "conical":
        c = np.asarray(center, float) if center is not None else pos[:, horizontal].mean(axis=0)
        dist = np.hypot(pos[:, horizontal[0]] - c[0], pos[:, horizontal[1]] - c[1])
    else:
        c = float(center) if center is not None else float(pos[:, along].mean())
        dist = np.abs(pos[:, along] - c)
    extent = dist.max()
    edges = np.linspace(0.0, extent, bins + 1)
    which = np.clip(np.searchsorted(edges, dist, side="right") - 1, 0, bins - 1)
    top = np.full(bins, -np.inf)
    np.maximum.at(top, which, height)
    mids = 0.5 * (edges[1:] + edges[:-1])
    use = (mids >= fit[0] * extent) & (mids <= fit[1] * extent) & np.isfinite(top)
    if use.sum() < 2:
        return np.nan
    slope = np.polyfit(mids[use], top[use], 1)[0]
    return float(np.degrees(np.arctan(-slope)))


def angle_of_repose(
    ds: xr.Dataset,
    *,
    axis: str = "z",
    kind: Literal["conical", "planar"] = "conical",
    along: str = "x",
    center: Sequence[float] | float | None = None,
    bins: int = 20,
    fit: tuple[float, float] = (0.2, 0.8),
) -> xr.DataArray:
    """Angle of repose of a heap from its free surface, per frame (degrees).

    The heap is cut into bins of horizontal distance from its axis (radial
    for a ``conical`` heap, along ``along`` for a ``planar`` (quasi-2-D)
    heap); the surface height of a bin is the highest ``z + radius`` in it. A
    straight line fitted to the surface over the fraction ``fit`` of the heap's
    extent (leaving out the rounded top and the toe) gives the angle
    ``arctan(-slope)``.

    Parameters
    ----------
    ds : xarray.Dataset
        Particles Dataset with ``x``, ``y``, ``z``, ``radius``.
    axis : {'x', 'y', 'z'}
        Vertical axis (against gravity).
    kind : {'conical', 'planar'}
        Heap shape.
    along : {'x', 'y', 'z'}
        For a planar heap, the horizontal axis along which it slopes.
    center : sequence of 2 float, or float, optional
        Heap axis (horizontal coordinates; one value for planar heaps).
        Default: the mean horizontal position of the particles.
    bins : int
        Number of distance bins.
    fit : (float, float)
        Fraction of the extent over which the surface is fitted.

    Returns
    -------
    xarray.DataArray
        ``(frame)`` in degrees.

    Examples
    --------
    >>> import numpy as np, xarray as xr
    >>> rng = np.random.default_rng(0)
    >>> p = rng.uniform(-1, 1, (20000, 3)) * [1, 1, 0.58]
    >>> cone = p[p[:, 2] >= 0]
    >>> cone = cone[cone[:, 2] <= (1 - np.hypot(cone[:, 0], cone[:, 1])) * np.tan(np.radians(30))]
    >>> ds = xr.Dataset({k: (("frame", "particle"), cone[None, :, i])
    ...                  for i, k in enumerate("xyz")})
    >>> ds["radius"] = xr.zeros_like(ds.x)
    >>> round(float(angle_of_repose(ds)[0]))
    30
    """
    up = fr.axis_index(axis)
    if kind not in ("conical", "planar"):
        raise ValueError(f"kind must be 'conical' or 'planar', got {kind!r}")
    ang = fr.per_frame(
        _repose_frame,
        [*fr.coordinates(ds), ds["radius"] if "radius" in ds else xr.zeros_like(ds["x"])],
        [["particle"]] * 4,
        kwargs={
            "up": up,
            "kind": kind,
            "along": fr.axis_index(along),
            "center": center,
            "bins": int(bins),
            "fit": tuple(fit),
        },
    )
    ang.attrs.update(long_name="angle of repose", units="degree")
    return fr.frame_coords(ds, ang.rename("angle_of_repose"))
