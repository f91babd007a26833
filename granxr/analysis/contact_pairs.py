"""Particle–particle contacts of a Dataset, every frame: :func:`contacts` and :func:`overlaps`.

The per-frame search (present rows, box, radius criterion) behind them is shared with
:mod:`granxr.analysis.coordination_numbers`. Public home: :mod:`granxr.analysis.neighbors`.

Examples
--------
>>> from granxr.testing import make_trajectory
>>> c = contacts(make_trajectory(n_particles=200, n_frames=2, seed=1))
>>> c.sizes["contact"] == int(c.ncontacts.sum())
True
"""

from __future__ import annotations

from typing import Literal, NamedTuple

import numpy as np
import xarray as xr

from granxr.analysis import _cells, _pairs_c
from granxr.analysis._bodies import _check_body, _drop_intra_body
from granxr.analysis._frames import require_variables
from granxr.analysis.geometry import SimulationBox, periodic_flags
from granxr.analysis.pair_search import find_pairs

__all__ = ["contacts", "overlaps"]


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
    # (frame, particle) whatever the Dataset's dimension order (``ds.transpose(...)``)
    order = [d for d in ("frame", "particle") if d in ds["x"].dims]
    present = np.asarray(ds["x"].notnull().transpose(*order).values)
    if "id" in ds and "particle" in ds["id"].dims:
        ids = np.asarray(ds["id"].transpose(*[d for d in order if d in ds["id"].dims]).values)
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
    """Whether a Variable (or DataArray) holds a dask array (``.chunks`` set)."""
    if type(getattr(var, "_data", None)) is np.ndarray:  # the usual case, without the
        return False  # runtime protocol check behind .chunks (~30 us a call)
    return var.chunks is not None


def _var(dims, values, attrs=None) -> xr.Variable:
    """An output Variable of a numpy array on xarray's fast path (no dask.array import, no
    checks for masked, object or datetime arrays: ours are plain numeric or string arrays)."""
    return xr.Variable(dims, np.asarray(values), attrs, fastpath=True)


def _search_cutoff(radius: np.ndarray | None, cutoff: float | None, skin: float) -> float:
    if cutoff is not None:
        return float(cutoff)
    if radius is None or radius.size == 0:
        return 0.0
    return float(2.0 * np.max(radius) + skin)


class _FrameSearch(NamedTuple):
    """One frame's pairs (row positions ``a < b`` into the present rows ``rows``)."""

    pts: np.ndarray  # present points (N, 3); this thread's buffer until its next search
    rows: np.ndarray  # their rows in the frame
    box: SimulationBox | None
    a: np.ndarray
    b: np.ndarray
    dist: np.ndarray
    normal: np.ndarray | None  # unit normals (with ``vectors``)
    overlap: np.ndarray | None  # r_a + r_b - dist (with radii)
    periodic: np.ndarray | None  # int64, 1 where the pair spans a periodic face (with vectors)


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
) -> _FrameSearch:
    """One frame's pair search: present rows, and pairs (row positions) meeting the criterion.

    With ``vectors``, the pairs' unit normals and periodic flags too. The per-pair rows
    (overlap, flags, normals) come from one threaded C pass (``_pairs_c.contact_rows``) or,
    with ``backend="numpy"``, from :func:`_contact_rows_numpy`: the same values.
    """
    x, y, z = (np.asarray(v, float) for v in (x, y, z))
    present = np.isfinite(x) & np.isfinite(y) & np.isfinite(z)
    if radius is not None:
        radius = np.asarray(radius, float)
        present &= np.isfinite(radius)
    # column by column: ~7x faster than np.stack at 100k points; into this thread's buffer
    # (fresh pages cost a fault each): the points live only during this frame's search
    pts = _cells._scratch("frame_points", len(x), 3)
    pts[:, 0], pts[:, 1], pts[:, 2] = x, y, z
    rad = radius
    if present.all():  # the usual frame: no copies of the points and radii
        rows = np.arange(len(present))
    else:
        rows = np.flatnonzero(present)
        pts = np.take(pts, rows, axis=0)
        rad = np.take(radius, rows) if radius is not None else None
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
    tol = _periodic_tol(pts, box)
    if _cells.uses_c(backend):
        threads = _cells.c_threads(len(a))
        overlap, periodic = _pairs_c.contact_rows(a, b, dist, vec, rad, pts, tol, threads)
    else:
        overlap, periodic = _contact_rows_numpy(a, b, dist, vec, rad, pts, box, tol)
    if touch is not None:
        keep = overlap > -skin  # d^2 < R^2 and d < R can differ in the last bit
        if not keep.all():
            a, b, dist, overlap = a[keep], b[keep], dist[keep], overlap[keep]
            vec = None if vec is None else vec[keep]
            periodic = None if periodic is None else periodic[keep]
    return _FrameSearch(pts, rows, box, a, b, dist, vec, overlap, periodic)


def _periodic_tol(pts: np.ndarray, box: SimulationBox | None) -> float:
    """How far a pair's shortest image may be from the plain difference of centres and still
    be the plain one (rounding); inf without periodic dims (no pair spans a face)."""
    if box is None or not any(box.periodic) or not len(pts):
        return np.inf
    # max |p| without an |p| array: max(max p, -min p), the same value
    return 1e-9 * max(float(pts.max()), -float(pts.min()), 1.0)


def _contact_rows_numpy(a, b, dist, vec, rad, pts, box, tol):
    """The numpy oracle of ``_pairs_c.contact_rows``: overlap, periodic flags, normals in vec."""
    overlap = None if rad is None else np.take(rad, a) + np.take(rad, b) - dist
    if vec is None:
        return overlap, None
    if np.isfinite(tol) and len(a):
        periodic = _spans_periodic(pts, box, a, b, vec, dist, tol).astype(np.int64)
    else:
        periodic = np.zeros(len(a), dtype=np.int64)
    with np.errstate(invalid="ignore", divide="ignore"):  # vec is the search's own array
        np.divide(vec, dist[:, None], out=vec)
    coincident = dist == 0
    if coincident.any():
        vec[coincident] = COINCIDENT_NORMAL
    return overlap, periodic


# fractional margin for the rounding of the kernel's wrap (~1e-16): far above it, far below a cell
_WRAP_EPS = 1e-6


def _spans_periodic(pts, box, a, b, vec, dist, tol) -> np.ndarray:
    """Per pair: its shortest image is not the plain difference of centres (``periodic``).

    The test is ``|vec - (pts[b] - pts[a])| > tol``. It runs only on the pairs that can
    pass it: when both points lie inside the box and one of them is farther than the
    pair's distance from every periodic face, the shortest image is the plain
    difference (the kernel's wrap changes no coordinate beyond rounding, far below
    ``tol``), so the test would give False.
    """
    inv = np.linalg.inv(box.vectors)
    reach = float(dist.max())
    widths = box.widths
    inside = np.ones(len(pts), dtype=bool)
    deep = np.ones(len(pts), dtype=bool)
    for d in range(3):
        if box.periodic[d]:
            f = np.zeros(len(pts))  # fractional coordinate d (one term in an orthogonal box)
            for k in np.flatnonzero(inv[:, d]):
                f += (pts[:, k] - box.origin[k]) * inv[k, d]
            face = np.minimum(f, 1.0 - f)  # fractional distance to the nearer face d
            inside &= face > _WRAP_EPS
            deep &= face > reach / widths[d] + _WRAP_EPS
    code = inside.astype(np.int8) + (inside & deep)  # 0 outside, 1 inside, 2 deep inside
    ca, cb = np.take(code, a), np.take(code, b)  # np.take: 2-4x faster than fancy indexing
    plain = (ca > 0) & (cb > 0) & (ca + cb > 2)
    periodic = np.zeros(len(a), dtype=bool)
    test = np.flatnonzero(~plain)
    if len(test):
        shift = np.take(pts, np.take(b, test), axis=0)  # vec - (pts[b] - pts[a]), row by row
        shift -= np.take(pts, np.take(a, test), axis=0)
        np.subtract(np.take(vec, test, axis=0), shift, out=shift)
        periodic[test] = np.einsum("ij,ij->i", shift, shift) > tol * tol
    return periodic


def _frame_pairs(x, y, z, radius, ids, lo, hi, tilt, boundary, cutoff, skin, backend):
    """Contacts of one frame as plain arrays (row filters, pair search, overlap test)."""
    found = _frame_search(
        x, y, z, radius, lo, hi, tilt, boundary, cutoff, skin, backend, vectors=True
    )
    a, b, dist, normal = found.a, found.b, found.dist, found.normal
    overlap, periodic, rows = found.overlap, found.periodic, found.rows
    row_ids = np.asarray(ids)
    if len(rows) != len(row_ids):
        row_ids = row_ids[rows]
    # ids rising with the row (align="id": sorted ids) keep the pairs' order: i < j already
    rising = len(row_ids) < 2 or bool((row_ids[1:] > row_ids[:-1]).all())
    if rising and len(row_ids) and row_ids[-1] - row_ids[0] == len(row_ids) - 1:
        first = int(row_ids[0])  # a Python int: the sum keeps int64
        # consecutive ids: no gather (from 0: the rows are the ids)
        i_id, j_id = (a, b) if first == 0 else (a + first, b + first)
    else:
        i_id, j_id = np.take(row_ids, a), np.take(row_ids, b)
    swap = None if rising else i_id > j_id  # ids need not be in row order (align="row")
    if swap is not None and swap.any():
        i_id, j_id = np.where(swap, j_id, i_id), np.where(swap, i_id, j_id)
        normal[swap] *= -1.0
        key = np.lexsort([j_id, i_id])
        i_id, j_id, dist, normal, periodic = (v[key] for v in (i_id, j_id, dist, normal, periodic))
        overlap = None if overlap is None else overlap[key]
    return {
        "i": i_id.astype(np.int64, copy=False),
        "j": j_id.astype(np.int64, copy=False),
        "distance": dist,
        "overlap": overlap,
        "normal": normal,
        "periodic": periodic,
    }


def _frame_args(ds: xr.Dataset, k: int | None, need_radius: bool):
    """Per-frame inputs of :func:`_frame_pairs` (numpy, or dask slices when chunked)."""

    variables = ds.variables  # Variables: no DataArray built per frame and name

    def get(name):
        if name not in variables:
            return None
        var = variables[name]
        if k is not None and "frame" in var.dims:
            var = var.isel(frame=k)
        return var.data if _is_dask(var) else var.values

    ids = (
        get("id")
        if "id" in variables and "particle" in variables["id"].dims
        else variables["particle"].values
    )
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
    backend: Literal["auto", "c", "numpy", "numba"] = "auto",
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
    backend : {'auto', 'c', 'numpy', 'numba'}
        Pair-search kernel; see :func:`find_pairs` (``'numba'`` is an alias of ``'c'``).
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
        they overlap by construction and are no contacts. Spheres with id <= 0 (LIGGGHTS
        writes -1 for a plain sphere beside clumps) or the fill value belong to no body.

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

        from granxr.analysis._fused import compute_fused

        # one task per frame that reads and searches it (not a dozen small ones)
        results = compute_fused([dask.delayed(_frame_pairs)(*a, *common) for a in args])
    else:
        if progress_enabled(progress) and len(args) > 1:
            from granxr.options import progress_bar as tqdm

            args = tqdm(args, desc="contacts", unit="frame")
        results = [_frame_pairs(*a, *common) for a in args]
    return _assemble(ds, frames, results, has_radius, cutoff, skin)


def _assemble(ds, frames, results, has_radius, cutoff, skin) -> xr.Dataset:
    counts = np.array([len(r["i"]) for r in results], dtype=np.int64)
    variables = ds.variables  # no DataArray built for a coordinate's values
    frame_values = variables["frame"].values if "frame" in ds.coords else np.arange(len(frames))
    if "frame" not in ds.dims:
        frame_values = np.atleast_1d(frame_values if "frame" in ds.coords else 0)
    steps = (
        np.atleast_1d(variables["timestep"].values)
        if "timestep" in ds.coords
        else np.asarray(frame_values)
    )

    def cat(name, shape_tail=()):
        parts = [r[name] for r in results]
        if not parts:
            return np.empty((0, *shape_tail))
        return parts[0] if len(parts) == 1 else np.concatenate(parts)  # one frame: no copy

    length_units = variables["x"].attrs.get("units", "m")
    data = {
        "i": (
            "contact",
            cat("i").astype(np.int64, copy=False),
            {"long_name": "id of the first particle (i < j)"},
        ),
        "j": (
            "contact",
            cat("j").astype(np.int64, copy=False),
            {"long_name": "id of the second particle"},
        ),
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
            cat("periodic").astype(np.int64, copy=False),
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
        "frame": ("contact", _per_contact(np.asarray(frame_values), counts)),
        "timestep": ("contact", _per_contact(np.asarray(steps), counts)),
        "step": ("step", steps),
        "spatial": ("spatial", np.array(["x", "y", "z"])),
    }
    data = {name: _var(*spec) for name, spec in data.items()}
    coords = {name: _var(*spec) for name, spec in coords.items()}
    criterion = f"distance < {cutoff!r}" if cutoff is not None else f"overlap > {-skin!r}"
    attrs = {
        "contact_kind": "pair",
        "criterion": criterion,
        "source": str(ds.attrs.get("source", "")),
        "format": "granxr-contacts",
        "frames": np.asarray(frame_values, dtype=np.int64),
    }
    return xr.Dataset(data, coords=coords, attrs=attrs)


def _per_contact(values: np.ndarray, counts: np.ndarray) -> np.ndarray:
    """Each frame's value once per contact: ``np.repeat(values, counts)``, one frame filled."""
    if len(values) == 1:
        return np.full(int(counts[0]), values[0], dtype=values.dtype)
    return np.repeat(values, counts)


def overlaps(
    ds: xr.Dataset,
    *,
    skin: float = 0.0,
    backend: Literal["auto", "c", "numpy", "numba"] = "auto",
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
