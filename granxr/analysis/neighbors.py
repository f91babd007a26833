"""Neighbour search and contacts: cell lists in O(N) per frame, periodic and triclinic.

Low level
---------
:func:`find_pairs` ``(positions, box, cutoff)`` → ``i, j, distance`` (row
indices with ``i < j``, each pair once, sorted by ``(i, j)``), optionally the
minimum-image vectors ``x_j - x_i``. Works on plain numpy arrays; ``box`` is a
:class:`granxr.analysis.geometry.SimulationBox` (periodic and/or triclinic) or
``None`` for free space. Every pair closer than ``cutoff`` (strictly) is
returned; in periodic dimensions the cutoff may be at most half the box's
perpendicular width (minimum-image convention), so each pair has at most one
image within it. A compiled numba kernel is used when numba is installed and
the set is large; the plain numpy kernel gives identical pairs.

Dataset level
-------------
:func:`contacts` (the contacts Dataset: dim ``contact``), :func:`overlaps`,
:func:`coordination` (``(frame, particle)``, lazy on dask),
:func:`wall_contacts` (primitive planes).

Examples
--------
>>> import numpy as np
>>> from granxr.analysis.geometry import SimulationBox
>>> from granxr.analysis.neighbors import find_pairs
>>> pts = np.array([[0.05, 0.5, 0.5], [0.95, 0.5, 0.5], [0.5, 0.5, 0.5]])
>>> box = SimulationBox.from_lohi([0, 0, 0], [1, 1, 1], periodic="pp pp pp")
>>> i, j, d = find_pairs(pts, box, 0.2)
>>> i.tolist(), j.tolist(), d.round(6).tolist()
([0], [1], [0.1])
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Literal

import numpy as np
import xarray as xr

from granxr.analysis import _cells
from granxr.analysis._frames import require_variables
from granxr.analysis.geometry import SimulationBox, periodic_flags
from granxr.analysis.regions import Plane

__all__ = [
    "find_pairs",
    "contacts",
    "overlaps",
    "coordination",
    "body_coordination",
    "wall_contacts",
    "count_per_frame",
]

# Below this many points the numpy kernel is as fast and needs no JIT load.
_NUMBA_MIN_POINTS = 4000


def find_pairs(
    positions: np.ndarray,
    box: SimulationBox | None,
    cutoff: float,
    *,
    backend: Literal["auto", "numba", "numpy"] = "auto",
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
    backend : {'auto', 'numba', 'numpy'}
        ``'auto'`` uses numba when installed and ``N`` is large.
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
    if backend not in ("auto", "numba", "numpy"):
        raise ValueError(f"backend must be 'auto', 'numba' or 'numpy', got {backend!r}")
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
    use_numba = backend == "numba" or (
        backend == "auto" and _cells.auto_numba(n, _NUMBA_MIN_POINTS)
    )
    grid = _cells.prepare_grid(
        pts, box.origin, box.vectors, box.periodic, cutoff, widths, use_numba=use_numba
    )
    if radii is not None:
        radii = np.asarray(radii, dtype=np.float64)
        if radii.shape != (n,):
            raise ValueError(f"radii must have shape ({n},), got {radii.shape}")
        grid.radii = np.ascontiguousarray(radii[grid.order])
    if use_numba:
        i, j, distance, dr = _cells.numba_pairs(grid, sort=sort)
    else:
        i, j, dr = _cells.numpy_pairs(grid)
        if sort and len(i):
            key = np.argsort(i * n + j, kind="stable")
            i, j, dr = i[key], j[key], dr[key]
        distance = np.sqrt(dr[:, 0] ** 2 + dr[:, 1] ** 2 + dr[:, 2] ** 2)  # as the kernel
    return (i, j, distance, dr) if return_vectors else (i, j, distance)


# ---------------------------------------------------------------------------
# Dataset level
# ---------------------------------------------------------------------------

# Normal used for coincident centres (d = 0), where the direction is undefined.
COINCIDENT_NORMAL = (0.0, 0.0, 1.0)


def _neighbour_pool(ds: xr.Dataset, among) -> xr.Dataset | None:
    """The Dataset whose particles are the neighbours, on ``ds``'s frames (None: ``ds``)."""
    from granxr.analysis.select import parent_of

    if isinstance(among, str):
        if among == "selection":
            return None
        if among != "all":
            raise ValueError(f"among must be 'all', 'selection' or a Dataset, got {among!r}")
        pool = parent_of(ds)
    elif isinstance(among, xr.Dataset):
        pool = among
    else:
        raise TypeError(
            f"among must be 'all', 'selection' or a Dataset, not {type(among).__name__}"
        )
    if pool is ds:
        return None
    if "frame" in ds.coords and "frame" in pool.dims:
        want = ds["frame"].values
        if "frame" not in pool.indexes or not np.isin(want, pool["frame"].values).all():
            raise ValueError(
                f"among: the neighbour Dataset has frames {pool['frame'].values.tolist()}, "
                f"not all of this Dataset's frames {np.atleast_1d(want).tolist()}"
            )
        if "frame" not in ds.dims or not np.array_equal(pool["frame"].values, want):
            pool = pool.sel(frame=want)
    elif ("frame" in ds.dims) != ("frame" in pool.dims):
        raise ValueError(
            "among: the neighbour Dataset and this Dataset must both have frames "
            "(or both be one frame)"
        )
    if not np.isin(ds["particle"].values, pool["particle"].values).all():
        raise ValueError(
            "among: the neighbour Dataset lacks some of this Dataset's particles "
            "(give the Dataset the selection was made from)"
        )
    return pool


def _selected_ids(ds: xr.Dataset) -> list[np.ndarray]:
    """Ids of the particles present in ``ds``, per frame (one array for a single frame)."""
    present = np.asarray(ds["x"].notnull().values)
    if "id" in ds and "particle" in ds["id"].dims:
        ids = np.asarray(ds["id"].values)
    else:
        ids = np.broadcast_to(ds["particle"].values, present.shape)
    present = np.atleast_2d(present)
    ids = np.atleast_2d(ids)
    return [ids[k][present[k]] for k in range(present.shape[0])]


def _restrict_contacts(c: xr.Dataset, ds: xr.Dataset) -> xr.Dataset:
    """Contacts of ``c`` (found among a larger set) with at least one end present in ``ds``."""
    import pandas as pd

    chosen = _selected_ids(ds)
    labels = np.atleast_1d(ds["frame"].values) if "frame" in ds.coords else np.arange(1)
    step_of = pd.Index(labels).get_indexer(c["frame"].values)
    keep = np.zeros(c.sizes["contact"], dtype=bool)
    i, j = c["i"].values, c["j"].values
    for k, ids in enumerate(chosen):
        rows = np.flatnonzero(step_of == k)
        keep[rows] = np.isin(i[rows], ids) | np.isin(j[rows], ids)
    out = c.isel(contact=np.flatnonzero(keep))
    counts = np.bincount(step_of[keep], minlength=c.sizes["step"]).astype(np.int64)
    out["ncontacts"] = ("step", counts, dict(c["ncontacts"].attrs))
    return out


def _is_dask(var) -> bool:
    return var.chunks is not None  # a DataArray or a Variable


def _search_cutoff(radius: np.ndarray | None, cutoff: float | None, skin: float) -> float:
    if cutoff is not None:
        return float(cutoff)
    if radius is None or radius.size == 0:
        return 0.0
    return float(2.0 * np.max(radius) + skin)


def _frame_search(
    x,
    y,
    z,
    radius,
    lo,
    hi,
    tilt,
    boundary,
    cutoff,
    skin,
    backend,
    *,
    vectors: bool,
    sort: bool = True,
):
    """One frame's pair search: present rows, and pairs (row positions) meeting the criterion."""
    pts = np.stack([np.asarray(x, float), np.asarray(y, float), np.asarray(z, float)], axis=-1)
    present = np.all(np.isfinite(pts), axis=1)
    if radius is not None:
        radius = np.asarray(radius, float)
        present &= np.isfinite(radius)
    rows = np.flatnonzero(present)
    pts = pts[rows]
    rad = radius[rows] if radius is not None else None
    box = None
    if lo is not None and hi is not None:
        box = SimulationBox.from_lohi(
            np.asarray(lo, float),
            np.asarray(hi, float),
            None if tilt is None else np.asarray(tilt, float),
            periodic_flags(boundary),
        )
    search = _search_cutoff(rad, cutoff, skin)
    # radius criterion (touching within the skin) is tested inside the search
    touch = None if cutoff is not None or rad is None else rad + 0.5 * skin
    found = find_pairs(
        pts, box, search, backend=backend, return_vectors=vectors, radii=touch, sort=sort
    )
    a, b, dist = found[:3]
    vec = found[3] if vectors else None
    overlap = None if rad is None else rad[a] + rad[b] - dist
    if touch is not None:
        keep = overlap > -skin  # d^2 < R^2 and d < R can differ in the last bit
        if not keep.all():
            a, b, dist, overlap = a[keep], b[keep], dist[keep], overlap[keep]
            vec = None if vec is None else vec[keep]
    return pts, rows, box, a, b, dist, vec, overlap


def _frame_pairs(x, y, z, radius, ids, lo, hi, tilt, boundary, cutoff, skin, backend):
    """Contacts of one frame as plain arrays (row filters, pair search, overlap test)."""
    pts, rows, box, a, b, dist, vec, overlap = _frame_search(
        x, y, z, radius, lo, hi, tilt, boundary, cutoff, skin, backend, vectors=True
    )
    with np.errstate(invalid="ignore", divide="ignore"):
        normal = vec / dist[:, None]
    coincident = dist == 0
    if coincident.any():
        normal[coincident] = COINCIDENT_NORMAL
    # a pair is periodic when its shortest image is not the plain difference of centres
    if box is not None and any(box.periodic) and len(a):
        shift = vec - (pts[b] - pts[a])
        tol = 1e-9 * max(float(np.abs(pts).max()), 1.0)
        periodic = np.einsum("ij,ij->i", shift, shift) > tol * tol
    else:
        periodic = np.zeros(len(a), dtype=bool)
    row_ids = np.asarray(ids)[rows]
    i_id, j_id = row_ids[a], row_ids[b]
    swap = i_id > j_id  # ids need not be in row order (align="row")
    if swap.any():
        i_id, j_id = np.where(swap, j_id, i_id), np.where(swap, i_id, j_id)
        normal[swap] *= -1.0
        key = np.lexsort([j_id, i_id])
        i_id, j_id, dist, normal, periodic = (v[key] for v in (i_id, j_id, dist, normal, periodic))
        overlap = None if overlap is None else overlap[key]
    return {
        "i": i_id.astype(np.int64),
        "j": j_id.astype(np.int64),
        "distance": dist,
        "overlap": overlap,
        "normal": normal,
        "periodic": periodic.astype(np.int64),
    }


def _frame_args(ds: xr.Dataset, k: int | None, need_radius: bool):
    """Per-frame inputs of :func:`_frame_pairs` (numpy, or dask slices when chunked)."""

    def get(name):
        if name not in ds.variables:
            return None
        var = ds.variables[name]  # a Variable: no DataArray built per frame and name
        if k is not None and "frame" in var.dims:
            var = var.isel(frame=k)
        return var.data if _is_dask(var) else var.values

    ids = get("id") if "id" in ds and "particle" in ds["id"].dims else ds["particle"].values
    radius = get("radius") if need_radius else None
    return (
        get("x"),
        get("y"),
        get("z"),
        radius,
        ids,
        get("box_lo"),
        get("box_hi"),
        get("box_tilt"),
    )


def _check_inputs(ds: xr.Dataset, cutoff: float | None, skin: float) -> bool:
    require_variables(ds, ["x", "y", "z"], "neighbour search")
    if cutoff is None:
        require_variables(ds, ["radius"], "contacts", hint="or give an explicit cutoff=")
    if not skin >= 0:
        raise ValueError(f"skin must be >= 0, got {skin!r}")
    return "radius" in ds


def contacts(
    ds: xr.Dataset,
    *,
    cutoff: float | None = None,
    skin: float = 0.0,
    backend: Literal["auto", "numba", "numpy"] = "auto",
    progress: bool | None = None,
    among: xr.Dataset | Literal["all", "selection"] = "all",
    body: str | None = None,
) -> xr.Dataset:
    """Particle pairs in contact, every frame: the contacts Dataset (see the docs' data model).

    Parameters
    ----------
    ds : xarray.Dataset
        Particles Dataset with ``x``, ``y``, ``z`` and (unless ``cutoff`` is
        given) ``radius``; box and ``attrs["boundary"]`` give periodicity and
        tilt. numpy- or dask-backed (dask: frames are searched as parallel
        tasks on the current scheduler, e.g. a ``dask.distributed`` client).
    cutoff : float, optional
        Centre distance criterion: pairs with ``distance < cutoff``. Default:
        pairs that touch, ``overlap = r_i + r_j - distance > 0``.
    skin : float
        With the radius criterion, also keep pairs with ``overlap > -skin``
        (near contacts; ``skin=0`` keeps touching pairs only, so exactly
        touching spheres with ``overlap == 0`` are *not* contacts).
    backend : {'auto', 'numba', 'numpy'}
        Pair-search kernel; see :func:`find_pairs`.
    progress : bool, optional
        Progress bar over frames (numpy-backed input; default: the global option).
    among : {'all', 'selection'} or xarray.Dataset
        Which particles count as neighbours. ``'all'`` (default): all particles
        of the Dataset ``ds`` was selected from by
        :func:`granxr.analysis.select.select` (``ds`` itself when it is not a
        selection), so a selection keeps its contacts with particles outside
        it. ``'selection'``: only the particles present in ``ds``. A Dataset:
        its particles (it must hold ``ds``'s frames and particle ids). Only
        pairs with at least one particle present in ``ds`` are returned.
    body : str, optional
        A per-particle integer variable naming the rigid body (clump) each sphere
        belongs to, e.g. ``"mol"`` (LIGGGHTS ``fix multisphere`` writes the body id
        there). Pairs of two spheres of the same body (equal ids > 0) are left out:
        they overlap by construction and are no contacts. Spheres with id 0 (or the
        fill value) belong to no body.

    Returns
    -------
    xarray.Dataset
        Dimension ``contact`` (each pair once per frame, ``i < j``, sorted by
        frame then ``(i, j)``); coordinates ``frame(contact)`` and
        ``timestep(contact)``; ``i``, ``j`` (particle ids), ``distance``,
        ``overlap`` (when radii are known), ``normal(contact, spatial)`` (unit
        vector from i to j over the shortest periodic image; ``(0, 0, 1)`` for
        coincident centres), ``periodic`` (1 when the pair spans a periodic
        face); ``ncontacts(step)`` per frame.

    Examples
    --------
    >>> from granxr.testing import make_trajectory
    >>> ds = make_trajectory(n_particles=300, n_frames=2, seed=0, boundary="pp pp ff")
    >>> c = contacts(ds)
    >>> c.sizes["contact"] == int(c.ncontacts.sum()), bool((c.overlap > 0).all())
    (True, True)
    >>> bool((c.i < c.j).all())
    True

    Spheres of one clump (same ``mol``) are not in contact with each other:

    >>> ds["mol"] = ds["particle"] // 2 + 1  # bodies of two particles: ids 0-1, 2-3, ...
    >>> cb = contacts(ds, body="mol")
    >>> bool(((cb.i // 2) != (cb.j // 2)).all()), cb.sizes["contact"] <= c.sizes["contact"]
    (True, True)
    """
    from granxr.options import progress_enabled

    if body is not None:
        _check_body(ds, body)
        found = contacts(
            ds, cutoff=cutoff, skin=skin, backend=backend, progress=progress, among=among
        )
        return _drop_intra_body(found, ds, body)
    pool = _neighbour_pool(ds, among)
    if pool is not None:
        _check_inputs(ds, cutoff, skin)
        found = contacts(
            pool, cutoff=cutoff, skin=skin, backend=backend, progress=progress, among="selection"
        )
        return _restrict_contacts(found, ds)
    has_radius = _check_inputs(ds, cutoff, skin)
    boundary = ds.attrs.get("boundary")
    frames = list(range(ds.sizes["frame"])) if "frame" in ds.dims else [None]
    args = [_frame_args(ds, k, has_radius) for k in frames]
    lazy = any(_is_dask(ds.variables[c]) for c in ("x", "y", "z"))
    common = (boundary, cutoff, skin, backend)
    if lazy:
        import dask

        tasks = [dask.delayed(_frame_pairs)(*a, *common) for a in args]
        results = list(dask.compute(*tasks))
    else:
        if progress_enabled(progress) and len(args) > 1:
            from tqdm.auto import tqdm

            args = tqdm(args, desc="contacts", unit="frame")
        results = [_frame_pairs(*a, *common) for a in args]
    return _assemble(ds, frames, results, has_radius, cutoff, skin)


def _check_body(ds: xr.Dataset, body: str) -> None:
    if not isinstance(body, str):
        raise TypeError(f"body must be the name of a per-particle variable, got {body!r}")
    require_variables(
        ds, [body], "clump-aware contacts", hint="write the 'mol' column in the particle dump"
    )
    if "particle" not in ds[body].dims:
        raise ValueError(
            f"body: {body!r} must be a per-particle variable, has dims {ds[body].dims}"
        )


def _body_lookup(ds: xr.Dataset, body: str):
    """Per frame, sorted particle ids and their body ids (0 for none or missing)."""
    frames = ds.sizes["frame"] if "frame" in ds.dims else None
    ids = ds["id"] if "id" in ds and "particle" in ds["id"].dims else ds["particle"]
    shape_like = ds["x"].reset_coords(drop=True)
    values = np.asarray(
        ds[body]
        .reset_coords(drop=True)
        .broadcast_like(shape_like)
        .transpose(*shape_like.dims)
        .values
    )
    fill = ds[body].encoding.get("_FillValue", ds[body].attrs.get("_FillValue"))
    with np.errstate(invalid="ignore"):
        bad = ~np.isfinite(values.astype(float))
        if fill is not None:
            bad |= values == fill
        values = np.where(bad, 0, values).astype(np.int64)
    ids_v = np.asarray(
        ids.reset_coords(drop=True).broadcast_like(shape_like).transpose(*shape_like.dims).values
    )
    out = []
    for k in range(frames or 1):
        i_k = ids_v[k] if frames is not None else ids_v
        b_k = values[k] if frames is not None else values
        order = np.argsort(i_k, kind="stable")
        out.append((np.asarray(i_k)[order], b_k[order]))
    return out


def _bodies_of(lookup, frame_pos, i):
    """Body id of particles ``i`` (one per contact) in frames ``frame_pos``."""
    out = np.zeros(len(i), dtype=np.int64)
    for k, (ids, bodies) in enumerate(lookup):
        rows = np.flatnonzero(frame_pos == k)
        if rows.size and ids.size:
            at = np.clip(np.searchsorted(ids, i[rows]), 0, ids.size - 1)
            out[rows] = np.where(ids[at] == i[rows], bodies[at], 0)
    return out


def _contact_frame_positions(c: xr.Dataset, ds: xr.Dataset) -> np.ndarray:
    import pandas as pd

    labels = np.atleast_1d(ds["frame"].values) if "frame" in ds.coords else np.arange(1)
    return pd.Index(labels).get_indexer(c["frame"].values)


def _drop_intra_body(c: xr.Dataset, ds: xr.Dataset, body: str) -> xr.Dataset:
    """The contacts of ``c`` between different bodies (or spheres of no body)."""
    lookup = _body_lookup(ds, body)
    pos = _contact_frame_positions(c, ds)
    bi = _bodies_of(lookup, pos, c["i"].values)
    bj = _bodies_of(lookup, pos, c["j"].values)
    keep = (bi == 0) | (bi != bj)
    out = c.isel(contact=np.flatnonzero(keep))
    out["ncontacts"] = (
        "step",
        np.bincount(pos[keep], minlength=c.sizes["step"]).astype(np.int64),
        dict(c["ncontacts"].attrs),
    )
    out.attrs["body"] = body
    return out


def _assemble(ds, frames, results, has_radius, cutoff, skin) -> xr.Dataset:
    counts = np.array([len(r["i"]) for r in results], dtype=np.int64)
    frame_values = ds["frame"].values if "frame" in ds.coords else np.arange(len(frames))
    if "frame" not in ds.dims:
        frame_values = np.atleast_1d(frame_values if "frame" in ds.coords else 0)
    steps = (
        np.atleast_1d(ds["timestep"].values)
        if "timestep" in ds.coords
        else np.asarray(frame_values)
    )

    def cat(name, shape_tail=()):
        parts = [r[name] for r in results]
        if not parts:
            return np.empty((0, *shape_tail))
        return np.concatenate(parts)

    length_units = ds["x"].attrs.get("units", "m")
    data = {
        "i": (
            "contact",
            cat("i").astype(np.int64),
            {"long_name": "id of the first particle (i < j)"},
        ),
        "j": ("contact", cat("j").astype(np.int64), {"long_name": "id of the second particle"}),
        "distance": (
            "contact",
            cat("distance"),
            {"units": length_units, "long_name": "centre distance (shortest image)"},
        ),
        "normal": (
            ("contact", "spatial"),
            cat("normal", (3,)).reshape(-1, 3),
            {"units": "1", "long_name": "unit normal from i to j"},
        ),
        "periodic": (
            "contact",
            cat("periodic").astype(np.int64),
            {"units": "1", "long_name": "1 if the pair spans a periodic boundary"},
        ),
        "ncontacts": ("step", counts, {"long_name": "contacts per frame"}),
    }
    if has_radius:
        data["overlap"] = (
            "contact",
            cat("overlap"),
            {"units": length_units, "long_name": "overlap r_i + r_j - distance"},
        )
    coords = {
        "frame": ("contact", np.repeat(np.asarray(frame_values), counts)),
        "timestep": ("contact", np.repeat(steps, counts)),
        "step": ("step", steps),
        "spatial": ("spatial", np.array(["x", "y", "z"])),
    }
    criterion = f"distance < {cutoff!r}" if cutoff is not None else f"overlap > {-skin!r}"
    attrs = {
        "contact_kind": "pair",
        "criterion": criterion,
        "source": str(ds.attrs.get("source", "")),
        "format": "granxr-contacts",
        "frames": np.asarray(frame_values, dtype=np.int64),
    }
    return xr.Dataset(data, coords=coords, attrs=attrs)


def overlaps(
    ds: xr.Dataset,
    *,
    skin: float = 0.0,
    backend: Literal["auto", "numba", "numpy"] = "auto",
    progress: bool | None = None,
    among: xr.Dataset | Literal["all", "selection"] = "all",
    body: str | None = None,
) -> xr.DataArray:
    """Overlap ``r_i + r_j - d`` of every touching pair (the seed's overlap histogram).

    Parameters
    ----------
    ds : xarray.Dataset
        Particles Dataset with radii.
    skin, backend, progress, among, body
        As in :func:`contacts` (on a selection, pairs with a particle outside it
        count; ``body="mol"`` leaves out pairs inside one clump). Overlaps use the
        radius criterion; for a distance cutoff call ``contacts(cutoff=...)``.

    Returns
    -------
    xarray.DataArray
        Dimension ``contact`` with coordinates ``frame``, ``timestep``, ``i``, ``j``.

    Examples
    --------
    >>> from granxr.testing import make_trajectory
    >>> ov = overlaps(make_trajectory(n_particles=200, n_frames=1, seed=3))
    >>> ov.name, bool((ov > 0).all())
    ('overlap', True)
    """
    c = contacts(ds, skin=skin, backend=backend, progress=progress, among=among, body=body)
    v = c.variables
    attrs = dict(v["overlap"].attrs)
    attrs["frames"] = c.attrs["frames"]  # the trajectory's frames, for count_per_frame
    coords = {k: v[k] for k in ("frame", "timestep", "i", "j")}
    return xr.DataArray(
        v["overlap"].data, dims=("contact",), coords=coords, name="overlap", attrs=attrs
    )


def _coordination_block(x, y, z, radius, lo, hi, tilt, *, boundary, cutoff, skin, backend):
    """Contacts per particle for a block of frames (leading axes) -> same shape, NaN if absent."""
    shape = np.shape(x)
    n = shape[-1]
    nframes = int(np.prod(shape[:-1]))
    flat = [
        None if v is None else np.asarray(v).reshape(nframes, np.shape(v)[-1])
        for v in (x, y, z, radius, lo, hi, tilt)
    ]
    out = np.full((nframes, n), np.nan)
    for f in range(nframes):
        xf, yf, zf, rf, lof, hif, tf = (None if v is None else v[f] for v in flat)
        _, rows, _, a, b, _, _, _ = _frame_search(
            xf, yf, zf, rf, lof, hif, tf, boundary, cutoff, skin, backend, vectors=False, sort=False
        )
        counts = np.zeros(n)
        counts[rows] = np.bincount(a, minlength=len(rows)) + np.bincount(b, minlength=len(rows))
        present = np.zeros(n, dtype=bool)
        present[rows] = True
        out[f] = np.where(present, counts, np.nan)
    return out.reshape(shape)


def coordination(
    ds: xr.Dataset,
    *,
    cutoff: float | None = None,
    skin: float = 0.0,
    backend: Literal["auto", "numba", "numpy"] = "auto",
    among: xr.Dataset | Literal["all", "selection"] = "all",
    body: str | None = None,
) -> xr.DataArray:
    """Number of contacts of each particle in each frame.

    On a selection (:func:`granxr.analysis.select.select`) the contacts of the
    selected particles with *all* particles are counted (``among="all"``),
    so ``ds.gran.select(region).coordination()`` is the true coordination
    number of the particles in the region; ``among="selection"`` counts only
    contacts inside the selection.

    Parameters
    ----------
    ds : xarray.Dataset
        Particles Dataset (numpy- or dask-backed).
    cutoff, skin, backend
        Contact criterion and kernel, as in :func:`contacts`.
    among : {'all', 'selection'} or xarray.Dataset
        Which particles count as neighbours, as in :func:`contacts`: ``'all'``
        (the Dataset ``ds`` was selected from, or ``ds`` itself),
        ``'selection'`` (the particles present in ``ds``) or a Dataset holding
        ``ds``'s frames and particle ids.
    body : str, optional
        Per-particle body (clump) id variable, e.g. ``"mol"``: contacts between
        spheres of one body are not counted (see :func:`contacts`); computed from
        :func:`contacts` (not lazy). Per body: :func:`body_coordination`.

    Returns
    -------
    xarray.DataArray
        ``(frame, particle)`` float: the count, NaN where the particle is
        absent (so ``.mean("particle")`` is the mean coordination number).
        Lazy on dask: one task per frame chunk.

    Examples
    --------
    >>> from granxr.testing import make_trajectory
    >>> ds = make_trajectory(n_particles=200, n_frames=2, seed=0)
    >>> z = coordination(ds)
    >>> z.dims, bool(z.sum() == 2 * contacts(ds).sizes["contact"])
    (('frame', 'particle'), True)

    A selection keeps the contacts of its particles with those outside it:

    >>> from granxr.analysis.select import select
    >>> low = select(ds, "z < 5e-3")
    >>> zl = coordination(low)
    >>> bool((zl.fillna(-1) == z.where(low.x.notnull()).fillna(-1)).all())
    True
    >>> bool((coordination(low, among="selection").fillna(-1) <= zl.fillna(-1)).all())
    True
    """
    if body is not None:
        c = contacts(ds, cutoff=cutoff, skin=skin, backend=backend, among=among, body=body)
        return _count_from_contacts(c, ds)
    pool = _neighbour_pool(ds, among)
    if pool is not None:
        _check_inputs(ds, cutoff, skin)
        full = coordination(pool, cutoff=cutoff, skin=skin, backend=backend, among="selection")
        full = full.reset_coords(drop=True).sel(particle=ds["particle"].values)
        present = ds["x"].notnull().reset_coords(drop=True)
        out = full.where(present).transpose(*ds["x"].dims)
        out = out.assign_coords({k: v for k, v in ds["x"].coords.items() if k not in out.coords})
        out.attrs = dict(full.attrs)
        return out.rename("coordination")
    has_radius = _check_inputs(ds, cutoff, skin)
    names = ["x", "y", "z", "radius", "box_lo", "box_hi", "box_tilt"]
    core = {
        "x": ["particle"],
        "y": ["particle"],
        "z": ["particle"],
        "radius": ["particle"],
        "box_lo": ["spatial"],
        "box_hi": ["spatial"],
        "box_tilt": ["tilt"],
    }
    use = [n for n in names if n in ds and (n != "radius" or has_radius)]
    boundary = ds.attrs.get("boundary")  # not ds itself: the task must not carry the Dataset

    def block(*arrays):
        given = dict(zip(use, arrays, strict=True))
        return _coordination_block(
            *(given.get(n) for n in names),
            boundary=boundary,
            cutoff=cutoff,
            skin=skin,
            backend=backend,
        )

    if not any(_is_dask(ds.variables[n]) for n in use):  # numpy: no apply_ufunc machinery
        lead = [d for d in ds["x"].dims if d != "particle"]
        arrays = [
            ds.variables[n]
            .transpose(*[d for d in lead if d in ds.variables[n].dims], *core[n])
            .values
            for n in use
        ]
        for k, n in enumerate(use):  # broadcast per-frame inputs over the leading dims
            missing = [d for d in lead if d not in ds.variables[n].dims]
            if missing:
                arrays[k] = np.broadcast_to(
                    arrays[k], (*[ds.sizes[d] for d in lead], *arrays[k].shape[-1:])
                )
        values = block(*arrays)
        coords = {k: c for k, c in ds["x"].coords.items()}
        return xr.DataArray(
            values,
            dims=(*lead, "particle"),
            coords=coords,
            name="coordination",
            attrs={"units": "1", "long_name": "contacts per particle"},
        ).transpose(*ds["x"].dims)
    inputs = [ds[n] for n in use]
    chunked = [v for v in inputs if _is_dask(v) and "frame" in v.dims]
    if chunked:  # one task per frame chunk of x: every input gets the same frame chunks
        frame_chunks = chunked[0].chunksizes["frame"]
        inputs = [
            v.chunk({d: (frame_chunks if d == "frame" else -1) for d in v.dims}) for v in inputs
        ]
    out = xr.apply_ufunc(
        block,
        *inputs,
        input_core_dims=[core[n] for n in use],
        output_core_dims=[["particle"]],
        dask="parallelized",
        output_dtypes=[np.float64],
        dask_gufunc_kwargs={"allow_rechunk": False},
    )
    out = out.transpose(*ds["x"].dims).rename("coordination")
    out.attrs = {"units": "1", "long_name": "contacts per particle"}
    return out


def _count_from_contacts(c: xr.Dataset, ds: xr.Dataset) -> xr.DataArray:
    """Contacts per particle from a contacts Dataset of ``ds`` (NaN where absent)."""
    pos = _contact_frame_positions(c, ds)
    particles = ds["particle"].values
    nf = ds.sizes["frame"] if "frame" in ds.dims else 1
    counts = np.zeros((nf, particles.size))
    if "id" in ds and "particle" in ds["id"].dims:  # align="row": ids per row
        lookup = _body_lookup(ds.assign(_row=ds["id"] * 0 + np.arange(particles.size)), "_row")
        for end in ("i", "j"):
            rows = _bodies_of(lookup, pos, c[end].values)
            np.add.at(counts, (pos, rows), 1)
    else:
        for end in ("i", "j"):
            np.add.at(counts, (pos, np.searchsorted(particles, c[end].values)), 1)
    present = np.asarray(ds["x"].notnull().values).reshape(nf, particles.size)
    counts = np.where(present, counts, np.nan)
    dims = ds["x"].dims
    out = xr.DataArray(
        counts.reshape(ds["x"].shape),
        dims=dims,
        coords={k: v for k, v in ds["x"].coords.items()},
        name="coordination",
    )
    out.attrs = {"units": "1", "long_name": "contacts per particle"}
    if "body" in c.attrs:
        out.attrs["body"] = c.attrs["body"]
    return out


def body_coordination(
    ds: xr.Dataset,
    *,
    body: str = "mol",
    cutoff: float | None = None,
    skin: float = 0.0,
    backend: Literal["auto", "numba", "numpy"] = "auto",
) -> xr.DataArray:
    """Number of other bodies (clumps, or single spheres) each body touches, per frame.

    Parameters
    ----------
    ds : xarray.Dataset
        Particles Dataset with radii and the per-sphere body id ``body``.
    body : str
        The body id variable (``"mol"``: what ``fix multisphere`` writes). Spheres
        with id 0 belong to no body; they count as neighbours but get no row.
    cutoff, skin, backend
        Contact criterion and kernel, as in :func:`contacts`.

    Returns
    -------
    xarray.DataArray
        ``(frame, body)`` float: how many distinct bodies or free spheres touch
        the body, NaN where the body has no sphere in the frame. Coordinate
        ``body``: the body ids (> 0) found in ``ds``, sorted.

    Examples
    --------
    >>> from granxr.testing import make_trajectory
    >>> ds = make_trajectory(n_particles=200, n_frames=2, seed=0)
    >>> ds["mol"] = ds["particle"] // 2 + 1
    >>> zb = body_coordination(ds)
    >>> zb.dims, zb.body.values.tolist() == sorted(set(ds.mol.values.tolist()))
    (('frame', 'body'), True)
    >>> bool((zb <= 2 * coordination(ds, body="mol").max()).all())
    True
    """
    _check_body(ds, body)
    c = contacts(ds, cutoff=cutoff, skin=skin, backend=backend, body=body)
    lookup = _body_lookup(ds, body)
    pos = _contact_frame_positions(c, ds)
    i, j = c["i"].values, c["j"].values
    bi, bj = _bodies_of(lookup, pos, i), _bodies_of(lookup, pos, j)
    # a neighbour is a body (its id) or a free sphere (minus its particle id)
    ni, nj = np.where(bi > 0, bi, -i), np.where(bj > 0, bj, -j)
    bodies = np.unique(np.concatenate([b[b > 0] for _, b in lookup] or [np.zeros(0, int)]))
    nf = len(lookup)
    # distinct (frame, body, neighbour) triples over both ends of every contact
    both = np.concatenate([np.stack([pos, bi, nj]), np.stack([pos, bj, ni])], axis=1)
    both = np.unique(both[:, both[1] > 0], axis=1)
    counts = np.zeros((nf, bodies.size))
    np.add.at(counts, (both[0], np.searchsorted(bodies, both[1])), 1)
    present = np.zeros((nf, bodies.size), dtype=bool)
    for k, (_, b) in enumerate(lookup):
        present[k, np.searchsorted(bodies, np.unique(b[b > 0]))] = True
    counts = np.where(present, counts, np.nan)
    coords = {"body": ("body", bodies)}
    dims = ("frame", "body") if "frame" in ds.dims else ("body",)
    if "frame" in ds.dims:
        coords["frame"] = ds["frame"].values
        if "timestep" in ds.coords:
            coords["timestep"] = ("frame", np.asarray(ds["timestep"].values))
    data = counts if "frame" in ds.dims else counts[0]
    return xr.DataArray(
        data,
        dims=dims,
        coords=coords,
        name="body_coordination",
        attrs={"units": "1", "long_name": "bodies touching the body", "body": body},
    )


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


def count_per_frame(contacts: xr.Dataset | xr.DataArray, frames=None) -> xr.DataArray:
    """Contacts per frame on the trajectory's ``frame`` dimension, frames without any included.

    ``contacts.groupby("frame")`` only has the frames that have contacts;
    this count has every frame of the trajectory, with 0 where there are
    none, so it aligns with per-particle results such as
    ``coordination().mean("particle")``.

    Parameters
    ----------
    contacts : xarray.Dataset or xarray.DataArray
        A contact result with a ``frame(contact)`` coordinate:
        :func:`contacts`, :func:`overlaps`, :func:`wall_contacts`, or a
        contacts Dataset from :func:`granxr.open_contacts` (its ``step``
        dimension has every frame), or a selection of their rows.
    frames : xarray.Dataset or array-like, optional
        The frames to count on: a particles Dataset (its ``frame`` coordinate
        and ``timestep``) or the frame labels. Default: the frames recorded in
        ``contacts.attrs["frames"]`` (analysis results), else ``0 ..
        len(step) - 1`` for a contacts Dataset read from a file.

    Returns
    -------
    xarray.DataArray
        ``ncontacts(frame)``, int64.

    Examples
    --------
    >>> from granxr.testing import make_trajectory
    >>> ds = make_trajectory(n_particles=200, n_frames=3, seed=0)
    >>> ov = overlaps(ds)
    >>> few = ov.where(ov.frame != 1, drop=True)  # as if frame 1 had no contacts
    >>> count_per_frame(few, ds).values.tolist() == [int((ov.frame == 0).sum()), 0,
    ...                                               int((ov.frame == 2).sum())]
    True
    >>> sorted(int(k) for k in few.groupby("frame").groups)  # groupby drops the empty frame
    [0, 2]
    """
    import pandas as pd

    if "frame" not in contacts.coords or contacts["frame"].dims != ("contact",):
        raise ValueError(
            "count_per_frame needs a contact result with a frame(contact) "
            "coordinate (contacts, overlaps, wall_contacts, open_contacts)"
        )
    timestep = None
    if isinstance(frames, xr.Dataset):
        labels = np.atleast_1d(frames["frame"].values)
        if "timestep" in frames.coords:
            timestep = np.atleast_1d(frames["timestep"].values)
    elif frames is not None:
        labels = np.atleast_1d(np.asarray(frames))
    elif "frames" in contacts.attrs:
        labels = np.atleast_1d(np.asarray(contacts.attrs["frames"]))
    elif "step" in contacts.dims:
        labels = np.arange(contacts.sizes["step"])
    else:
        raise ValueError(
            "count_per_frame: give frames= (the particles Dataset or its frame "
            "labels); this contact result does not record its frames"
        )
    if (
        timestep is None
        and "step" in contacts.coords
        and contacts.sizes.get("step", -1) == len(labels)
    ):
        timestep = contacts["step"].values
    where = pd.Index(labels).get_indexer(np.asarray(contacts["frame"].values))
    if (where < 0).any():
        raise ValueError(
            "count_per_frame: the contacts have frames "
            f"{sorted(set(contacts['frame'].values.tolist()) - set(labels.tolist()))}"
            " that are not among frames="
        )
    counts = np.bincount(where, minlength=len(labels)).astype(np.int64)
    coords = {"frame": labels}
    if timestep is not None:
        coords["timestep"] = ("frame", timestep)
    return xr.DataArray(
        counts,
        dims="frame",
        coords=coords,
        name="ncontacts",
        attrs={"units": "1", "long_name": "contacts per frame"},
    )
