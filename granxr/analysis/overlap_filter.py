"""Which particles overlap their neighbours too much: :func:`overlap_filter`.

PyGran's ``Neighbors(Particles).filter(percent)`` (used to coarse-grain a packing
or to clean an initial configuration) removes *both* particles of every pair
whose overlap ``r_i + r_j - d`` exceeds ``percent / 100`` of the pair's reduced
radius ``r_i r_j / (r_i + r_j)``. :func:`overlap_filter` gives the same choice as
a boolean mask over ``(frame, particle)``, so ``ds.gran.select(mask)`` is PyGran's
filtered ``Particles``, for every frame at once. Public home:
:mod:`granxr.analysis.neighbors`.

Examples
--------
>>> from granxr.testing import make_trajectory
>>> ds = make_trajectory(n_particles=200, n_frames=1, seed=2)
>>> keep = overlap_filter(ds, 0.05)
>>> keep.dims, bool(keep.sum() <= 200)
(('frame', 'particle'), True)
"""

from __future__ import annotations

from typing import Literal

import numpy as np
import pandas as pd
import xarray as xr

from granxr.analysis._frames import require_variables

__all__ = ["overlap_filter"]


def _per_frame_lookup(ds: xr.Dataset, name: str) -> list[tuple[np.ndarray, np.ndarray]]:
    """Per frame: the sorted ids of the present particles and their ``name`` values."""
    shape_like = ds["x"].reset_coords(drop=True)
    ids = ds["id"] if "id" in ds and "particle" in ds["id"].dims else ds["particle"]
    present = np.atleast_2d(np.asarray(shape_like.notnull().values))
    ids_v = np.atleast_2d(np.asarray(ids.broadcast_like(shape_like).values))
    vals = np.atleast_2d(
        np.asarray(ds[name].reset_coords(drop=True).broadcast_like(shape_like).values)
    )
    out = []
    for k in range(present.shape[0]):
        i_k, v_k = ids_v[k][present[k]], vals[k][present[k]]
        order = np.argsort(i_k, kind="stable")
        out.append((np.asarray(i_k[order], np.int64), v_k[order]))
    return out


def _lookup(table, frame_pos: np.ndarray, ids: np.ndarray, missing) -> np.ndarray:
    """The values of ``ids`` (one per contact) in frames ``frame_pos``; ``missing`` if absent."""
    out = np.full(ids.shape, missing, dtype=np.result_type(missing, *(v for _, v in table)))
    for k, (known, values) in enumerate(table):
        rows = np.flatnonzero(frame_pos == k)
        if rows.size and known.size:
            at = np.clip(np.searchsorted(known, ids[rows]), 0, known.size - 1)
            out[rows] = np.where(known[at] == ids[rows], values[at], missing)
    return out


def overlap_filter(
    ds: xr.Dataset,
    fraction: float,
    *,
    backend: Literal["auto", "c", "numpy", "numba"] = "auto",
    among: xr.Dataset | Literal["all", "selection"] = "all",
    body: str | None = None,
) -> xr.DataArray:
    """Particles in no pair that overlaps by more than ``fraction`` of its reduced radius.

    A pair ``(i, j)`` overlaps too much when ``r_i + r_j - d > fraction * r_i r_j /
    (r_i + r_j)``; both its particles are then left out (PyGran's
    ``Neighbors(Particles).filter(percent)`` with ``percent = 100 * fraction``).

    Parameters
    ----------
    ds : xarray.Dataset
        Particles Dataset with ``x``, ``y``, ``z`` and ``radius`` (periodic and
        triclinic boxes honoured, as in :func:`granxr.analysis.neighbors.contacts`).
    fraction : float
        Largest overlap kept, relative to the reduced radius (``0.05`` = 5 %).
        ``0`` leaves out every particle that touches another (PyGran's ``filter(0)``
        returns every particle instead).
    backend : {'auto', 'c', 'numpy', 'numba'}
        Pair-search kernel; see :func:`~granxr.analysis.pair_search.find_pairs` (``'numba'`` is
        an alias of ``'c'``).
    among : {'all', 'selection'} or xarray.Dataset
        Whose overlaps count, as in :func:`~granxr.analysis.neighbors.contacts`: on a
        selection, ``'all'`` (default) also counts overlaps with particles outside it;
        ``'selection'`` only those inside it (what PyGran's ``Neighbors(selection)`` sees).
    body : str, optional
        Per-particle body (clump) id, e.g. ``"mol"``: overlaps inside one clump do not count.

    Returns
    -------
    xarray.DataArray
        Boolean ``(frame, particle)`` named ``keep``: True where the particle is
        present and in no pair overlapping by more than the limit. ``ds.gran.select(keep)``
        is the filtered Dataset.

    Raises
    ------
    ValueError
        If ``fraction`` is negative or not a number.
    granxr.errors.MissingVariableError
        Without ``radius``.

    Examples
    --------
    Two pairs of unit spheres: one overlapping by 0.1 (20 % of the reduced radius 0.5),
    one by 0.01 (2 %):

    >>> import numpy as np, xarray as xr
    >>> ds = xr.Dataset(
    ...     {"x": (("frame", "particle"), [[0.0, 1.9, 10.0, 11.99]]),
    ...      "y": (("frame", "particle"), np.zeros((1, 4))),
    ...      "z": (("frame", "particle"), np.zeros((1, 4))),
    ...      "radius": (("frame", "particle"), np.ones((1, 4)))},
    ...     coords={"frame": [0], "particle": [1, 2, 3, 4]})
    >>> overlap_filter(ds, 0.05).values.tolist()
    [[False, False, True, True]]
    >>> overlap_filter(ds, 0.5).values.tolist(), overlap_filter(ds, 0).values.tolist()
    ([[True, True, True, True]], [[False, False, False, False]])
    """
    from granxr.analysis.contact_pairs import _neighbour_pool, contacts

    if not (isinstance(fraction, (int, float, np.integer, np.floating)) and fraction >= 0):
        raise ValueError(f"fraction must be a number >= 0, got {fraction!r}")
    require_variables(ds, ["x", "y", "z", "radius"], "overlap_filter")
    c = contacts(ds, backend=backend, among=among, body=body)
    pool = _neighbour_pool(ds, among)
    pool = ds if pool is None else pool
    labels = np.atleast_1d(ds["frame"].values) if "frame" in ds.coords else np.arange(1)
    pos = pd.Index(labels).get_indexer(c["frame"].values)
    radii = _per_frame_lookup(pool, "radius")
    i, j = c["i"].values, c["j"].values
    ri, rj = _lookup(radii, pos, i, np.nan), _lookup(radii, pos, j, np.nan)
    too_much = c["overlap"].values > fraction * ri * rj / (ri + rj)
    present = ds["x"].notnull().reset_coords(drop=True)
    n = ds.sizes["particle"]
    rows = _per_frame_lookup(ds.assign(_row=present * 0 + np.arange(n)), "_row")
    keep = np.atleast_2d(np.asarray(present.values)).copy()
    for end in (i, j):
        row = _lookup(rows, pos[too_much], end[too_much], -1).astype(np.int64)
        hit = row >= 0
        keep[pos[too_much][hit], row[hit]] = False
    out = xr.DataArray(
        keep.reshape(present.shape),
        dims=present.dims,
        coords={k: v for k, v in ds["x"].coords.items()},
        name="keep",
        attrs={
            "long_name": "particle in no pair overlapping by more than the limit",
            "criterion": f"r_i + r_j - d <= {float(fraction)!r} * r_i r_j / (r_i + r_j)",
        },
    )
    return out
