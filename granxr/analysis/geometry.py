"""Simulation boxes: box matrix, periodic flags, wrapping and minimum-image displacements.

Conventions (LAMMPS/LIGGGHTS, DESIGN §2.1)
------------------------------------------
A particles Dataset stores the box as ``box_lo(frame, spatial)``,
``box_hi(frame, spatial)`` and, for triclinic boxes only,
``box_tilt(frame, tilt)`` with the tilt factors ``xy, xz, yz``.
``box_lo``/``box_hi`` are LAMMPS' ``xlo, xhi, ylo, yhi, zlo, zhi`` — the
origin and the far corner of the *untilted* box — not the ``*_bound`` values a
triclinic dump header holds (those include the tilt). Use
:func:`bounds_to_lohi` / :func:`lohi_to_bounds` to convert between the two.

The box edge vectors are the rows of a lower-triangular 3×3 matrix::

    a = (xhi - xlo, 0,         0        )
    b = (xy,        yhi - ylo, 0        )
    c = (xz,        yz,        zhi - zlo)

so a point with fractional coordinates ``s`` is at ``origin + s @ vectors``.
Periodic dimensions come from ``attrs["boundary"]`` (``"pp pp fm"``: a
dimension is periodic when its letters are ``p``).

Main entry points
-----------------
:class:`SimulationBox`
    One frame's box: ``origin``, ``vectors``, ``periodic``; methods
    ``to_fractional``, ``to_cartesian``, ``wrap``, ``minimum_image``, properties
    ``volume``, ``lengths``, ``widths`` (perpendicular widths, which limit the
    largest cutoff usable with the minimum-image convention: ``widths / 2``).
:func:`simulation_box`
    ``SimulationBox`` of frame ``k`` of a particles Dataset (``None`` box
    variables give a free, non-periodic box spanning the particles).
:func:`box_matrix`, :func:`periodic_flags`, :func:`positions`
    Vectorised helpers over frames, and the ``(frame, particle, spatial)``
    position array (lazy on dask).

Examples
--------
>>> import numpy as np
>>> from granxr.analysis.geometry import SimulationBox
>>> box = SimulationBox.from_lohi([0, 0, 0], [1, 1, 1], periodic=(True, True, False))
>>> box.minimum_image(np.array([[0.9, 0.2, 0.9]])).round(6).tolist()
[[-0.1, 0.2, 0.9]]
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import xarray as xr

__all__ = [
    "SimulationBox",
    "box_matrix",
    "bounds_to_lohi",
    "lohi_to_bounds",
    "periodic_flags",
    "positions",
    "simulation_box",
    "wrap",
    "minimum_image",
]

_SPATIAL = ("x", "y", "z")


def _cross(u: list[float], v: list[float]) -> np.ndarray:
    """``np.cross(u, v)`` of two 3-vectors, term by term as numpy computes it (same bits)."""
    return np.array(
        [u[1] * v[2] - u[2] * v[1], u[2] * v[0] - u[0] * v[2], u[0] * v[1] - u[1] * v[0]]
    )


def periodic_flags(boundary: str | None) -> tuple[bool, bool, bool]:
    """Periodic flag per dimension from a LIGGGHTS boundary string.

    Parameters
    ----------
    boundary : str or None
        Three words of boundary letters as written in dumps (``"pp pp fm"``)
        or in decks (``"p p f"``). ``None`` means non-periodic everywhere.

    Returns
    -------
    tuple of 3 bool

    Examples
    --------
    >>> periodic_flags("pp pp fm")
    (True, True, False)
    >>> periodic_flags("p f p")
    (True, False, True)
    """
    if boundary is None:
        return (False, False, False)
    words = str(boundary).split()
    if len(words) != 3 or not all(w and set(w) <= set("pfsm") for w in words):
        raise ValueError(f"boundary {boundary!r} is not three words of letters p/f/s/m")
    return tuple(w[0] == "p" for w in words)  # type: ignore[return-value]


def box_matrix(
    box_lo: np.ndarray | Sequence[float],
    box_hi: np.ndarray | Sequence[float],
    box_tilt: np.ndarray | Sequence[float] | None = None,
) -> np.ndarray:
    """Box edge vectors as rows of a lower-triangular matrix.

    Parameters
    ----------
    box_lo, box_hi : array_like, shape (..., 3)
        ``xlo ylo zlo`` and ``xhi yhi zhi`` (LAMMPS lo/hi, not the tilted bounds).
    box_tilt : array_like, shape (..., 3), optional
        ``xy xz yz`` tilt factors.

    Returns
    -------
    ndarray, shape (..., 3, 3)
        Rows ``a``, ``b``, ``c``.

    Examples
    --------
    >>> box_matrix([0, 0, 0], [2, 3, 4], [0.5, 0.0, 0.25]).tolist()
    [[2.0, 0.0, 0.0], [0.5, 3.0, 0.0], [0.0, 0.25, 4.0]]
    """
    lo = np.asarray(box_lo, dtype=float)
    hi = np.asarray(box_hi, dtype=float)
    lengths = hi - lo
    out = np.zeros(lengths.shape[:-1] + (3, 3))
    out[..., 0, 0] = lengths[..., 0]
    out[..., 1, 1] = lengths[..., 1]
    out[..., 2, 2] = lengths[..., 2]
    if box_tilt is not None:
        tilt = np.asarray(box_tilt, dtype=float)
        out[..., 1, 0] = tilt[..., 0]  # xy
        out[..., 2, 0] = tilt[..., 1]  # xz
        out[..., 2, 1] = tilt[..., 2]  # yz
    return out


def bounds_to_lohi(
    bound_lo: np.ndarray, bound_hi: np.ndarray, tilt: np.ndarray | None
) -> tuple[np.ndarray, np.ndarray]:
    """Convert triclinic dump bounds (``xlo_bound`` ...) to LAMMPS lo/hi.

    A triclinic ``ITEM: BOX BOUNDS xy xz yz`` header stores the bounding box of
    the tilted cell; ``xlo = xlo_bound - min(0, xy, xz, xy + xz)``,
    ``xhi = xhi_bound - max(0, xy, xz, xy + xz)``, ``ylo = ylo_bound - min(0, yz)``,
    ``yhi = yhi_bound - max(0, yz)``; z is unchanged.

    Parameters
    ----------
    bound_lo, bound_hi, tilt : array_like, shape (..., 3)

    Returns
    -------
    (lo, hi) : tuple of ndarray, shape (..., 3)

    Examples
    --------
    >>> lo, hi = bounds_to_lohi([-0.05, 0, 0], [0.07, 0.1, 0.1], [0.02, 0.0, 0.0])
    >>> lo.tolist(), hi.tolist()
    ([-0.05, 0.0, 0.0], [0.05, 0.1, 0.1])
    """
    blo = np.array(bound_lo, dtype=float)
    bhi = np.array(bound_hi, dtype=float)
    t = np.asarray(tilt, dtype=float)
    xy, xz, yz = t[..., 0], t[..., 1], t[..., 2]
    zero = np.zeros_like(xy)
    blo[..., 0] -= np.minimum.reduce([zero, xy, xz, xy + xz])
    bhi[..., 0] -= np.maximum.reduce([zero, xy, xz, xy + xz])
    blo[..., 1] -= np.minimum(zero, yz)
    bhi[..., 1] -= np.maximum(zero, yz)
    return blo, bhi


def lohi_to_bounds(
    lo: np.ndarray, hi: np.ndarray, tilt: np.ndarray | None
) -> tuple[np.ndarray, np.ndarray]:
    """Inverse of :func:`bounds_to_lohi` (what a triclinic dump header holds).

    Examples
    --------
    >>> blo, bhi = lohi_to_bounds([-0.05, 0, 0], [0.05, 0.1, 0.1], [0.02, 0.0, 0.0])
    >>> blo.tolist(), bhi.tolist()
    ([-0.05, 0.0, 0.0], [0.07, 0.1, 0.1])
    """
    blo = np.array(lo, dtype=float)
    bhi = np.array(hi, dtype=float)
    t = np.asarray(tilt, dtype=float)
    xy, xz, yz = t[..., 0], t[..., 1], t[..., 2]
    zero = np.zeros_like(xy)
    blo[..., 0] += np.minimum.reduce([zero, xy, xz, xy + xz])
    bhi[..., 0] += np.maximum.reduce([zero, xy, xz, xy + xz])
    blo[..., 1] += np.minimum(zero, yz)
    bhi[..., 1] += np.maximum(zero, yz)
    return blo, bhi


@dataclass(frozen=True)
class SimulationBox:
    """One frame's simulation box (possibly triclinic, possibly periodic).

    Parameters
    ----------
    origin : ndarray, shape (3,)
        ``xlo ylo zlo``.
    vectors : ndarray, shape (3, 3)
        Edge vectors ``a, b, c`` as rows (see :func:`box_matrix`).
    periodic : tuple of 3 bool
        Periodic flag per dimension (periodicity is along ``a``, ``b``, ``c``).

    Examples
    --------
    >>> box = SimulationBox.from_lohi([0, 0, 0], [1, 1, 1], tilt=[0.5, 0, 0],
    ...                               periodic=(True, True, True))
    >>> box.is_triclinic, round(box.volume, 6), box.widths.round(4).tolist()
    (True, 1.0, [0.8944, 1.0, 1.0])
    >>> box.wrap([[1.8, 0.5, 0.5]]).round(6).tolist()
    [[0.8, 0.5, 0.5]]
    """

    origin: np.ndarray
    vectors: np.ndarray
    periodic: tuple[bool, bool, bool] = (False, False, False)

    def __post_init__(self) -> None:
        origin = np.asarray(self.origin, dtype=float).reshape(3)
        vectors = np.asarray(self.vectors, dtype=float).reshape(3, 3)
        if not np.all(np.isfinite(vectors)) or abs(np.linalg.det(vectors)) <= 0:
            raise ValueError(f"degenerate simulation box with edge vectors {vectors.tolist()}")
        object.__setattr__(self, "origin", origin)
        object.__setattr__(self, "vectors", vectors)
        object.__setattr__(self, "periodic", tuple(bool(p) for p in self.periodic))

    @classmethod
    def from_lohi(
        cls,
        lo: Sequence[float],
        hi: Sequence[float],
        tilt: Sequence[float] | None = None,
        periodic: Sequence[bool] | str | None = None,
    ) -> SimulationBox:
        """Build from LAMMPS ``lo``/``hi`` (and tilt); ``periodic`` may be a boundary string."""
        if isinstance(periodic, str) or periodic is None:
            periodic = periodic_flags(periodic)
        return cls(np.asarray(lo, float), box_matrix(lo, hi, tilt), tuple(periodic))

    @property
    def is_triclinic(self) -> bool:
        """True when any tilt factor is non-zero."""
        return bool(np.any(self.vectors[np.tril_indices(3, -1)] != 0))

    @property
    def volume(self) -> float:
        """Box volume."""
        return float(abs(np.linalg.det(self.vectors)))

    @property
    def lengths(self) -> np.ndarray:
        """``xhi - xlo``, ``yhi - ylo``, ``zhi - zlo``."""
        return np.diag(self.vectors).copy()

    @property
    def widths(self) -> np.ndarray:
        """Perpendicular widths: distance between opposite faces, per edge vector."""
        a, b, c = self.vectors.tolist()  # np.cross's arithmetic, without its per-call cost
        vol = self.volume
        return np.array(
            [
                vol / np.linalg.norm(_cross(b, c)),
                vol / np.linalg.norm(_cross(c, a)),
                vol / np.linalg.norm(_cross(a, b)),
            ]
        )

    def to_fractional(self, points: np.ndarray) -> np.ndarray:
        """Fractional coordinates ``s`` with ``points = origin + s @ vectors``."""
        pts = np.asarray(points, dtype=float)
        return np.linalg.solve(self.vectors.T, (pts - self.origin).reshape(-1, 3).T).T.reshape(
            pts.shape
        )

    def to_cartesian(self, fractional: np.ndarray) -> np.ndarray:
        """Cartesian points from fractional coordinates."""
        return self.origin + np.asarray(fractional, dtype=float) @ self.vectors

    def wrap(self, points: np.ndarray) -> np.ndarray:
        """Map points into the box along periodic dimensions (others untouched)."""
        frac = self.to_fractional(points)
        for d in range(3):
            if self.periodic[d]:
                frac[..., d] -= np.floor(frac[..., d])
                frac[..., d][frac[..., d] >= 1.0] = 0.0  # -1e-17 wraps to 1.0 in floating point
        return self.to_cartesian(frac)

    def minimum_image(self, displacement: np.ndarray) -> np.ndarray:
        """Shortest periodic image of displacement vectors, shape (..., 3).

        Exact for any tilt: after rounding in fractional space the 27
        neighbouring images are compared and the shortest kept.
        """
        dr = np.asarray(displacement, dtype=float)
        if not any(self.periodic):
            return dr.copy()
        flat = dr.reshape(-1, 3)
        frac = np.linalg.solve(self.vectors.T, flat.T).T
        mask = np.array(self.periodic)
        frac[:, mask] -= np.round(frac[:, mask])
        best = frac @ self.vectors
        if self.is_triclinic:
            shifts = (
                np.array(
                    np.meshgrid(*[[-1, 0, 1] if p else [0] for p in self.periodic], indexing="ij")
                )
                .reshape(3, -1)
                .T
            )
            candidates = best[:, None, :] + (shifts @ self.vectors)[None, :, :]
            pick = np.argmin(np.einsum("nkd,nkd->nk", candidates, candidates), axis=1)
            best = candidates[np.arange(len(best)), pick]
        return best.reshape(dr.shape)


def wrap(points: np.ndarray, box: SimulationBox) -> np.ndarray:
    """Wrap points into ``box`` along its periodic dimensions; see :meth:`SimulationBox.wrap`.

    Examples
    --------
    >>> box = SimulationBox.from_lohi([0, 0, 0], [1, 1, 1], periodic="pp pp ff")
    >>> wrap([[-0.25, 1.5, 1.5]], box).tolist()
    [[0.75, 0.5, 1.5]]
    """
    return box.wrap(points)


def minimum_image(displacement: np.ndarray, box: SimulationBox) -> np.ndarray:
    """Minimum-image displacement vectors; see :meth:`SimulationBox.minimum_image`.

    Examples
    --------
    >>> box = SimulationBox.from_lohi([0, 0, 0], [1, 1, 1], periodic="pp pp pp")
    >>> minimum_image([[0.75, -0.75, 0.25]], box).tolist()
    [[-0.25, 0.25, 0.25]]
    """
    return box.minimum_image(displacement)


def simulation_box(ds: xr.Dataset, frame: int = 0) -> SimulationBox | None:
    """The :class:`SimulationBox` of frame ``frame`` (positional index) of a particles Dataset.

    Parameters
    ----------
    ds : xarray.Dataset
        Particles Dataset with ``box_lo``/``box_hi`` (and ``box_tilt``) and
        ``attrs["boundary"]``; a Dataset without a ``frame`` dim is one frame.
    frame : int
        Positional frame index.

    Returns
    -------
    SimulationBox or None
        ``None`` when the Dataset has no box variables.

    Examples
    --------
    >>> from granxr.testing import make_trajectory
    >>> ds = make_trajectory(n_particles=3, n_frames=2, boundary="pp pp ff")
    >>> simulation_box(ds, 1).periodic
    (True, True, False)
    """
    if "box_lo" not in ds or "box_hi" not in ds:
        return None

    def one(name: str) -> np.ndarray:
        var = ds[name]
        if "frame" in var.dims:
            var = var.isel(frame=frame)
        return np.asarray(var.values, dtype=float)

    tilt = one("box_tilt") if "box_tilt" in ds else None
    return SimulationBox.from_lohi(
        one("box_lo"), one("box_hi"), tilt, periodic_flags(ds.attrs.get("boundary"))
    )


def positions(ds: xr.Dataset) -> xr.DataArray:
    """Positions as one ``(..., spatial)`` DataArray stacked from ``x``, ``y``, ``z``.

    Stays lazy on dask-backed Datasets.

    Examples
    --------
    >>> from granxr.testing import make_trajectory
    >>> positions(make_trajectory(n_particles=4, n_frames=2)).dims
    ('frame', 'particle', 'spatial')
    """
    from granxr.analysis._frames import require_variables  # _frames builds on this module

    require_variables(ds, _SPATIAL, "positions")
    pos = xr.concat(
        [ds[c].reset_coords(drop=True) for c in _SPATIAL],
        dim="spatial",
        coords="minimal",
        compat="override",
        join="exact",
    )
    pos = pos.transpose(*ds["x"].dims, "spatial").rename("position")
    pos = pos.assign_coords(ds["x"].coords).assign_coords(spatial=list(_SPATIAL))
    pos.attrs.update(units=ds["x"].attrs.get("units", "m"), long_name="particle position")
    return pos
