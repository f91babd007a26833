"""Particle–wall contacts with flat primitive walls: :func:`wall_contacts`.

Public home: :mod:`granxr.analysis.neighbors`.

Examples
--------
>>> from granxr.regions import Plane
>>> from granxr.testing import make_trajectory
>>> wc = wall_contacts(make_trajectory(n_particles=200, n_frames=1, seed=0), Plane([0, 0, 0], "z"))
>>> wc.attrs["contact_kind"], bool((wc.wall == 0).all())
('wall', True)
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import xarray as xr

from granxr.analysis._frames import require_variables
from granxr.analysis.regions import Plane

__all__ = ["wall_contacts"]


def wall_contacts(
    ds: xr.Dataset,
    walls: Plane | Sequence[Plane],
    *,
    skin: float = 0.0,
) -> xr.Dataset:
    """Contacts of particles with flat primitive walls (LIGGGHTS ``primitive ... plane``).

    A particle touches a wall when its centre is closer to the plane than its
    radius (walls are two-sided: either side touches).

    Parameters
    ----------
    ds : xarray.Dataset
        Particles Dataset with ``x``, ``y``, ``z``, ``radius``.
    walls : granxr.regions.Plane or sequence of Plane
        The wall planes; ``wall`` in the result is the index in this list.
    skin : float
        Also keep particles with ``overlap > -skin``.

    Returns
    -------
    xarray.Dataset
        Dimension ``contact`` with coordinates ``frame``, ``timestep``; ``i``
        (particle id), ``wall`` (index), ``triangle`` (-1: primitive walls have
        none), ``distance`` (centre to plane), ``overlap = radius - distance``,
        ``normal(contact, spatial)`` (unit vector particle → wall),
        ``contact_point(contact, spatial)``; ``ncontacts(step)``. Computes
        dask-backed input.

    Examples
    --------
    >>> from granxr.regions import Plane
    >>> from granxr.testing import make_trajectory
    >>> ds = make_trajectory(n_particles=300, n_frames=1, seed=0)
    >>> wc = wall_contacts(ds, [Plane([0, 0, 0], "z"), Plane([0, 0, 0.01], "z")])
    >>> bool((wc.overlap > 0).all()), sorted(set(wc.wall.values.tolist()))
    (True, [0, 1])
    """
    if isinstance(walls, Plane):
        walls = [walls]
    walls = list(walls)
    if not walls or not all(isinstance(w, Plane) for w in walls):
        raise TypeError("walls must be a granxr.regions.Plane or a sequence of them")
    require_variables(ds, ["x", "y", "z", "radius"], "wall contacts")
    single = "frame" not in ds["x"].dims
    pick = ds[["x", "y", "z", "radius"]]
    if single:
        pick = pick.expand_dims("frame")
    pos = np.stack([np.asarray(pick[c].values, float) for c in ("x", "y", "z")], axis=-1)
    rad = np.asarray(pick["radius"].values, float)
    ids = (
        np.asarray(pick["id"].values)
        if "id" in pick
        else np.broadcast_to(ds["particle"].values, rad.shape)
    )
    rows = []
    for w, plane in enumerate(walls):
        signed = (pos - plane.point) @ plane.normal
        with np.errstate(invalid="ignore"):
            hit = np.isfinite(signed) & np.isfinite(rad) & (rad - np.abs(signed) > -skin)
        f, p = np.nonzero(hit)
        s = signed[f, p]
        normal = np.where((s > 0)[:, None], -plane.normal, plane.normal)
        rows.append(
            (
                f,
                p,
                np.full(len(f), w),
                np.abs(s),
                rad[f, p] - np.abs(s),
                normal,
                pos[f, p] + normal * np.abs(s)[:, None],
            )
        )
    f, p, wall, dist, overlap, normal, point = (
        np.concatenate(parts) for parts in zip(*rows, strict=True)
    )
    order = np.lexsort([wall, ids[f, p], f])
    f, p, wall, dist, overlap, normal, point = (
        v[order] for v in (f, p, wall, dist, overlap, normal, point)
    )
    frame_values = (
        np.atleast_1d(ds["frame"].values) if "frame" in ds.coords else np.arange(pos.shape[0])
    )
    steps = np.atleast_1d(ds["timestep"].values) if "timestep" in ds.coords else frame_values
    units = ds["x"].attrs.get("units", "m")
    return xr.Dataset(
        {
            "i": ("contact", ids[f, p].astype(np.int64), {"long_name": "particle id"}),
            "wall": ("contact", wall.astype(np.int64), {"long_name": "index of the wall plane"}),
            "triangle": (
                "contact",
                np.full(len(f), -1, np.int64),
                {"long_name": "triangle id (-1: primitive wall)"},
            ),
            "distance": ("contact", dist, {"units": units, "long_name": "centre to wall"}),
            "overlap": ("contact", overlap, {"units": units, "long_name": "radius - distance"}),
            "normal": (
                ("contact", "spatial"),
                normal,
                {"units": "1", "long_name": "unit normal particle to wall"},
            ),
            "contact_point": (
                ("contact", "spatial"),
                point,
                {"units": units, "long_name": "foot of the centre on the wall"},
            ),
            "ncontacts": (
                "step",
                np.bincount(f, minlength=pos.shape[0]).astype(np.int64),
                {"long_name": "contacts per frame"},
            ),
        },
        coords={
            "frame": ("contact", frame_values[f]),
            "timestep": ("contact", steps[f]),
            "step": ("step", steps),
            "spatial": ("spatial", np.array(["x", "y", "z"])),
        },
        attrs={
            "contact_kind": "wall",
            "walls": "; ".join(map(repr, walls)),
            "source": str(ds.attrs.get("source", "")),
            "format": "granxr-contacts",
            "frames": np.asarray(frame_values, dtype=np.int64),
        },
    )
