"""Frame-by-frame machinery shared by the analysis modules (not public API).

One place for what every per-frame analysis needs: the check that a Dataset
has the variables an analysis uses (:func:`require_variables`, raising
:class:`granxr.errors.MissingVariableError`), the box of each frame as one
``(frame, box_param)`` array (:func:`box_params`) turned into a
:class:`granxr.analysis.geometry.SimulationBox` inside a frame
(:func:`make_box`), the loop over frames that stays lazy on dask
(:func:`per_frame`), particle weights, unwrapped positions and the periodic
images of spheres that reach into a region.

Examples
--------
>>> from granxr.testing import make_trajectory
>>> from granxr.analysis._frames import box_params, make_box, periodic
>>> ds = make_trajectory(n_particles=5, n_frames=2, boundary="pp pp ff")
>>> make_box(box_params(ds).values[1], periodic(ds)).periodic
(True, True, False)
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
import xarray as xr

from granxr.analysis.geometry import SimulationBox, periodic_flags
from granxr.errors import MissingVariableError

__all__ = [
    "AXES",
    "axis_index",
    "require_variables",
    "periodic",
    "box_params",
    "first_box_params",
    "make_box",
    "per_frame",
    "same_frame_chunks",
    "coordinates",
    "particle_weights",
    "particle_mass",
    "unwrapped",
    "particle_sum",
    "frame_coords",
    "periodic_images",
]

AXES = ("x", "y", "z")


def _is_lazy(var: xr.Variable) -> bool:
    """Whether a Variable holds a chunked (dask) array; numpy data is told at once, without
    the runtime protocol check behind ``.chunks`` (~30 us a call)."""
    if type(var._data) is np.ndarray:
        return False
    return var.chunks is not None


def axis_index(axis: str | int) -> int:
    """Index 0, 1, 2 of an axis given as ``'x'``, ``'y'``, ``'z'`` or as the index.

    Examples
    --------
    >>> axis_index("z"), axis_index(1)
    (2, 1)
    """
    if isinstance(axis, str) and axis in AXES:
        return AXES.index(axis)
    if isinstance(axis, int | np.integer) and 0 <= int(axis) < 3:
        return int(axis)
    raise ValueError(f"axis must be one of 'x', 'y', 'z' (or 0, 1, 2), got {axis!r}")


def require_variables(
    ds: xr.Dataset, names: Sequence[str], what: str, *, hint: str | None = None
) -> None:
    """Raise :class:`~granxr.errors.MissingVariableError` unless ``ds`` has all ``names``.

    The one check of the analysis modules for absent variables (data
    variables or coordinates). The error lists what is missing, what the
    Dataset has, and the file it was read from (its ``source`` attribute).

    Parameters
    ----------
    ds : xarray.Dataset
        The Dataset.
    names : sequence of str
        The variables the analysis needs.
    what : str
        The analysis, as the message should name it.
    hint : str, optional
        What else would do (``"or give cutoff="``).

    Examples
    --------
    >>> import xarray as xr
    >>> ds = xr.Dataset({"x": ("particle", [0.0])})
    >>> require_variables(ds, ["x"], "demo")  # present: nothing happens
    >>> require_variables(ds, ["x", "radius"], "demo")
    Traceback (most recent call last):
    ...
    granxr.errors.MissingVariableError: demo needs ['radius'] (missing); the Dataset has ['x']
    """
    missing = [n for n in names if n not in ds.variables]
    if missing:
        source = ds.attrs.get("source")
        raise MissingVariableError(
            what,
            missing,
            [str(n) for n in ds.variables if n not in ds.dims],
            path=None if source is None else str(source),
            hint=hint,
        )


def periodic(ds: xr.Dataset) -> tuple[bool, bool, bool]:
    """Periodic flag per dimension from ``ds.attrs["boundary"]``.

    Examples
    --------
    >>> import xarray as xr
    >>> periodic(xr.Dataset(attrs={"boundary": "pp ff pp"}))
    (True, False, True)
    """
    return periodic_flags(ds.attrs.get("boundary"))


def box_params(ds: xr.Dataset) -> xr.DataArray:
    """Box as one ``(frame, box_param)`` array: lo (3), hi (3), tilt (3); NaN when unknown.

    Examples
    --------
    >>> from granxr.testing import make_trajectory
    >>> box_params(make_trajectory(n_particles=3, n_frames=2)).dims
    ('frame', 'box_param')
    """
    if "box_lo" not in ds or "box_hi" not in ds:
        like = ds["x"].isel(particle=0, drop=True) if "particle" in ds["x"].dims else ds["x"]
        nan = xr.full_like(like, np.nan, dtype=float)
        return xr.concat([nan] * 9, dim="box_param")
    names = ["box_lo", "box_hi"] + (["box_tilt"] if "box_tilt" in ds else [])
    own = ds.variables  # Variables: no DataArray built per name
    if all(not _is_lazy(own[n]) for n in names) and all(
        own[n].dims in (("frame", "spatial"), ("frame", "tilt"), ("spatial",), ("tilt",))
        for n in names
    ):
        values = [np.asarray(own[n].values, dtype=float) for n in names]
        if len(values) == 2:
            values.append(np.zeros_like(values[0]))
        frame_dims = ["frame"] if "frame" in own["box_lo"].dims else []
        return xr.DataArray(np.concatenate(values, axis=-1), dims=[*frame_dims, "box_param"])
    parts = [ds["box_lo"].rename(spatial="box_param"), ds["box_hi"].rename(spatial="box_param")]
    if "box_tilt" in ds:
        parts.append(ds["box_tilt"].rename(tilt="box_param"))
    else:
        parts.append(xr.zeros_like(ds["box_lo"]).rename(spatial="box_param"))
    parts = [p.drop_vars([c for c in p.coords if c != "frame"]) for p in parts]
    return xr.concat(parts, dim="box_param").astype(float)


def first_box_params(ds: xr.Dataset, what: str, *, hint: str | None = None) -> np.ndarray:
    """The nine box parameters of the first frame (needs ``box_lo``/``box_hi``).

    Examples
    --------
    >>> from granxr.testing import make_trajectory
    >>> first_box_params(make_trajectory(n_particles=3, n_frames=2), "demo").shape
    (9,)
    """
    require_variables(ds, ["box_lo", "box_hi"], what, hint=hint)
    return np.asarray(box_params(ds.isel(frame=0) if "frame" in ds.dims else ds).values)


def make_box(params: np.ndarray, flags: tuple[bool, bool, bool]) -> SimulationBox | None:
    """The :class:`SimulationBox` of one frame's box parameters (``None`` when unknown).

    Examples
    --------
    >>> make_box([0, 0, 0, 1, 2, 3, 0, 0, 0], (True, True, True)).volume
    6.0
    >>> make_box([np.nan] * 9, (False,) * 3) is None
    True
    """
    params = np.asarray(params, dtype=float)
    if not np.all(np.isfinite(params[:6])):
        return None
    return SimulationBox.from_lohi(params[:3], params[3:6], params[6:9], flags)


def per_frame(
    func: Callable[..., Any],
    arrays: Sequence[xr.DataArray],
    core_dims: Sequence[Sequence[str]],
    *,
    output_core_dims: Sequence[str] = (),
    output_sizes: dict[str, int] | None = None,
    output_dtype: Any = float,
    kwargs: dict[str, Any] | None = None,
) -> xr.DataArray:
    """Apply a one-frame numpy function over all frames (lazily on dask).

    numpy-backed inputs take a plain loop over frames (xarray's apply_ufunc
    costs more than the work on small frames); dask-backed inputs go through
    :func:`xarray.apply_ufunc`, fused into one task per chunk of frames that also
    reads them (:mod:`granxr.analysis._fused`).

    Examples
    --------
    >>> import xarray as xr
    >>> x = xr.DataArray([[1.0, 2.0], [3.0, 5.0]], dims=("frame", "particle"))
    >>> per_frame(lambda v: v.sum(), [x], [["particle"]]).values.tolist()
    [3.0, 8.0]
    """
    kwargs = kwargs or {}
    loop_dims = [
        [d for d in a.dims if d not in core] for a, core in zip(arrays, core_dims, strict=True)
    ]
    if not any(_is_lazy(a.variable) for a in arrays) and all(
        set(d) <= {"frame"} for d in loop_dims
    ):
        values = [  # on the Variables (the same values, without the DataArrays' coordinates)
            a.variable.transpose(*loop, *core).values
            for a, loop, core in zip(arrays, loop_dims, core_dims, strict=True)
        ]
        framed = ["frame" in loop for loop in loop_dims]
        if not any(framed):
            out = np.asarray(func(*values, **kwargs), dtype=output_dtype)
            return xr.DataArray(out, dims=list(output_core_dims))
        n = next(a.sizes["frame"] for a, f in zip(arrays, framed, strict=True) if f)
        out = (
            np.stack(
                [
                    np.asarray(
                        func(
                            *[v[k] if f else v for v, f in zip(values, framed, strict=True)],
                            **kwargs,
                        ),
                        dtype=output_dtype,
                    )
                    for k in range(n)
                ]
            )
            if n
            else np.empty(
                (0, *[(output_sizes or {})[d] for d in output_core_dims]), dtype=output_dtype
            )
        )
        first = next(a for a, f in zip(arrays, framed, strict=True) if f)
        coords = {k: c for k, c in first.coords.items() if set(c.dims) <= {"frame"}}
        return xr.DataArray(out, dims=["frame", *output_core_dims], coords=coords)
    from granxr.analysis._fused import fuse_dataarray

    out = xr.apply_ufunc(
        func,
        *same_frame_chunks(arrays),
        input_core_dims=[list(c) for c in core_dims],
        output_core_dims=[list(output_core_dims)],
        vectorize=True,
        dask="parallelized",
        output_dtypes=[output_dtype],
        dask_gufunc_kwargs={"output_sizes": output_sizes or {}, "allow_rechunk": True},
        kwargs=kwargs,
        keep_attrs=False,
    )
    return fuse_dataarray(out)  # one task per frame chunk: it reads and analyses its frames


def same_frame_chunks(arrays: Sequence[xr.DataArray]) -> list[xr.DataArray]:
    """The arrays with a ``frame`` dim chunked along it as the first dask-backed one is
    (and whole along their other dims); the others as they are.

    :func:`xarray.apply_ufunc` then makes one task per frame chunk, each on inputs of its
    own, which :mod:`granxr.analysis._fused` can fuse with the reads (with finer chunks in
    one input, two tasks would share a read).

    Examples
    --------
    >>> import xarray as xr, numpy as np
    >>> x = xr.DataArray(np.zeros((4, 2)), dims=("frame", "particle")).chunk({"frame": 2})
    >>> box = xr.DataArray(np.zeros((4, 3)), dims=("frame", "spatial")).chunk({"frame": 1})
    >>> [a.chunksizes["frame"] for a in same_frame_chunks([x, box])]
    [(2, 2), (2, 2)]
    """
    chunked = [a for a in arrays if _is_lazy(a.variable) and "frame" in a.dims]
    if not chunked:
        return list(arrays)
    frames = chunked[0].chunksizes["frame"]
    return [
        a.chunk({d: (frames if d == "frame" else -1) for d in a.dims}) if "frame" in a.dims else a
        for a in arrays
    ]


def coordinates(ds: xr.Dataset, what: str = "this analysis") -> list[xr.DataArray]:
    """``[ds.x, ds.y, ds.z]``, after checking they exist.

    Examples
    --------
    >>> from granxr.testing import make_trajectory
    >>> [c.name for c in coordinates(make_trajectory(n_particles=2, n_frames=1))]
    ['x', 'y', 'z']
    """
    require_variables(ds, AXES, what)
    return [ds[a] for a in AXES]


def particle_weights(
    ds: xr.Dataset, weights: str | None, what: str, *, argument: str = "weights"
) -> xr.DataArray:
    """Per-particle weights: ``mass``, ``volume`` (from ``radius``) or number (all 1).

    ``None`` and ``'number'`` weigh every present particle 1; absent
    particles (NaN ``x``) get NaN. ``'mass'`` is :func:`particle_mass` (the
    ``mass`` variable, else ``density`` times the sphere volume). ``argument``
    names the option in errors.

    Examples
    --------
    >>> from granxr.testing import make_trajectory
    >>> ds = make_trajectory(n_particles=3, n_frames=1)
    >>> particle_weights(ds, None, "demo").values.tolist()
    [[1.0, 1.0, 1.0]]
    """
    # computed on Variables (the operands share ds's coordinates: see summed_coords), then
    # given the coordinates of ds that the DataArray arithmetic would have kept
    x = ds.variables["x"]
    present = x.notnull()
    if weights is None or weights == "number":
        w, operands = present.astype(float).where(present), [x]
    elif weights == "mass":
        m = particle_mass(
            ds,
            f"{what} with {argument}='mass'",
            hint=f"or 'density' and 'radius'; or choose {argument}='volume' (uniform density) "
            f"or {argument}='number' (every particle 1)",
        ).variable
        w, operands = m.where(present), [m, x]
    elif weights == "volume":
        require_variables(ds, ["radius"], f"{what} with {argument}='volume'")
        r = ds.variables["radius"]
        w, operands = (4.0 / 3.0 * np.pi * r**3).where(present), [r, x]
    else:
        raise ValueError(f"{argument} must be 'number', 'mass', 'volume' or None, got {weights!r}")
    dims = [set(op.dims) for op in operands]
    coords = {
        k: var for k, var in ds.coords.variables.items() if any(set(var.dims) <= d for d in dims)
    }
    return xr.DataArray(w, coords=coords)


def particle_mass(
    ds: xr.Dataset, what: str, *, density: float | None = None, hint: str | None = None
) -> xr.DataArray:
    """Per-particle mass: ``mass``, else density times the sphere volume ``4/3 pi radius^3``.

    The density is the ``density`` argument, else the ``density`` variable
    (a LIGGGHTS ``dump custom ... density`` column). Without ``mass`` and a
    density (or without ``radius``) a
    :class:`~granxr.errors.MissingVariableError` names what is missing;
    ``hint`` says what else would do.

    Examples
    --------
    >>> import xarray as xr
    >>> ds = xr.Dataset({"radius": ("particle", [0.5]), "density": ("particle", [3.0])})
    >>> round(float(particle_mass(ds, "demo")[0]), 6)  # 3 * 4/3 pi 0.5^3 = pi / 2
    1.570796
    >>> particle_mass(ds.drop_vars("density"), "demo", hint="or give density=")
    Traceback (most recent call last):
    ...
    granxr.errors.MissingVariableError: demo needs ['mass'] (missing), or give density=; \
the Dataset has ['radius']
    """
    if "mass" in ds:
        return ds["mass"]
    rho = float(density) if density is not None else ds.get("density")
    if rho is None:
        require_variables(ds, ["mass"], what, hint=hint)
    require_variables(ds, ["radius"], f"{what} (mass from density and radius)")
    return rho * (4.0 / 3.0 * np.pi) * ds["radius"] ** 3


def unwrapped(ds: xr.Dataset, unwrap: bool) -> list[xr.DataArray]:
    """x, y, z with image flags added along periodic dimensions (lazy).

    Positions are returned unchanged when ``unwrap`` is false, no dimension
    is periodic, or the image flags ``ix, iy, iz`` or the box are absent.

    Examples
    --------
    >>> from granxr.testing import make_trajectory
    >>> ds = make_trajectory(n_particles=2, n_frames=1, boundary="pp pp pp")
    >>> ds["ix"] = ds["ix"] * 0 + 1
    >>> x, _, _ = unwrapped(ds, True)
    >>> bool(((x - ds.x) > 0).all())  # shifted by one box length along x
    True
    """
    pos = coordinates(ds)
    flags = periodic(ds)
    if not unwrap or not any(flags) or not all(f"i{a}" in ds for a in AXES):
        return pos
    if "box_lo" not in ds:
        return pos
    par = box_params(ds)
    tilt = par.isel(box_param=slice(6, 9))
    # rows of the box matrix: a = (lx, 0, 0), b = (xy, ly, 0), c = (xz, yz, lz)
    lx = par.isel(box_param=3) - par.isel(box_param=0)
    ly = par.isel(box_param=4) - par.isel(box_param=1)
    lz = par.isel(box_param=5) - par.isel(box_param=2)
    xy, xz, yz = (tilt.isel(box_param=k) for k in range(3))
    img = [
        ds[f"i{a}"].where(ds["x"].notnull()).astype(float) if flags[k] else xr.zeros_like(ds["x"])
        for k, a in enumerate(AXES)
    ]
    ix, iy, iz = img
    return [pos[0] + ix * lx + iy * xy + iz * xz, pos[1] + iy * ly + iz * yz, pos[2] + iz * lz]


def summed_coords(ds: xr.Dataset, operands) -> dict:
    """The coordinates of ``ds`` that arithmetic on its DataArrays and a sum over ``particle``
    would keep (those of an operand, without ``particle``), for results computed on Variables.

    The operands all come from ``ds``, so they share its indexes: the DataArrays' alignment
    and coordinate merge would change nothing and cost ~0.3 ms an operation on a small frame.

    Examples
    --------
    >>> from granxr.testing import make_trajectory
    >>> ds = make_trajectory(n_particles=3, n_frames=2)
    >>> sorted(summed_coords(ds, [ds.variables["x"]])) == sorted(
    ...     ds["x"].sum("particle").coords
    ... )
    True
    """
    dims = [set(op.dims) for op in operands]
    return {
        k: var
        for k, var in ds.coords.variables.items()
        if "particle" not in var.dims and any(set(var.dims) <= d for d in dims)
    }


def particle_sum(var: xr.Variable) -> xr.Variable:
    """``var.sum("particle")`` (NaN skipped) of a Variable: on numpy float data xarray's own
    arithmetic (``sum(where(isnull, 0, data))`` along the axis) without its dispatch.

    Examples
    --------
    >>> import numpy as np, xarray as xr
    >>> v = xr.Variable(("frame", "particle"), [[1.0, np.nan], [2.0, 3.0]])
    >>> particle_sum(v).values.tolist(), particle_sum(v).dims
    ([1.0, 5.0], ('frame',))
    """
    data = var._data
    if type(data) is not np.ndarray or data.dtype.kind != "f":
        return var.sum("particle")
    axis = var.dims.index("particle")
    total = np.sum(np.where(np.isnan(data), np.zeros_like(data), data), axis=axis)
    dims = var.dims[:axis] + var.dims[axis + 1 :]
    return xr.Variable(dims, np.asarray(total), fastpath=True)


def frame_coords(ds: xr.Dataset, da: xr.DataArray) -> xr.DataArray:
    """Carry the per-frame coordinates (timestep, time, natoms) onto a result.

    Examples
    --------
    >>> import xarray as xr
    >>> from granxr.testing import make_trajectory
    >>> ds = make_trajectory(n_particles=2, n_frames=2)
    >>> "timestep" in frame_coords(ds, xr.DataArray([1.0, 2.0], dims="frame")).coords
    True
    """
    if "frame" not in da.dims:
        return da
    keep = {k: v for k, v in ds.coords.variables.items() if v.dims == ("frame",)}
    return da.assign_coords(keep)


def periodic_images(
    pos: np.ndarray, rad: np.ndarray, box: SimulationBox | None, lo: np.ndarray, hi: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Spheres and their periodic images that reach into the bounding box [lo, hi].

    Works in fractional coordinates, one periodic dimension after the other,
    so triclinic boxes and regions larger than the box are handled too.

    Examples
    --------
    >>> box = SimulationBox.from_lohi([0, 0, 0], [1, 1, 1], periodic="pp ff ff")
    >>> p, r = periodic_images(np.array([[0.95, 0.5, 0.5]]), np.array([0.1]), box,
    ...                        np.zeros(3), np.ones(3))
    >>> sorted(p[:, 0].round(2).tolist())  # the sphere and its image across x = 0
    [-0.05, 0.95]
    """
    if box is None or not any(box.periodic) or len(rad) == 0:
        return pos, rad
    corners = np.array(np.meshgrid(*zip(lo, hi, strict=True), indexing="ij")).reshape(3, -1).T
    f_corners = box.to_fractional(corners)
    f_lo, f_hi = f_corners.min(axis=0), f_corners.max(axis=0)
    widths = box.widths
    frac = box.to_fractional(pos)
    for d in range(3):
        if not box.periodic[d]:
            continue
        frac[:, d] -= np.floor(frac[:, d])
        reach = rad / widths[d]
        shifts = range(int(np.floor(f_lo[d])) - 1, int(np.ceil(f_hi[d])) + 1)
        parts_f, parts_r = [], []
        for k in shifts:
            s = frac[:, d] + k
            keep = (s - reach < f_hi[d]) & (s + reach > f_lo[d])
            shifted = frac[keep].copy()
            shifted[:, d] += k
            parts_f.append(shifted)
            parts_r.append(rad[keep])
        frac, rad = np.concatenate(parts_f), np.concatenate(parts_r)
    return box.to_cartesian(frac), rad
