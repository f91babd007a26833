"""Lattices of equal spheres whose structure is known exactly (for known-answer checks).

:func:`cubic_lattice` builds sc/bcc/fcc packings and :func:`hcp_lattice` hcp ones as
particles Datasets (public from :mod:`granxr.testing`): packing fraction, RDF peaks and
coordination are known, so analysis code can be checked against them.

Examples
--------
>>> from granxr.testing import cubic_lattice
>>> cubic_lattice("sc", cells=2).sizes["particle"]
8
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Literal

import numpy as np
import xarray as xr


def cubic_lattice(
    kind: Literal["sc", "bcc", "fcc"] = "sc",
    cells: int | Sequence[int] = 4,
    spacing: float = 1.0,
    *,
    radius: float | None = None,
    n_frames: int = 1,
    boundary: str = "pp pp pp",
    origin: Sequence[float] = (0.0, 0.0, 0.0),
) -> xr.Dataset:
    """A cubic lattice of equal spheres as a particles Dataset (for known-answer checks).

    Parameters
    ----------
    kind : {'sc', 'bcc', 'fcc'}
        Simple, body-centred or face-centred cubic.
    cells : int or sequence of 3 int
        Unit cells along x, y, z.
    spacing : float
        Lattice constant (edge of the cubic unit cell).
    radius : float, optional
        Sphere radius; default: touching neighbours (densest packing of the lattice).
    n_frames : int
        Identical frames to repeat.
    boundary : str
        Boundary letters; the box is exactly the lattice's periodic cell.
    origin : sequence of 3 float
        Lower box corner; sites sit at ``origin + spacing * (i + 1/4 + basis)``.

    Returns
    -------
    xarray.Dataset

    Examples
    --------
    >>> from granxr.testing import cubic_lattice
    >>> ds = cubic_lattice("fcc", cells=2, spacing=1.0)
    >>> ds.sizes["particle"], round(float(ds.radius[0, 0]), 4)
    (32, 0.3536)
    """
    basis = {
        "sc": [[0, 0, 0]],
        "bcc": [[0, 0, 0], [0.5, 0.5, 0.5]],
        "fcc": [[0, 0, 0], [0.5, 0.5, 0], [0.5, 0, 0.5], [0, 0.5, 0.5]],
    }
    if kind not in basis:
        raise ValueError(f"kind must be 'sc', 'bcc' or 'fcc', got {kind!r}")
    n = np.broadcast_to(np.asarray(cells, dtype=int), (3,))
    grid = np.stack(np.meshgrid(*[np.arange(k) for k in n], indexing="ij"), -1).reshape(-1, 3)
    sites = (grid[:, None, :] + np.asarray(basis[kind])[None] + 0.25).reshape(-1, 3)
    pos = np.asarray(origin, float) + spacing * sites
    nearest = {"sc": 1.0, "bcc": np.sqrt(3) / 2, "fcc": 1 / np.sqrt(2)}[kind] * spacing
    rad = nearest / 2 if radius is None else float(radius)
    lo = np.asarray(origin, float)
    hi = lo + spacing * n
    return _lattice_dataset(pos, rad, lo, hi, n_frames, boundary, f"cubic_lattice({kind!r})")


def hcp_lattice(
    cells: int | Sequence[int] = 4,
    spacing: float = 1.0,
    *,
    radius: float | None = None,
    n_frames: int = 1,
    boundary: str = "pp pp pp",
    origin: Sequence[float] = (0.0, 0.0, 0.0),
) -> xr.Dataset:
    """A hexagonal close-packed (hcp, ABAB) lattice of equal spheres as a particles Dataset.

    The orthorhombic cell of hcp (4 sites: ``a × √3 a × √(8/3) a``, ``a`` the
    nearest-neighbour distance) is repeated ``cells`` times, so a periodic box is
    exactly the lattice's periodic cell: with touching spheres every sphere has
    12 contacts and the packing fraction is π/(3√2) ≈ 0.7405, as for fcc.
    The close-packed layers are normal to z, A layers at ``z = c (k + 1/4)`` and B
    layers at ``z = c (k + 3/4)`` above ``origin`` (``c = √(8/3) a``). PyGran's
    ``generator.hcp(natoms, radius)`` builds the same stacking in a non-periodic block
    of ``int(natoms ** (1/3))³`` sites (rounding down: ``natoms=216`` gives 125, the
    other 91 stay at the origin).

    Parameters
    ----------
    cells : int or sequence of 3 int
        Orthorhombic cells along x, y, z (4 spheres each).
    spacing : float
        Nearest-neighbour distance ``a`` (the in-layer lattice constant).
    radius : float, optional
        Sphere radius; default ``spacing / 2`` (touching neighbours).
    n_frames : int
        Identical frames to repeat.
    boundary : str
        Boundary letters; the box is ``cells × (a, √3 a, √(8/3) a)``.
    origin : sequence of 3 float
        Lower box corner; sites sit at ``origin + cell × (i + 1/4 + basis)``.

    Returns
    -------
    xarray.Dataset

    Examples
    --------
    >>> from granxr.testing import hcp_lattice
    >>> ds = hcp_lattice(cells=3, spacing=1.0)
    >>> ds.sizes["particle"], float(ds.radius[0, 0])
    (108, 0.5)
    >>> from granxr.analysis.neighbors import coordination
    >>> sorted(set(coordination(ds, skin=1e-9).values.ravel().tolist()))
    [12.0]
    """
    n = np.broadcast_to(np.asarray(cells, dtype=int), (3,))
    cell = float(spacing) * np.array([1.0, np.sqrt(3.0), np.sqrt(8.0 / 3.0)])
    basis = np.array([[0, 0, 0], [0.5, 0.5, 0], [0.5, 1 / 6, 0.5], [0, 2 / 3, 0.5]])
    grid = np.stack(np.meshgrid(*[np.arange(k) for k in n], indexing="ij"), -1).reshape(-1, 3)
    sites = (grid[:, None, :] + basis[None] + 0.25).reshape(-1, 3)
    lo = np.asarray(origin, float)
    pos = lo + cell * sites
    rad = spacing / 2 if radius is None else float(radius)
    return _lattice_dataset(pos, rad, lo, lo + cell * n, n_frames, boundary, "hcp_lattice()")


def _lattice_dataset(pos, rad, lo, hi, n_frames, boundary, source) -> xr.Dataset:
    """Particles Dataset of equal spheres at ``pos`` in the box ``[lo, hi]``, repeated."""
    count = len(pos)
    shape = (n_frames, count)

    def var(values, units):
        return (("frame", "particle"), np.broadcast_to(values, shape).copy(), {"units": units})

    data = {
        "x": var(pos[:, 0], "m"),
        "y": var(pos[:, 1], "m"),
        "z": var(pos[:, 2], "m"),
        "radius": var(np.full(count, rad), "m"),
        "box_lo": (("frame", "spatial"), np.broadcast_to(lo, (n_frames, 3)).copy(), {"units": "m"}),
        "box_hi": (("frame", "spatial"), np.broadcast_to(hi, (n_frames, 3)).copy(), {"units": "m"}),
    }
    coords = {
        "particle": np.arange(1, count + 1),
        "frame": np.arange(n_frames),
        "spatial": ["x", "y", "z"],
    }
    return xr.Dataset(
        data,
        coords=coords,
        attrs={
            "boundary": boundary,
            "units_system": "si",
            "source": f"granxr.testing.{source}",
        },
    )
