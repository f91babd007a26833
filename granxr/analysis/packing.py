"""Solid in regions and slabs: packing fraction and density profiles, per frame.

Spheres are cut exactly by region boundaries and bin edges
(:mod:`granxr.analysis.volumes`); periodic images count along periodic
dimensions. Work is done frame by frame, lazily on dask-backed Datasets.

Examples
--------
>>> from granxr.testing import make_trajectory
>>> from granxr.analysis.packing import packing_fraction
>>> ds = make_trajectory(n_particles=20, n_frames=2, seed=0)
>>> packing_fraction(ds).dims
('frame',)
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, Literal

import numpy as np
import xarray as xr

from granxr.analysis import _frames as fr
from granxr.analysis import volumes as vol

__all__ = ["packing_fraction", "density_profile"]


def _packing_frame(x, y, z, r, box_par, *, kind, par, periodic):
    pos = np.stack([x, y, z], axis=1)
    ok = np.all(np.isfinite(pos), axis=1) & np.isfinite(r)
    box = fr.make_box(box_par, periodic)
    solid, volume = vol.region_solid_volume(pos[ok], r[ok], kind, par, box)
    return solid / volume


def packing_fraction(ds: xr.Dataset, region: Any = None) -> xr.DataArray:
    """Solid volume fraction of a region per frame, spheres cut exactly by its boundary.

    A sphere that straddles the region's boundary counts with the exact
    volume of its inside part (closed form for slabs and spheres, a
    breakpoint-split Gauss–Legendre integral of closed-form slice areas for
    boxes and cylinders, accurate to ~1e-14 relative). Periodic images are
    included along periodic dimensions; along a periodic dimension the region
    spans whole (the simulation box; a slab's two other dimensions) a sphere
    counts uncut, which is what it and its images add up to, so a box periodic
    in two dimensions is a slab in closed form. Overlaps between particles are
    not subtracted (each sphere counts its own volume).

    Parameters
    ----------
    ds : xarray.Dataset
        Particles Dataset with ``x``, ``y``, ``z``, ``radius``.
    region : granxr.regions.Box, Slab, Cylinder or Sphere, optional
        The region; ``None`` is the simulation box of each frame. A ``Slab``
        spans the simulation box in its two other dimensions, an infinite
        ``Cylinder`` its length along the axis. Slabs and cylinders must be
        aligned with x, y or z; half-spaces (``Plane``) and combinations are
        refused.

    Returns
    -------
    xarray.DataArray
        ``(frame)``, dimensionless.

    Examples
    --------
    >>> from granxr.testing import cubic_lattice
    >>> ds = cubic_lattice("sc", cells=3)
    >>> round(float(packing_fraction(ds)[0]), 6)  # pi / 6
    0.523599
    """
    fr.require_variables(ds, [*fr.AXES, "radius"], "packing_fraction")
    kind, par = vol.region_shape(region)
    phi = fr.per_frame(
        _packing_frame,
        [*fr.coordinates(ds), ds["radius"], fr.box_params(ds)],
        [["particle"]] * 4 + [["box_param"]],
        kwargs={"kind": kind, "par": par, "periodic": fr.periodic(ds)},
    )
    phi.attrs.update(long_name="packing fraction", units="1", region=repr(region))
    return fr.frame_coords(ds, phi.rename("packing_fraction"))


# -- density profile -----------------------------------------------------------------------


def _profile_frame(c, r, w, box_par, *, axis, edges, quantity, periodic):
    box = fr.make_box(box_par, periodic)
    ok = np.isfinite(c) & np.isfinite(w)
    c, r, w = c[ok], r[ok], w[ok]
    if box is None:
        area = np.nan
    else:
        area = box.volume / box.lengths[axis]
    widths = np.diff(edges)
    if quantity == "volume_fraction":
        if box is not None and box.periodic[axis]:  # spheres reaching across the periodic face
            length = box.lengths[axis]
            lo = box.origin[axis]
            low, high = c - r < lo, c + r > lo + length
            c = np.concatenate([c, c[low] + length, c[high] - length])
            r = np.concatenate([r, r[low], r[high]])
        total = vol.sphere_slab_split(c, r, edges)
    else:
        total = np.histogram(c, bins=edges, weights=w)[0]
    return total / (widths * area)


def density_profile(
    ds: xr.Dataset,
    axis: str = "z",
    *,
    bins: int | Sequence[float] = 50,
    range: tuple[float, float] | None = None,
    quantity: Literal["number", "mass", "volume_fraction"] = "number",
) -> xr.DataArray:
    """Profile of number density, mass density or solid volume fraction along an axis.

    Bins are slabs perpendicular to ``axis`` spanning the simulation box in
    the other two dimensions (their area is the box volume divided by its
    length along ``axis``). ``number`` and ``mass`` count particle centres;
    ``volume_fraction`` splits each sphere exactly between the slabs it cuts.

    Parameters
    ----------
    ds : xarray.Dataset
        Particles Dataset with the coordinate of ``axis`` (``radius`` for
        ``volume_fraction``, ``mass`` for ``mass``) and ``box_lo``/``box_hi``.
    axis : {'x', 'y', 'z'}
        Direction of the profile.
    bins : int or sequence of float
        Number of equal bins over ``range``, or the bin edges.
    range : (float, float), optional
        Default: the box extent along ``axis`` in the first frame.
    quantity : {'number', 'mass', 'volume_fraction'}
        Particles per unit volume (m-3), kg m-3, or dimensionless.

    Returns
    -------
    xarray.DataArray
        ``(frame, <axis>_bin)`` with bin centres as coordinate and edges in attrs.

    Examples
    --------
    >>> from granxr.testing import cubic_lattice
    >>> ds = cubic_lattice("sc", cells=4, spacing=1.0)
    >>> prof = density_profile(ds, "z", bins=4, quantity="volume_fraction")
    >>> prof.isel(frame=0).round(6).values.tolist()
    [0.523599, 0.523599, 0.523599, 0.523599]
    """
    k = fr.axis_index(axis)
    name = fr.AXES[k]
    if quantity not in ("number", "mass", "volume_fraction"):
        raise ValueError(
            f"quantity must be 'number', 'mass' or 'volume_fraction', got {quantity!r}"
        )
    extra = {"number": [], "mass": ["mass"], "volume_fraction": ["radius"]}[quantity]
    fr.require_variables(ds, [name, *extra], f"density_profile(quantity={quantity!r})")
    if np.ndim(bins) == 0:
        if range is None:
            first = fr.first_box_params(ds, "density_profile", hint="or give range=")
            range = (float(first[k]), float(first[3 + k]))
        edges = np.linspace(range[0], range[1], int(bins) + 1)
    else:
        edges = np.asarray(bins, dtype=float)
    pos = ds[name]
    var = pos.variable  # the fill-ins built on Variables and given pos's coordinates
    if quantity == "mass":
        w = ds["mass"]
    else:
        w = pos.copy(data=xr.ones_like(var).where(var.notnull()).data)
    rad = ds["radius"] if quantity == "volume_fraction" else pos.copy(data=xr.zeros_like(var).data)
    dim = f"{name}_bin"
    prof = fr.per_frame(
        _profile_frame,
        [pos, rad, w, fr.box_params(ds)],
        [["particle"]] * 3 + [["box_param"]],
        output_core_dims=[dim],
        output_sizes={dim: len(edges) - 1},
        kwargs={"axis": k, "edges": edges, "quantity": quantity, "periodic": fr.periodic(ds)},
    )
    units = {"number": "m-3", "mass": "kg m-3", "volume_fraction": "1"}[quantity]
    prof = prof.assign_coords(
        {dim: (dim, 0.5 * (edges[1:] + edges[:-1]), {"units": ds[name].attrs.get("units", "m")})}
    )
    prof.attrs.update(
        long_name=f"{quantity.replace('_', ' ')} profile along {name}", units=units, bin_edges=edges
    )
    return fr.frame_coords(ds, prof.rename(f"{quantity}_profile"))
