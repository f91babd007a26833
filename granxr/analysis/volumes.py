"""Exact volumes of spheres cut by slabs, boxes, cylinders, spheres and analysis regions.

The volume of a sphere inside a region is what the packing fraction, the
volume-fraction profile and every other "solid in a region" quantity add up,
so it is computed exactly here: closed forms for slabs (spherical caps) and
spheres (lens), a breakpoint-split Gauss–Legendre integral of closed-form
slice areas for boxes and cylinders (relative error ~1e-13).

:func:`region_shape` reads a :mod:`granxr.regions` region once;
:func:`region_solid_volume` then gives the solid volume inside it for one
frame, periodic images included.

Examples
--------
>>> import numpy as np
>>> from granxr.analysis.volumes import sphere_box_volume
>>> half = sphere_box_volume(np.zeros((1, 3)), [1.0], [0, -2, -2], [2, 2, 2])  # a hemisphere
>>> bool(np.isclose(half[0], 2 * np.pi / 3))
True
"""

from __future__ import annotations

from typing import Any

import numpy as np

from granxr.analysis._frames import axis_index, periodic_images
from granxr.analysis.geometry import SimulationBox

__all__ = [
    "sphere_volume",
    "sphere_slab_volume",
    "sphere_box_volume",
    "sphere_cylinder_volume",
    "sphere_sphere_volume",
    "sphere_slab_split",
    "region_shape",
    "region_solid_volume",
]

# -- spheres cut by boxes, slabs, cylinders and spheres ---------------------------------------
#
# A sphere cut by an axis-aligned box or cylinder is integrated slice by slice
# along one axis: each slice is a disc cut by a rectangle or by a disc, whose
# area has a closed form. The integrand is smooth between the heights where
# the disc starts or stops touching an edge or a corner; those heights split
# the interval. On every piece the substitution t = R sin(phi) keeps the slice
# radius analytic and a cosine map removes the square-root behaviour at the
# piece's ends, so Gauss–Legendre converges exponentially (relative error
# ~1e-13 with 16 nodes). Spheres wholly inside or outside are not integrated.

_NODES = 16
_theta, _gauss_w = np.polynomial.legendre.leggauss(_NODES)
# Gauss nodes on theta in [0, pi], mapped to u = (1 - cos theta) / 2 in [0, 1]
_THETA = (_theta + 1.0) * np.pi / 2.0
_U = (1.0 - np.cos(_THETA)) / 2.0
_DU = np.sin(_THETA) / 2.0 * _gauss_w * np.pi / 2.0
_FIXED_SPLITS = np.sin(np.linspace(-np.pi / 2, np.pi / 2, 9)[1:-1])


def sphere_volume(radius: np.ndarray) -> np.ndarray:
    """Volume ``4/3 pi R^3`` of spheres of the given radii.

    Examples
    --------
    >>> round(float(sphere_volume(1.0)), 6)
    4.18879
    """
    return 4.0 / 3.0 * np.pi * np.asarray(radius, dtype=float) ** 3


def _antideriv(x: np.ndarray, rho: np.ndarray) -> np.ndarray:
    """Integral of sqrt(rho^2 - t^2) dt from 0 to x, for |x| <= rho."""
    with np.errstate(invalid="ignore", divide="ignore"):
        s = np.sqrt(np.maximum(rho**2 - x**2, 0.0))
        ratio = np.where(rho > 0, np.clip(x / np.where(rho > 0, rho, 1.0), -1.0, 1.0), 0.0)
    return 0.5 * (x * s + rho**2 * np.arcsin(ratio))


def _disc_quadrant(X: np.ndarray, Y: np.ndarray, rho: np.ndarray) -> np.ndarray:
    """Area of the disc (centre 0, radius rho) with x <= X and y <= Y (the definition
    :func:`_disc_rectangle_area` evaluates, its shared terms once; tests compare the bits)."""
    Xc = np.clip(X, -rho, rho)
    Yc = np.clip(Y, -rho, rho)
    w = np.sqrt(np.maximum(rho**2 - Yc**2, 0.0))  # |x| where the line y = Y meets the circle

    def F(x):
        return _antideriv(x, rho)

    upper = Yc >= 0
    # |x| >= w: the whole chord (2 s) counts when Y >= 0, nothing when Y < 0
    left_hi = np.minimum(Xc, -w)
    left = np.where(upper, 2.0 * (F(left_hi) - F(-rho)), 0.0)
    mid_hi = np.clip(Xc, -w, w)
    mid = Yc * (mid_hi + w) + F(mid_hi) - F(-w)  # chord from -s to Y
    right_hi = np.maximum(Xc, w)
    right = np.where(upper, 2.0 * (F(right_hi) - F(w)), 0.0)
    return left + mid + right


def _disc_rectangle_area(x0, x1, y0, y1, rho):
    """Area of the disc (centre 0, radius rho) inside [x0, x1] x [y0, y1].

    The four :func:`_disc_quadrant` terms, with what they share (``F(-rho)``; per ``Y``: its
    clip, ``w``, ``F(w)``, ``F(-w)``; per ``X``: its clip) evaluated once: the same
    operations on the same values, so the same bits.
    """

    rho2 = rho**2
    with np.errstate(invalid="ignore", divide="ignore"):
        positive = rho > 0
        safe = np.where(positive, rho, 1.0)

    def F(x):  # _antideriv(x, rho), its rho terms evaluated once (np.clip is max then min)
        with np.errstate(invalid="ignore", divide="ignore"):
            s = np.sqrt(np.maximum(rho2 - x**2, 0.0))
            ratio = np.where(positive, np.minimum(np.maximum(x / safe, -1.0), 1.0), 0.0)
        return 0.5 * (x * s + rho2 * np.arcsin(ratio))

    f_neg_rho = F(-rho)
    xc = {0: np.clip(x0, -rho, rho), 1: np.clip(x1, -rho, rho)}
    per_y = {}
    for key, Y in ((0, y0), (1, y1)):
        Yc = np.clip(Y, -rho, rho)
        w = np.sqrt(np.maximum(rho2 - Yc**2, 0.0))
        per_y[key] = (Yc, w, Yc >= 0, F(w), F(-w))

    def q(kx, ky):
        Xc = xc[kx]
        Yc, w, upper, f_w, f_neg_w = per_y[ky]
        left_hi = np.minimum(Xc, -w)
        left = np.where(upper, 2.0 * (F(left_hi) - f_neg_rho), 0.0)
        mid_hi = np.clip(Xc, -w, w)
        mid = Yc * (mid_hi + w) + F(mid_hi) - f_neg_w
        right_hi = np.maximum(Xc, w)
        right = np.where(upper, 2.0 * (F(right_hi) - f_w), 0.0)
        return left + mid + right

    return q(1, 1) - q(0, 1) - q(1, 0) + q(0, 0)


def _disc_disc_area(d, rho, rc):
    """Area of the intersection of two discs of radii rho and rc whose centres are d apart."""
    d, rho, rc = np.broadcast_arrays(
        np.asarray(d, float), np.asarray(rho, float), np.asarray(rc, float)
    )
    small = np.minimum(rho, rc)
    out = np.where(d <= np.abs(rc - rho), np.pi * small**2, 0.0)
    lens = (d > np.abs(rc - rho)) & (d < rho + rc)
    if np.any(lens):
        dl, rl, cl = d[lens], rho[lens], rc[lens]
        a1 = np.arccos(np.clip((dl**2 + rl**2 - cl**2) / (2 * dl * rl), -1, 1))
        a2 = np.arccos(np.clip((dl**2 + cl**2 - rl**2) / (2 * dl * cl), -1, 1))
        k = (-dl + rl + cl) * (dl + rl - cl) * (dl - rl + cl) * (dl + rl + cl)
        out = out.copy()
        out[lens] = rl**2 * a1 + cl**2 * a2 - 0.5 * np.sqrt(np.maximum(k, 0.0))
    return out


def _integrate(area, radius, t_lo, t_hi, breaks):
    """Integrate ``area(t)`` (t relative to the sphere centre) over [t_lo, t_hi] per sphere.

    ``area`` takes t of shape (M, P, n) and returns the slice areas; ``breaks``
    (M, K) are heights where the integrand has a kink (NaN: none). The
    integral runs over phi with t = R sin(phi), which keeps the slice radius
    R cos(phi) analytic up to the poles.
    """
    breaks = np.where(np.isnan(breaks), t_hi[:, None], breaks)
    # fixed splits in phi keep complex singularities (tangencies just outside the sphere) far
    # from every piece relative to its length
    breaks = np.concatenate([breaks, radius[:, None] * _FIXED_SPLITS[None, :]], axis=1)
    pts = np.sort(
        np.concatenate(
            [t_lo[:, None], t_hi[:, None], np.clip(breaks, t_lo[:, None], t_hi[:, None])], axis=1
        ),
        axis=1,
    )
    phi = np.arcsin(np.clip(pts / radius[:, None], -1.0, 1.0))
    a, b = phi[:, :-1, None], phi[:, 1:, None]
    p = a + (b - a) * _U
    r = radius[:, None, None]
    return np.sum(area(r * np.sin(p)) * r * np.cos(p) * (b - a) * _DU, axis=(1, 2))


def _heights(radius, d):
    """Heights t = +-sqrt(R^2 - d^2) where a slice disc has radius |d| (NaN when |d| >= R)."""
    with np.errstate(invalid="ignore"):
        h = np.sqrt(radius[:, None] ** 2 - d**2)
    h = np.where(np.abs(d) < radius[:, None], h, np.nan)
    return np.concatenate([h, -h], axis=1)


def sphere_box_volume(
    centers: np.ndarray, radius: np.ndarray, lo: np.ndarray, hi: np.ndarray
) -> np.ndarray:
    """Volume of each sphere inside the axis-aligned box [lo, hi] (exact).

    Parameters
    ----------
    centers : array_like, shape (N, 3)
        Sphere centres.
    radius : array_like, shape (N,)
        Sphere radii.
    lo, hi : array_like, shape (3,)
        Box corners.

    Returns
    -------
    ndarray, shape (N,)

    Examples
    --------
    >>> v = sphere_box_volume([[0, 0, 0], [5, 5, 5]], [1.0, 1.0], [0, 0, 0], [3, 3, 3])
    >>> bool(np.isclose(v[0], sphere_volume(1.0) / 8)), float(v[1])  # an octant; outside
    (True, 0.0)
    """
    c = np.asarray(centers, float).reshape(-1, 3)
    r = np.asarray(radius, float).reshape(-1)
    lo = np.asarray(lo, float)
    hi = np.asarray(hi, float)
    out = np.zeros(len(r))
    inside = np.all((c - r[:, None] >= lo) & (c + r[:, None] <= hi), axis=1)
    out[inside] = sphere_volume(r[inside])
    touching = ~inside & np.all((c + r[:, None] > lo) & (c - r[:, None] < hi), axis=1)
    # spheres cut along one axis only (most of them) are slab pieces: closed form
    cut_axes = (c - r[:, None] < lo) | (c + r[:, None] > hi)
    one_axis = touching & (cut_axes.sum(axis=1) == 1)
    if np.any(one_axis):
        k = np.argmax(cut_axes[one_axis], axis=1)
        out[one_axis] = sphere_slab_volume(c[one_axis, k], r[one_axis], lo[k], hi[k])
    touching &= ~one_axis
    if np.any(touching):
        ct, rt = c[touching], r[touching]
        x0, x1 = lo[0] - ct[:, 0], hi[0] - ct[:, 0]
        y0, y1 = lo[1] - ct[:, 1], hi[1] - ct[:, 1]
        t_lo = np.clip(lo[2] - ct[:, 2], -rt, rt)
        t_hi = np.clip(hi[2] - ct[:, 2], -rt, rt)
        edges = np.stack([x0, x1, y0, y1], axis=1)
        corners = np.sqrt(
            np.stack([x0**2 + y0**2, x0**2 + y1**2, x1**2 + y0**2, x1**2 + y1**2], axis=1)
        )
        breaks = np.concatenate([_heights(rt, edges), _heights(rt, corners)], axis=1)
        sl = (slice(None), None, None)

        def area(t):
            rho = np.sqrt(np.maximum(rt[sl] ** 2 - t**2, 0.0))
            return _disc_rectangle_area(x0[sl], x1[sl], y0[sl], y1[sl], rho)

        out[touching] = _integrate(area, rt, t_lo, t_hi, breaks)
    return out


def sphere_slab_volume(coord: Any, radius: Any, lo: Any, hi: Any) -> np.ndarray:
    """Volume of each sphere between the planes ``lo <= coord <= hi`` (closed form).

    Parameters
    ----------
    coord : array_like
        Centre coordinate along the slab normal.
    radius : array_like
        Sphere radii (broadcast against ``coord``).
    lo, hi : float or array_like
        Slab bounds (``-inf``/``inf`` for a half-space).

    Returns
    -------
    ndarray

    Examples
    --------
    >>> cap = sphere_slab_volume([0.0], [1.0], 0.5, np.inf)  # cap of height 1/2
    >>> bool(np.isclose(cap[0], np.pi * 0.5**2 * (3 - 0.5) / 3))
    True
    """
    c = np.asarray(coord, float)
    r = np.asarray(radius, float)
    a = np.clip(lo - c, -r, r)
    b = np.clip(hi - c, -r, r)
    return np.pi * (r**2 * (b - a) - (b**3 - a**3) / 3.0)


def sphere_cylinder_volume(
    axial: Any, radial_distance: Any, radius: Any, cyl_radius: float, lo: float, hi: float
) -> np.ndarray:
    """Volume of each sphere inside a cylinder (exact).

    Parameters
    ----------
    axial : array_like, shape (N,)
        Centre coordinate along the cylinder axis.
    radial_distance : array_like, shape (N,)
        Distance of the centre from the axis.
    radius : array_like, shape (N,)
        Sphere radii.
    cyl_radius : float
        Cylinder radius.
    lo, hi : float
        Cylinder ends along its axis.

    Returns
    -------
    ndarray, shape (N,)

    Examples
    --------
    >>> v = sphere_cylinder_volume([0.0], [0.0], [1.0], 5.0, 0.0, 5.0)  # a hemisphere
    >>> bool(np.isclose(v[0], sphere_volume(1.0) / 2))
    True
    """
    z = np.asarray(axial, float).reshape(-1)
    d = np.asarray(radial_distance, float).reshape(-1)
    r = np.asarray(radius, float).reshape(-1)
    out = np.zeros(len(r))
    inside = (d + r <= cyl_radius) & (z - r >= lo) & (z + r <= hi)
    out[inside] = sphere_volume(r[inside])
    touching = ~inside & (d - r < cyl_radius) & (z + r > lo) & (z - r < hi)
    if np.any(touching):
        zt, dt, rt = z[touching], d[touching], r[touching]
        t_lo = np.clip(lo - zt, -rt, rt)
        t_hi = np.clip(hi - zt, -rt, rt)
        kinks = np.stack([np.abs(cyl_radius - dt), cyl_radius + dt], axis=1)
        breaks = _heights(rt, kinks)
        sl = (slice(None), None, None)

        def area(t):
            rho = np.sqrt(np.maximum(rt[sl] ** 2 - t**2, 0.0))
            return _disc_disc_area(dt[sl], rho, cyl_radius)

        out[touching] = _integrate(area, rt, t_lo, t_hi, breaks)
    return out


def sphere_sphere_volume(centers: Any, radius: Any, center: Any, big_radius: float) -> np.ndarray:
    """Volume of each sphere inside the sphere (``center``, ``big_radius``) (closed form).

    Parameters
    ----------
    centers : array_like, shape (N, 3)
        Sphere centres.
    radius : array_like, shape (N,)
        Sphere radii.
    center : array_like, shape (3,)
        Centre of the enclosing sphere.
    big_radius : float
        Its radius.

    Returns
    -------
    ndarray, shape (N,)

    Examples
    --------
    >>> lens = sphere_sphere_volume([[0, 0, 0]], [1.0], [1.0, 0, 0], 1.0)[0]
    >>> bool(np.isclose(lens, 5 * np.pi / 12))  # two unit spheres one radius apart
    True
    """
    c = np.asarray(centers, float).reshape(-1, 3)
    r = np.asarray(radius, float).reshape(-1)
    R = float(big_radius)
    d = np.linalg.norm(c - np.asarray(center, float), axis=1)
    small = np.minimum(r, R)
    out = np.where(d <= np.abs(R - r), sphere_volume(small), 0.0)
    lens = (d > np.abs(R - r)) & (d < R + r)
    dl, rl = d[lens], r[lens]
    out[lens] = (
        np.pi
        * (R + rl - dl) ** 2
        * (dl**2 + 2 * dl * rl - 3 * rl**2 + 2 * dl * R + 6 * rl * R - 3 * R**2)
        / (12 * dl)
    )
    return out


def _aligned_axis(vector: Any, what: str) -> tuple[int, float]:
    """Index and sign of a coordinate axis given as a name or a unit vector."""
    if isinstance(vector, str | int | np.integer):
        return axis_index(vector), 1.0
    v = np.asarray(vector, dtype=float)
    k = int(np.argmax(np.abs(v)))
    if not np.allclose(np.delete(v, k), 0.0):
        raise ValueError(f"packing_fraction needs a {what} aligned with x, y or z, got axis {v}")
    return k, float(np.sign(v[k]))


def region_shape(region: Any) -> tuple[str, dict[str, Any]]:
    """Describe a :mod:`granxr.regions` region by its kind and parameters.

    Parameters
    ----------
    region : granxr.regions.Box, Slab, Cylinder or Sphere, or None
        ``None`` is the simulation box. Slabs and cylinders must be aligned
        with x, y or z; other regions raise ``TypeError``.

    Returns
    -------
    (kind, params) : (str, dict)
        For :func:`region_solid_volume`.

    Examples
    --------
    >>> from granxr.regions import Slab
    >>> region_shape(Slab("z", 0.0, 1.0))
    ('slab', {'axis': 2, 'lo': 0.0, 'hi': 1.0})
    """
    if region is None:
        return "simulation_box", {}
    kind = type(region).__name__.lower()
    if kind == "box":
        return "box", {"lo": np.asarray(region.lo, float), "hi": np.asarray(region.hi, float)}
    if kind == "slab":
        k, sign = _aligned_axis(region.axis, "Slab")
        lo, hi = sorted((sign * float(region.lo), sign * float(region.hi)))
        return "slab", {"axis": k, "lo": lo, "hi": hi}
    if kind == "cylinder":
        k, _ = _aligned_axis(region.axis, "Cylinder")
        center = np.asarray(region.center, float)
        half = float(getattr(region, "height", np.inf)) / 2.0
        return "cylinder", {
            "axis": k,
            "center": center,
            "radius": float(region.radius),
            "lo": center[k] - half,
            "hi": center[k] + half,
        }
    if kind == "sphere":
        return "sphere", {
            "center": np.asarray(region.center, float),
            "radius": float(region.radius),
        }
    raise TypeError(
        f"packing_fraction supports None (the simulation box), Box, Slab, Cylinder and Sphere "
        f"regions, got {type(region).__name__}"
    )


def _region_bounds(kind: str, par: dict[str, Any]) -> tuple[np.ndarray, np.ndarray]:
    if kind == "box":
        return par["lo"], par["hi"]
    if kind == "sphere":
        return par["center"] - par["radius"], par["center"] + par["radius"]
    k = par["axis"]  # cylinder
    others = [d for d in range(3) if d != k]
    center = par["center"][others] if par["center"].size == 3 else par["center"]
    lo, hi = np.empty(3), np.empty(3)
    lo[others], hi[others] = center - par["radius"], center + par["radius"]
    lo[k], hi[k] = par["lo"], par["hi"]
    return lo, hi


def region_solid_volume(
    pos: np.ndarray,
    rad: np.ndarray,
    kind: str,
    par: dict[str, Any],
    box: SimulationBox | None,
) -> tuple[float, float]:
    """Solid volume inside the region and the region's volume, for one frame.

    Spheres straddling the boundary count with their exact inside part;
    periodic images are included along the periodic dimensions of ``box``.

    Parameters
    ----------
    pos : ndarray, shape (N, 3)
        Sphere centres (all finite).
    rad : ndarray, shape (N,)
        Sphere radii.
    kind, par : str, dict
        The region, from :func:`region_shape`.
    box : SimulationBox or None
        The frame's box (needed for the simulation box, slabs and infinite
        cylinders).

    Returns
    -------
    (solid, volume) : (float, float)

    Examples
    --------
    >>> from granxr.regions import Sphere
    >>> kind, par = region_shape(Sphere([0, 0, 0], 2.0))
    >>> solid, volume = region_solid_volume(np.zeros((1, 3)), np.ones(1), kind, par, None)
    >>> round(solid / volume, 6)  # (1/2)^3
    0.125
    """
    if kind == "simulation_box":
        if box is None:
            raise ValueError("packing_fraction(region=None) needs box_lo/box_hi")
        if all(box.periodic):
            return float(sphere_volume(rad).sum()), box.volume
        if box.is_triclinic:
            raise ValueError(
                "packing_fraction(region=None) of a non-periodic triclinic box "
                "is not supported; give a Box region"
            )
        kind, par = "box", {"lo": box.origin, "hi": box.origin + box.lengths}
        return _box_over_whole_periods(pos, rad, box, par["lo"], par["hi"], ())
    if kind == "slab":
        if box is None:
            raise ValueError("a Slab region needs box_lo/box_hi for its extent")
        lo = box.origin.copy()
        hi = box.origin + box.lengths
        lo[par["axis"]], hi[par["axis"]] = par["lo"], par["hi"]
        if not box.is_triclinic:
            return _box_over_whole_periods(pos, rad, box, lo, hi, (par["axis"],))
        kind, par = "box", {"lo": lo, "hi": hi}
    if kind == "cylinder" and not np.isfinite(par["hi"] - par["lo"]):
        if box is None:
            raise ValueError("an infinite Cylinder region needs box_lo/box_hi for its length")
        k = par["axis"]
        par = {
            **par,
            "lo": max(par["lo"], box.origin[k]),
            "hi": min(par["hi"], box.origin[k] + box.lengths[k]),
        }
    pos, rad = periodic_images(pos, rad, box, *_region_bounds(kind, par))
    if kind == "box":
        lo, hi = par["lo"], par["hi"]
        return float(sphere_box_volume(pos, rad, lo, hi).sum()), float(np.prod(hi - lo))
    if kind == "cylinder":
        k = par["axis"]
        others = [d for d in range(3) if d != k]
        center = par["center"]
        center = center[others] if center.size == 3 else center
        radial = np.hypot(pos[:, others[0]] - center[0], pos[:, others[1]] - center[1])
        vol = sphere_cylinder_volume(pos[:, k], radial, rad, par["radius"], par["lo"], par["hi"])
        return float(vol.sum()), np.pi * par["radius"] ** 2 * (par["hi"] - par["lo"])
    if kind == "sphere":
        vol = sphere_sphere_volume(pos, rad, par["center"], par["radius"])
        return float(vol.sum()), float(sphere_volume(par["radius"]))
    raise AssertionError(kind)


def _box_over_whole_periods(pos, rad, box, lo, hi, cut) -> tuple[float, float]:
    """Solid in the box region [lo, hi] of an orthogonal ``box`` whose extent is the box's own
    along every dim but those in ``cut``, and the region's volume.

    Along a periodic dim not in ``cut`` the region spans one whole period, so a sphere's
    images there fill exactly what the region's faces cut off (the region's translates by
    the period tile the line): the sphere counts uncut along it and has no images made
    there. A frame periodic in x and y (``pp pp fm``) is then a slab along z, in closed form,
    with no integral over spheres cut at the x and y faces (the same volume; the integral
    agrees to ~1e-14 relative).
    """
    volume = float(np.prod(hi - lo))
    whole = [d for d in range(3) if box.periodic[d] and d not in cut]
    if not len(rad) or not whole:
        pos, rad = periodic_images(pos, rad, box, lo, hi)
        return float(sphere_box_volume(pos, rad, lo, hi).sum()), volume
    rest = SimulationBox(
        box.origin, box.vectors, tuple(p and d not in whole for d, p in enumerate(box.periodic))
    )
    pos, rad = periodic_images(pos, rad, rest, lo, hi)
    lo, hi = np.array(lo, dtype=float), np.array(hi, dtype=float)
    for d in whole:  # faces no sphere reaches: nothing is cut along d
        bottom, top = float(np.min(pos[:, d] - rad)), float(np.max(pos[:, d] + rad))
        lo[d], hi[d] = bottom - (abs(bottom) + 1.0), top + (abs(top) + 1.0)
    return float(sphere_box_volume(pos, rad, lo, hi).sum()), volume


def sphere_slab_split(c: np.ndarray, r: np.ndarray, edges: np.ndarray) -> np.ndarray:
    """Exact volume of the spheres in every slab between consecutive edges.

    Only the edges that cut a sphere are evaluated: a sphere adds the volume
    below each such edge to the slab under it and removes it from the slab
    above, and its whole volume to the slab holding its top.

    Parameters
    ----------
    c : ndarray, shape (N,)
        Centre coordinates along the slab normal.
    r : ndarray, shape (N,)
        Radii.
    edges : ndarray, shape (B + 1,)
        Increasing slab edges.

    Returns
    -------
    ndarray, shape (B,)

    Examples
    --------
    >>> v = sphere_slab_split(np.array([0.0]), np.array([1.0]), np.array([-1.0, 0.0, 1.0]))
    >>> bool(np.allclose(v, sphere_volume(1.0) / 2))  # one half in each slab
    True
    """
    nb = len(edges) - 1
    first = np.searchsorted(edges, c - r, side="right")  # first edge above the bottom
    last = np.searchsorted(edges, c + r, side="left")  # first edge at or above the top
    full = 4.0 / 3.0 * np.pi * r**3
    top = last - 1
    total = np.bincount(
        top[(top >= 0) & (top < nb)], weights=full[(top >= 0) & (top < nb)], minlength=nb
    )[:nb].astype(float, copy=False)  # float also without spheres (bincount: int64 then)
    count = np.maximum(last - first, 0)
    sphere = np.repeat(np.arange(len(r)), count)
    edge = np.repeat(first - np.concatenate([[0], np.cumsum(count)[:-1]]), count)
    edge = edge + np.arange(int(count.sum()))
    below = sphere_slab_volume(c[sphere], r[sphere], -np.inf, edges[edge])
    for shift, sign in ((-1, 1.0), (0, -1.0)):
        b = edge + shift
        ok = (b >= 0) & (b < nb)
        total += sign * np.bincount(b[ok], weights=below[ok], minlength=nb)[:nb]
    return total
