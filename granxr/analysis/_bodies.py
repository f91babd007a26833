"""Rigid bodies (clumps) in contact results: body ids per particle, intra-body pairs dropped.

Private helpers shared by :mod:`granxr.analysis.contact_pairs` (``contacts(body=...)``) and
:mod:`granxr.analysis.coordination_numbers` (per-particle and per-body counts).

Examples
--------
>>> import numpy as np
>>> lookup = [(np.array([1, 2, 3]), np.array([7, 7, 0]))]  # ids 1, 2 in body 7; 3 free
>>> _bodies_of(lookup, np.zeros(3, int), np.array([2, 3, 9])).tolist()
[7, 0, 0]
"""

from __future__ import annotations

import numpy as np
import xarray as xr

from granxr.analysis._frames import require_variables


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
    """Per frame, sorted particle ids and their body ids (0 for none or missing; LIGGGHTS
    writes ``mol`` -1 for a free sphere beside clumps, which is none too)."""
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
    values[values < 0] = 0  # -1: a sphere of no body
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
