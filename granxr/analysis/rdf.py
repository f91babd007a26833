"""Radial distribution function g(r) of a packing, per frame.

Pair distances come from the O(N) cell-list search of
:func:`granxr.analysis.neighbors.find_pairs` (minimum image along periodic
dimensions, triclinic boxes included); wall dimensions get the exact edge
correction of Ohser & Stoyan, so an ideal gas gives g = 1 in any box.

Examples
--------
>>> from granxr.testing import make_trajectory
>>> from granxr.analysis.rdf import rdf
>>> ds = make_trajectory(n_particles=50, n_frames=2, seed=0)
>>> rdf(ds, r_max=1e-3, bins=4).dims
('frame', 'r')
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
import xarray as xr

from granxr.analysis import _frames as fr
from granxr.analysis import volumes as vol
from granxr.analysis.geometry import SimulationBox

__all__ = ["rdf"]


def _shell_integral(r: np.ndarray, wall_lengths: Sequence[float]) -> np.ndarray:
    """Integral of 4 pi s^2 gamma(s)/V ds from 0 to r for a box with walls of the given lengths.

    gamma(s)/V is the isotropic set covariance of the box divided by its
    volume, the average over directions u of the product of (1 - s |u_d| / L_d)
    over wall dimensions d (periodic dimensions contribute 1). With E|u_d| = 1/2,
    E|u_d u_e| = 2/(3 pi), E|u_x u_y u_z| = 1/(4 pi) this is a polynomial; it
    is exact for s up to the shortest wall length (Ohser & Stoyan, 1981).
    """
    inv = [1.0 / L for L in wall_lengths]
    c1 = 0.5 * sum(inv)
    c2 = (
        2.0
        / (3.0 * np.pi)
        * sum(inv[a] * inv[b] for a in range(len(inv)) for b in range(a + 1, len(inv)))
    )
    c3 = (1.0 / (4.0 * np.pi)) * float(np.prod(inv)) if len(inv) == 3 else 0.0
    return (
        4.0 * np.pi * r**3 / 3.0
        - c1 * np.pi * r**4
        + c2 * 4.0 * np.pi * r**5 / 5.0
        - c3 * 2.0 * np.pi * r**6 / 3.0
    )


def _window(box: SimulationBox | None, lo: np.ndarray, hi: np.ndarray) -> SimulationBox:
    """The observation window ``[lo, hi]`` clipped to the box, periodic where it spans the box."""
    if box is None:
        if not (np.all(np.isfinite(lo)) and np.all(np.isfinite(hi))):
            raise ValueError("rdf: without a box (box_lo/box_hi) the region must be finite")
        return SimulationBox.from_lohi(lo, hi, None, (False,) * 3)
    if box.is_triclinic:
        raise ValueError("rdf: region= needs an orthogonal box; this box is triclinic")
    b_lo, b_hi = box.origin, box.origin + np.diag(box.vectors)
    w_lo, w_hi = np.maximum(lo, b_lo), np.minimum(hi, b_hi)
    if np.any(w_hi <= w_lo):
        raise ValueError(f"rdf: the region [{lo.tolist()}, {hi.tolist()}] lies outside the box")
    spans = tuple(bool(box.periodic[d] and lo[d] <= b_lo[d] and hi[d] >= b_hi[d]) for d in range(3))
    return SimulationBox.from_lohi(w_lo, w_hi, None, spans)


def _rdf_frame(
    x, y, z, box_par, type_a, type_b, *, edges, periodic, same, window=None, volume=None
):
    """Pair histogram of one frame normalised by the ideal-gas expectation."""
    from granxr.analysis.neighbors import find_pairs

    pos = np.stack([x, y, z], axis=1)
    ok = np.all(np.isfinite(pos), axis=1)
    box = fr.make_box(box_par, periodic)
    if window is not None:  # the region is the box: particles inside, its walls, its volume
        box = _window(box, *window)
        w_lo, w_hi = box.origin, box.origin + np.diag(box.vectors)
        with np.errstate(invalid="ignore"):
            inside = np.all(
                [
                    (pos[:, d] >= w_lo[d]) & (pos[:, d] <= w_hi[d])
                    for d in range(3)
                    if not box.periodic[d]
                ],
                axis=0,
            )
        ok = ok & inside
    sel_a = ok & type_a
    sel_b = ok & type_b
    if same:
        pts = pos[sel_a]
        n_pairs = len(pts) * (len(pts) - 1) / 2.0
    else:
        keep = sel_a | sel_b
        pts = pos[keep]
        in_a, in_b = sel_a[keep], sel_b[keep]
        n_pairs = float(in_a.sum()) * float(in_b.sum()) - float((in_a & in_b).sum())
    if box is None:  # free space: the particles' bounding box with walls everywhere
        if len(pts) < 2:
            return np.full(len(edges) - 1, np.nan)
        lo, hi = pts.min(axis=0), pts.max(axis=0)
        box = SimulationBox.from_lohi(lo, np.where(hi > lo, hi, lo + 1.0), None, (False,) * 3)
    if n_pairs <= 0:
        return np.full(len(edges) - 1, np.nan)
    i, j, d = find_pairs(pts, box, edges[-1], sort=False)
    if not same:  # unordered pairs with one end in A and the other in B
        cross = (in_a[i] & in_b[j]).astype(float) + (in_b[i] & in_a[j]).astype(float)
        counts = np.histogram(d, bins=edges, weights=cross)[0]
    else:
        counts = np.histogram(d, bins=edges)[0].astype(float)
    walls = [box.lengths[k] for k in range(3) if not box.periodic[k]]
    if walls and box.is_triclinic:
        raise ValueError(
            "rdf: the wall edge correction needs an orthogonal box; this triclinic "
            "box has non-periodic dimensions"
        )
    if walls and edges[-1] > min(walls):
        raise ValueError(
            f"r_max {edges[-1]:g} exceeds the shortest wall length {min(walls):g}: "
            "the edge correction of the RDF holds only up to it"
        )
    expected = (
        n_pairs
        / (box.volume if volume is None else volume)
        * np.diff(_shell_integral(edges, walls))
    )
    return counts / expected


def rdf(
    ds: xr.Dataset,
    *,
    r_max: float | None = None,
    bins: int = 100,
    types: tuple[int, int] | None = None,
    region: Any = None,
    volume: float | None = None,
) -> xr.DataArray:
    """Radial distribution function g(r) per frame, normalised so an ideal gas gives 1.

    Pair distances come from an O(N) cell-list search
    (:func:`granxr.analysis.neighbors.find_pairs`) with the minimum-image
    convention along periodic dimensions, triclinic boxes included. In wall
    dimensions the ideal-gas expectation uses the exact isotropic set
    covariance of the box (the translation edge correction of Ohser & Stoyan),
    so uniformly random points in a closed box also give g = 1 up to
    ``r_max <= min(wall lengths)`` (orthogonal boxes only: a triclinic box
    with non-periodic dimensions is refused).

    The density is the number of particles over the volume they are spread
    in: the box by default, so a bed that fills part of its box gives g(r)
    tending to ``V_box / V_bed``, not 1. ``region=`` (a ``Box`` or ``Slab``
    around the bed) makes the region the observation window: only particles
    whose centres are inside it count (as reference particles and as
    neighbours), its volume normalises the density, and its faces get the
    same exact edge correction as the box's walls (a face on a periodic
    dimension that the region spans is periodic). ``volume=`` only replaces
    the volume of the density (the box's edge correction stays).

    Parameters
    ----------
    ds : xarray.Dataset
        Particles Dataset with ``x``, ``y``, ``z`` (and ``type`` for ``types``).
        Without ``box_lo``/``box_hi`` the particles' bounding box is used.
    r_max : float, optional
        Largest distance. Default: a quarter of the smallest box width (read from
        the first frame). At most half a periodic width; at most the shortest
        wall length in wall dimensions.
    bins : int
        Number of equal-width bins in ``[0, r_max]``.
    types : (int, int), optional
        Partial RDF between particles of type ``a`` and type ``b``.
    region : granxr.regions.Box or Slab, optional
        Observation window, clipped to the box: particles inside it, its
        volume and its faces' edge correction (``r_max`` at most its shortest
        non-periodic length). Other shapes are refused (give ``volume=``).
    volume : float, optional
        Volume the particles are spread in (e.g. the bed's), instead of the
        box's; not together with ``region``.

    Returns
    -------
    xarray.DataArray
        ``g(frame, r)``; ``r`` holds bin centres, ``r_edges`` (attr) the edges.

    Examples
    --------
    >>> from granxr.testing import cubic_lattice
    >>> ds = cubic_lattice("sc", cells=5, spacing=1.0)
    >>> g = rdf(ds, r_max=1.5, bins=5)  # first neighbours at 1.0, in the bin [0.9, 1.2)
    >>> g.isel(frame=0).round(2).values.tolist()
    [0.0, 0.0, 0.0, 1.45, 1.75]

    A gas filling the lower fifth of a periodic box: g is about 5 over the box,
    to 1 over the region it fills:

    >>> import numpy as np, xarray as xr
    >>> from granxr.regions import Box
    >>> p = np.random.default_rng(0).uniform(0, 1, (1, 4000, 3)) * [1, 1, 0.2]
    >>> gas = xr.Dataset({k: (("frame", "particle"), p[..., i]) for i, k in enumerate("xyz")},
    ...                  coords={"box_lo": (("frame", "spatial"), [[0.0, 0, 0]]),
    ...                          "box_hi": (("frame", "spatial"), [[1.0, 1, 1]])},
    ...                  attrs={"boundary": "pp pp pp"})
    >>> round(float(rdf(gas, r_max=0.02, bins=1)[0, 0]), 1)
    4.9
    >>> round(float(rdf(gas, r_max=0.1, bins=1, region=Box([0, 0, 0], [1, 1, 0.2]))[0, 0]), 2)
    1.0
    """
    fr.require_variables(ds, fr.AXES, "rdf")
    periodic = fr.periodic(ds)
    window = None
    if region is not None and volume is not None:
        raise ValueError("rdf: give region= or volume=, not both (the region has a volume)")
    if region is not None:
        kind = type(region).__name__
        if kind not in ("Box", "Slab"):
            raise ValueError(
                f"rdf: region= must be a Box or Slab (the edge correction is for "
                f"rectangular windows), got {kind}; give volume= instead"
            )
        shape, par = vol.region_shape(region)
        if shape == "box":
            window = (np.asarray(par["lo"], float), np.asarray(par["hi"], float))
        else:
            lo, hi = np.full(3, -np.inf), np.full(3, np.inf)
            lo[par["axis"]], hi[par["axis"]] = par["lo"], par["hi"]
            window = (lo, hi)
    if volume is not None and not (np.isfinite(volume) and volume > 0):
        raise ValueError(f"volume must be a finite number > 0, got {volume!r}")
    if r_max is None:
        first = fr.first_box_params(ds, "rdf", hint="or give r_max=")
        first_box = fr.make_box(first, periodic)
        if window is not None:
            first_box = _window(first_box, *window)
        r_max = 0.25 * float(np.min(first_box.widths))
    r_max = float(r_max)
    if not r_max > 0:
        raise ValueError(f"r_max must be > 0, got {r_max}")
    bins = int(bins)
    if bins < 1:
        raise ValueError(f"bins must be >= 1, got {bins}")
    edges = np.linspace(0.0, r_max, bins + 1)
    if types is None:
        mask_a = mask_b = ds["x"].notnull()
        same = True
    else:
        fr.require_variables(ds, ["type"], "rdf with types")
        a, b = (int(t) for t in types)
        mask_a, mask_b = ds["type"] == a, ds["type"] == b
        same = a == b
    g = fr.per_frame(
        _rdf_frame,
        [*fr.coordinates(ds), fr.box_params(ds), mask_a, mask_b],
        [["particle"]] * 3 + [["box_param"], ["particle"], ["particle"]],
        output_core_dims=["r"],
        output_sizes={"r": bins},
        kwargs={
            "edges": edges,
            "periodic": periodic,
            "same": same,
            "window": window,
            "volume": None if volume is None else float(volume),
        },
    )
    g = g.assign_coords(
        r=(
            "r",
            0.5 * (edges[1:] + edges[:-1]),
            {"units": ds["x"].attrs.get("units", "m"), "long_name": "distance"},
        )
    )
    g.attrs.update(
        long_name="radial distribution function",
        units="1",
        r_edges=edges,
        types=str(types) if types is not None else "all",
        normalisation=(
            "region " + repr(region)
            if region is not None
            else f"volume {volume!r}"
            if volume is not None
            else "box"
        ),
    )
    return fr.frame_coords(ds, g.rename("g"))
