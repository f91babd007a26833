"""Coordination numbers: contacts per particle (:func:`coordination`) and per body.

Per body (clump): :func:`body_coordination`. Public home: :mod:`granxr.analysis.neighbors`.

Examples
--------
>>> from granxr.testing import make_trajectory
>>> z = coordination(make_trajectory(n_particles=200, n_frames=1, seed=2))
>>> z.name, bool((z >= 0).all())
('coordination', True)
"""

from __future__ import annotations

from typing import Literal

import numpy as np
import xarray as xr

from granxr.analysis._bodies import (
    _bodies_of,
    _body_lookup,
    _check_body,
    _contact_frame_positions,
)
from granxr.analysis._frames import same_frame_chunks
from granxr.analysis._fused import fuse_dataarray
from granxr.analysis.contact_pairs import (
    _check_inputs,
    _frame_search,
    _is_dask,
    _neighbour_pool,
    contacts,
)

__all__ = ["coordination", "body_coordination"]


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
        found = _frame_search(
            xf, yf, zf, rf, lof, hif, tf, boundary, cutoff, skin, backend, vectors=False, sort=False
        )
        rows, a, b = found.rows, found.a, found.b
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
    backend: Literal["auto", "c", "numpy", "numba"] = "auto",
    among: xr.Dataset | Literal["all", "selection"] = "all",
    body: str | None = None,
    by_type: bool = False,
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
    by_type : bool
        Count contacts per type of the neighbour (PyGran's
        ``Neighbors(..., binary=True).coon()``): the result gets a last dim
        ``type_j`` (the ``type`` values of the neighbour pool, sorted) and
        ``z.sel(type_j=2)`` is the number of type-2 particles touching each
        particle; the sum over ``type_j`` is the plain count. Needs ``type``;
        computed from :func:`contacts` (not lazy). PyGran counts neighbours
        within ``2 * r_max`` of the centre: ``cutoff=2 * r_max`` gives its numbers.

    Returns
    -------
    xarray.DataArray
        ``(frame, particle)`` float (``(frame, particle, type_j)`` with
        ``by_type=True``): the count, NaN where the particle is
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

    Per type of the neighbour (a binary mixture: types 1 and 2):

    >>> zt = coordination(ds.assign(type=ds.type * 0 + 1 + ds.particle % 2), by_type=True)
    >>> zt.dims, zt.type_j.values.tolist(), bool((zt.sum("type_j") == z).all())
    (('frame', 'particle', 'type_j'), [1, 2], True)
    """
    if by_type:
        from granxr.analysis._frames import require_variables

        pool = _neighbour_pool(ds, among)
        require_variables(pool if pool is not None else ds, ["type"], "coordination(by_type=True)")
        c = contacts(ds, cutoff=cutoff, skin=skin, backend=backend, among=among, body=body)
        return _count_by_type(c, ds, pool if pool is not None else ds)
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

    variables = ds.variables
    if not any(_is_dask(variables[n]) for n in use):  # numpy: no apply_ufunc machinery
        x_dims = variables["x"].dims
        lead = [d for d in x_dims if d != "particle"]
        arrays = []
        for n in use:
            var = variables[n]
            order = (*[d for d in lead if d in var.dims], *core[n])
            arrays.append((var if var.dims == order else var.transpose(*order)).values)
        for k, n in enumerate(use):  # broadcast per-frame inputs over the leading dims
            missing = [d for d in lead if d not in variables[n].dims]
            if missing:
                arrays[k] = np.broadcast_to(
                    arrays[k], (*[ds.sizes[d] for d in lead], *arrays[k].shape[-1:])
                )
        values = block(*arrays)
        dims = (*lead, "particle")
        if dims != x_dims:  # x with particle not last: the counts in x's order
            values = np.transpose(values, [dims.index(d) for d in x_dims])
        attrs = {"units": "1", "long_name": "contacts per particle"}
        # x's coordinates with their indexes (none rebuilt); a Variable on the fast path
        return xr.DataArray(
            xr.Variable(x_dims, values, attrs, fastpath=True),
            coords=ds["x"].coords,
            name="coordination",
        )
    out = xr.apply_ufunc(
        block,
        *same_frame_chunks([ds[n] for n in use]),  # one task per frame chunk of x
        input_core_dims=[core[n] for n in use],
        output_core_dims=[["particle"]],
        dask="parallelized",
        output_dtypes=[np.float64],
        dask_gufunc_kwargs={"allow_rechunk": False},
    )
    out = fuse_dataarray(out.transpose(*ds["x"].dims)).rename("coordination")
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


def _count_by_type(c: xr.Dataset, ds: xr.Dataset, pool: xr.Dataset) -> xr.DataArray:
    """Contacts per particle of ``ds`` and per ``type`` of the neighbour (taken from ``pool``)."""
    pos = _contact_frame_positions(c, ds)
    shape = ds["x"].shape
    nf = ds.sizes["frame"] if "frame" in ds.dims else 1
    n = ds.sizes["particle"]
    # row of each id per frame (+1, so that 0 means "not in ds"), and the type of each id
    rows = _body_lookup(ds.assign(_row=ds["x"].notnull() * 0 + np.arange(1, n + 1)), "_row")
    types = _body_lookup(pool, "type")
    values = np.unique(np.concatenate([t for _, t in types] or [np.zeros(0, np.int64)]))
    values = values[values != 0]  # 0: absent or fill
    counts = np.zeros((nf, n, values.size))
    for me, other in (("i", "j"), ("j", "i")):
        row = _bodies_of(rows, pos, c[me].values) - 1
        t_other = _bodies_of(types, pos, c[other].values)
        kind = np.clip(np.searchsorted(values, t_other), 0, max(values.size - 1, 0))
        ok = (row >= 0) & (t_other != 0)
        np.add.at(counts, (pos[ok], row[ok], kind[ok]), 1)
    present = np.asarray(ds["x"].notnull().transpose(*ds["x"].dims).values).reshape(nf, n)
    counts = np.where(present[..., None], counts, np.nan)
    dims = (*ds["x"].dims, "type_j")
    coords = {k: v for k, v in ds["x"].coords.items()}
    coords["type_j"] = ("type_j", values, {"long_name": "type of the neighbour"})
    attrs = {"units": "1", "long_name": "contacts per particle with neighbours of type type_j"}
    if "body" in c.attrs:
        attrs["body"] = c.attrs["body"]
    return xr.DataArray(
        counts.reshape(*shape, values.size),
        dims=dims,
        coords=coords,
        name="coordination",
        attrs=attrs,
    )


def body_coordination(
    ds: xr.Dataset,
    *,
    body: str = "mol",
    cutoff: float | None = None,
    skin: float = 0.0,
    backend: Literal["auto", "c", "numpy", "numba"] = "auto",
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
