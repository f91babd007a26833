"""Concatenate particle Datasets along ``particle`` with PyGran's ``+`` and ``+=`` semantics.

Two modes, as PyGran's ``Particles`` had them:

``mode="+"``
    The result keeps the per-particle variables common to all inputs (a new
    object; PyGran ``a + b``).
``mode="+="``
    The result keeps the variables of the *first* input; every other input
    must have all of them, else :class:`granxr.errors.ConcatError` (PyGran
    ``a += b`` refuses a right side that lacks variables of the left).
    Extra variables of the later inputs are dropped.

Id clashes — the same atom id in two inputs — follow one explicit rule,
chosen by ``ids``:

``ids="offset"`` (default)
    When an input shares any id with the inputs before it, *all* its ids are
    shifted by the largest id so far, so they stay unique and keep their
    order (``[1, 2, 3] + [1, 2]`` → ``[1, 2, 3, 4, 5]``). Inputs without a
    clash keep their ids.
``ids="error"``
    A clash raises :class:`granxr.errors.ConcatError`.

In both cases a ``source(particle)`` coordinate records which input (0, 1,
...) each particle came from, and ``original_id(particle)`` its id before any
offset, so nothing is lost. Frames must match (same number, and the same
``timestep`` values where both have them loaded); the box becomes the union of the
boxes; ``natoms`` is summed.

Examples
--------
>>> from granxr.testing import make_trajectory
>>> a = make_trajectory(n_particles=3, n_frames=2, seed=0)
>>> b = make_trajectory(n_particles=2, n_frames=2, seed=1, columns=("x", "y", "z", "radius"))
>>> both = concat([a, b])
>>> both.particle.values.tolist(), both.source.values.tolist()
([1, 2, 3, 4, 5], [0, 0, 0, 1, 1])
>>> sorted(both.data_vars)
['box_hi', 'box_lo', 'radius', 'x', 'y', 'z']
"""

from __future__ import annotations

import warnings
from collections.abc import Sequence
from typing import Literal

import numpy as np
import xarray as xr

from granxr.errors import ConcatError

__all__ = ["concat", "concat_pair"]


def _per_particle(ds: xr.Dataset) -> list[str]:
    return [name for name, var in ds.data_vars.items() if "particle" in var.dims]


def _check_frames(objs: Sequence[xr.Dataset]) -> None:
    first = objs[0]
    for k, ds in enumerate(objs[1:], start=1):
        if ("frame" in first.dims) != ("frame" in ds.dims):
            raise ConcatError(f"input {k} and input 0 differ: one has a frame dim, one has not")
        if "frame" not in first.dims:
            continue
        if ds.sizes["frame"] != first.sizes["frame"]:
            raise ConcatError(
                f"input {k} has {ds.sizes['frame']} frames, input 0 has {first.sizes['frame']}; "
                "select the same frames first (e.g. with .sel(frame=...))"
            )
        # compared only when loaded: checking dask-backed timesteps would compute them
        both = [d["timestep"] for d in (first, ds) if "timestep" in d.coords]
        if (
            len(both) == 2
            and all(t.chunks is None for t in both)
            and not np.array_equal(both[0].values, both[1].values)
        ):
            raise ConcatError(f"input {k} has other timesteps than input 0")


def _box_union(objs: Sequence[xr.Dataset]) -> dict[str, xr.DataArray]:
    with_box = [ds for ds in objs if "box_lo" in ds and "box_hi" in ds]
    if not with_box:
        return {}
    lo = with_box[0]["box_lo"]
    hi = with_box[0]["box_hi"]
    for ds in with_box[1:]:
        lo = np.minimum(lo, ds["box_lo"].variable)
        hi = np.maximum(hi, ds["box_hi"].variable)
    tilts = [ds["box_tilt"] for ds in with_box if "box_tilt" in ds]
    if tilts and (len(tilts) != len(with_box) or any(not t.equals(tilts[0]) for t in tilts[1:])):
        raise ConcatError("inputs have different triclinic boxes (box_tilt); cannot form one box")
    out = {"box_lo": lo.copy(), "box_hi": hi.copy()}
    out["box_lo"].attrs = dict(with_box[0]["box_lo"].attrs)
    out["box_hi"].attrs = dict(with_box[0]["box_hi"].attrs)
    return out


def concat(
    objs: Sequence[xr.Dataset],
    *,
    mode: Literal["+", "+="] = "+",
    ids: Literal["offset", "error"] = "offset",
) -> xr.Dataset:
    """Concatenate particle Datasets along ``particle`` (PyGran ``+`` / ``+=``).

    Parameters
    ----------
    objs : sequence of xarray.Dataset
        Particles Datasets with the same frames.
    mode : {'+', '+='}
        ``'+'`` keeps the variables common to all; ``'+='`` keeps the first
        input's variables and refuses inputs that lack any of them.
    ids : {'offset', 'error'}
        What to do when ids clash (see the module docs).

    Returns
    -------
    xarray.Dataset
        With coordinates ``source(particle)`` and ``original_id(particle)``.
        Lazy on dask-backed inputs.

    Raises
    ------
    granxr.errors.ConcatError
        Missing variables under ``'+='``, mismatched frames, incompatible
        triclinic boxes, or clashing ids under ``ids='error'``.

    Examples
    --------
    >>> from granxr.testing import make_trajectory
    >>> a = make_trajectory(n_particles=2, n_frames=1, seed=0)
    >>> b = make_trajectory(n_particles=2, n_frames=1, seed=1, columns=("x", "y", "z"))
    >>> concat([a, b], mode="+=")  # doctest: +ELLIPSIS
    Traceback (most recent call last):
    ...
    granxr.errors.ConcatError: input 1 lacks variables of input 0 (mode '+='): ['type', ...]
    """
    objs = list(objs)
    if not objs:
        raise ConcatError("concat needs at least one Dataset")
    if mode not in ("+", "+="):
        raise ValueError(f"mode must be '+' or '+=', got {mode!r}")
    if ids not in ("offset", "error"):
        raise ValueError(f"ids must be 'offset' or 'error', got {ids!r}")
    for k, ds in enumerate(objs):
        if not isinstance(ds, xr.Dataset) or "particle" not in ds.dims:
            raise ConcatError(f"input {k} is not a particles Dataset (no 'particle' dim)")
    _check_frames(objs)

    names = _per_particle(objs[0])
    if mode == "+":
        common = set.intersection(*(set(_per_particle(ds)) for ds in objs))
        names = [n for n in names if n in common]
    else:
        for k, ds in enumerate(objs[1:], start=1):
            missing = [n for n in names if n not in ds.data_vars]
            if missing:
                raise ConcatError(f"input {k} lacks variables of input 0 (mode '+='): {missing}")

    boundaries = {ds.attrs.get("boundary") for ds in objs} - {None}
    if len(boundaries) > 1:
        warnings.warn(
            f"inputs have different boundaries {sorted(boundaries)}; keeping the "
            f"first input's {objs[0].attrs.get('boundary')!r}",
            stacklevel=2,
        )

    parts, seen_max, seen = [], None, set()
    for k, ds in enumerate(objs):
        original = np.asarray(ds["particle"].values)
        new_ids = original
        clash = seen.intersection(original.tolist())
        if clash:
            if ids == "error":
                raise ConcatError(
                    f"input {k} repeats particle ids of earlier inputs, e.g. {sorted(clash)[:5]}; "
                    "use ids='offset' to shift them"
                )
            new_ids = original + seen_max
        if len(new_ids):
            seen.update(new_ids.tolist())
            seen_max = max(seen_max or 0, int(new_ids.max()))
        part = ds[names].reset_coords(drop=True)
        part = part.assign_coords(
            particle=("particle", new_ids, dict(ds["particle"].attrs)),
            source=(
                "particle",
                np.full(len(new_ids), k, dtype=np.int64),
                {"long_name": "index of the concatenated input"},
            ),
            original_id=("particle", original, {"long_name": "particle id in its input"}),
        )
        parts.append(part)

    out = xr.concat(
        parts,
        dim="particle",
        data_vars="all",
        coords="different",
        compat="equals",
        join="outer",
        combine_attrs="override",
    )
    for name in names:  # keep integer fill values and attributes of the first input
        out[name].attrs = dict(objs[0][name].attrs)
        out[name].encoding = dict(objs[0][name].encoding)
    first = objs[0]
    frame_coords = {
        n: c for n, c in first.coords.items() if "particle" not in c.dims and n not in out.coords
    }
    out = out.assign_coords(frame_coords)
    if "natoms" in out.coords:
        out = out.assign_coords(
            natoms=sum(ds["natoms"].variable for ds in objs if "natoms" in ds.coords)
        )
        out["natoms"].attrs = dict(first["natoms"].attrs)
    extra = {n: v for n, v in first.data_vars.items() if "particle" not in v.dims}
    extra.update(_box_union(objs))
    out = out.assign(extra)
    out.attrs = dict(first.attrs)
    sources = [str(ds.attrs.get("source", f"input {k}")) for k, ds in enumerate(objs)]
    out.attrs["source"] = "\n".join(sources)
    return out


def concat_pair(
    a: xr.Dataset,
    b: xr.Dataset,
    *,
    mode: Literal["+", "+="] = "+",
    ids: Literal["offset", "error"] = "offset",
) -> xr.Dataset:
    """``a.gran.concat(b)``: two Datasets along ``particle``; see :func:`concat`.

    Examples
    --------
    >>> from granxr.testing import make_trajectory
    >>> a = make_trajectory(n_particles=2, n_frames=1, seed=0)
    >>> int(a.gran.concat(a).sizes["particle"])
    4
    """
    return concat([a, b], mode=mode, ids=ids)
