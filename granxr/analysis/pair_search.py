"""Pair search: all pairs closer than a cutoff, by cell lists in O(N), periodic and triclinic.

:func:`find_pairs` ``(positions, box, cutoff)`` → ``i, j, distance`` (row
indices with ``i < j``, each pair once, sorted by ``(i, j)``), optionally the
minimum-image vectors ``x_j - x_i``. Works on plain numpy arrays; the
Dataset-level contact functions (:mod:`granxr.analysis.contact_pairs`,
:mod:`granxr.analysis.coordination_numbers`) are built on it. Public home:
:mod:`granxr.analysis.neighbors`.

Examples
--------
>>> import numpy as np
>>> from granxr.analysis.pair_search import find_pairs
>>> i, j, d = find_pairs(np.array([[0.0, 0, 0], [0.4, 0, 0], [2.0, 0, 0]]), None, 1.0)
>>> i.tolist(), j.tolist(), d.round(6).tolist()
([0], [1], [0.4])
"""

from __future__ import annotations

from typing import Literal

import numpy as np

from granxr.analysis import _cells
from granxr.analysis.geometry import SimulationBox

__all__ = ["find_pairs"]


def find_pairs(
    positions: np.ndarray,
    box: SimulationBox | None,
    cutoff: float,
    *,
    backend: Literal["auto", "c", "numpy", "numba"] = "auto",
    sort: bool = True,
    return_vectors: bool = False,
    radii: np.ndarray | None = None,
):
    """All pairs of points closer than ``cutoff``, each once, by a cell list.

    Parameters
    ----------
    positions : ndarray, shape (N, 3)
        Finite coordinates (drop absent particles first).
    box : SimulationBox or None
        Simulation box; periodic dimensions are wrapped and searched across
        faces; triclinic boxes are handled exactly. ``None``: free space.
    cutoff : float
        Pairs with distance ``< cutoff`` are returned. In periodic dimensions
        it must not exceed half the perpendicular box width.
    backend : {'auto', 'c', 'numpy', 'numba'}
        ``'c'``: the compiled C kernel (built at install time; the cells of a large frame
        are scanned on ``parse_threads`` threads); ``'numpy'``: the plain numpy kernel
        (the reference); both give the same pairs and bits. ``'auto'`` uses C when it is
        built, numpy otherwise. ``'numba'`` is an alias of ``'c'`` (the former compiled
        kernel's name).
    sort : bool
        Sort the pairs by ``(i, j)`` (deterministic output).
    return_vectors : bool
        Also return the minimum-image vectors ``positions[j] - positions[i]``.
    radii : ndarray, shape (N,), optional
        Also require ``distance < radii[i] + radii[j]``: touching spheres, tested
        inside the search (``cutoff`` must then be at least ``2 * radii.max()``).

    Returns
    -------
    i, j : ndarray of int64, shape (M,)
        Row indices into ``positions``, ``i < j``.
    distance : ndarray of float64, shape (M,)
    vectors : ndarray of float64, shape (M, 3)
        Only when ``return_vectors=True``.

    Raises
    ------
    ValueError
        Non-finite positions, a negative cutoff, or a cutoff larger than half
        a periodic width.
    RuntimeError
        ``backend='c'`` when the C extension was not built.

    Examples
    --------
    >>> import numpy as np
    >>> pts = np.array([[0.0, 0, 0], [0.5, 0, 0], [3.0, 0, 0]])
    >>> i, j, d, v = find_pairs(pts, None, 1.0, return_vectors=True)
    >>> i.tolist(), j.tolist(), d.tolist(), v.tolist()
    ([0], [1], [0.5], [[0.5, 0.0, 0.0]])
    """
    pts = np.ascontiguousarray(np.asarray(positions, dtype=np.float64))
    if pts.ndim != 2 or pts.shape[1] != 3:
        raise ValueError(f"positions must have shape (N, 3), got {pts.shape}")
    cutoff = float(cutoff)
    if not np.isfinite(cutoff) or cutoff < 0:
        raise ValueError(f"cutoff must be a finite number >= 0, got {cutoff}")
    if not np.all(np.isfinite(pts)):
        raise ValueError("positions contain NaN or inf; drop absent particles before the search")
    use_c = _cells.uses_c(backend)
    n = len(pts)
    empty = (np.empty(0, np.int64), np.empty(0, np.int64), np.empty(0))
    if n < 2 or cutoff == 0:
        return (*empty, np.empty((0, 3))) if return_vectors else empty

    if box is None:
        lo, hi = pts.min(axis=0), pts.max(axis=0)
        span = np.where(hi > lo, hi - lo, 1.0)
        box = SimulationBox(lo, np.diag(span), (False, False, False))
    widths = box.widths
    for d in range(3):
        if box.periodic[d] and cutoff > widths[d] / 2:
            raise ValueError(
                f"cutoff {cutoff:g} exceeds half the periodic box width along "
                f"{'xyz'[d]} ({widths[d] / 2:g}); the minimum-image convention needs it smaller"
            )
    # the grid lives only during this search: its arrays are the thread's scratch (C)
    grid = _cells.prepare_grid(
        pts, box.origin, box.vectors, box.periodic, cutoff, widths, use_c=use_c, scratch=use_c
    )
    if radii is not None:
        radii = np.asarray(radii, dtype=np.float64)
        if radii.shape != (n,):
            raise ValueError(f"radii must have shape ({n},), got {radii.shape}")
        sorted_radii = _cells._scratch("radii", n) if use_c else None
        grid.radii = np.take(radii, grid.order, out=sorted_radii)  # contiguous
    if use_c:
        i, j, distance, dr = _cells.c_pairs(grid, sort=sort, vectors=return_vectors)
    else:
        i, j, dr = _cells.numpy_pairs(grid)
        if sort and len(i):
            key = np.argsort(i * n + j, kind="stable")
            i, j, dr = i[key], j[key], dr[key]
        distance = np.sqrt(dr[:, 0] ** 2 + dr[:, 1] ** 2 + dr[:, 2] ** 2)  # as the kernel
    return (i, j, distance, dr) if return_vectors else (i, j, distance)
