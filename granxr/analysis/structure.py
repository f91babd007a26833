"""Structure of a packing: RDF, centre of mass, gyration, packing fraction, profiles, heaps.

Every function takes a particles Dataset (DESIGN §2.1) and returns an xarray
object indexed by ``frame`` (when the input has one). Work is done frame by
frame with :func:`xarray.apply_ufunc`, so dask-backed Datasets stay lazy and
each task sees one chunk of frames. Absent particles (NaN positions) are left
out frame by frame. Distances honour periodic (``pp``) and triclinic boxes.

Examples
--------
>>> from granxr.testing import make_trajectory
>>> from granxr.analysis.structure import packing_fraction
>>> ds = make_trajectory(n_particles=20, n_frames=2, seed=0)
>>> packing_fraction(ds).dims
('frame',)
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any, Literal

import numpy as np
import xarray as xr

from granxr.analysis.geometry import SimulationBox, periodic_flags

__all__ = [
    "rdf",
    "radius_of_gyration",
    "center_of_mass",
    "packing_fraction",
    "density_profile",
    "angle_of_repose",
    "cubic_lattice",
]

_AXES = ("x", "y", "z")


# -- helpers shared by the analysis modules of this area -----------------------------


def _axis_index(axis: str | int) -> int:
    if isinstance(axis, str) and axis in _AXES:
        return _AXES.index(axis)
    if isinstance(axis, int | np.integer) and 0 <= int(axis) < 3:
        return int(axis)
    raise ValueError(f"axis must be one of 'x', 'y', 'z' (or 0, 1, 2), got {axis!r}")


def _require(ds: xr.Dataset, names: Sequence[str], what: str) -> None:
    missing = [n for n in names if n not in ds]
    if missing:
        raise KeyError(f"{what} needs the variables {list(names)}; missing {missing}")


def _box_params(ds: xr.Dataset) -> xr.DataArray:
    """Box as one ``(frame, box_param)`` array: lo (3), hi (3), tilt (3); NaN when unknown."""
    if "box_lo" not in ds or "box_hi" not in ds:
        like = ds["x"].isel(particle=0, drop=True) if "particle" in ds["x"].dims else ds["x"]
        nan = xr.full_like(like, np.nan, dtype=float)
        return xr.concat([nan] * 9, dim="box_param")
    names = ["box_lo", "box_hi"] + (["box_tilt"] if "box_tilt" in ds else [])
    if all(ds[n].chunks is None for n in names) and all(
            ds[n].dims in (("frame", "spatial"), ("frame", "tilt"), ("spatial",), ("tilt",))
            for n in names):
        values = [np.asarray(ds[n].values, dtype=float) for n in names]
        if len(values) == 2:
            values.append(np.zeros_like(values[0]))
        frame_dims = ["frame"] if "frame" in ds["box_lo"].dims else []
        return xr.DataArray(np.concatenate(values, axis=-1), dims=[*frame_dims, "box_param"])
    parts = [ds["box_lo"].rename(spatial="box_param"), ds["box_hi"].rename(spatial="box_param")]
    if "box_tilt" in ds:
        parts.append(ds["box_tilt"].rename(tilt="box_param"))
    else:
        parts.append(xr.zeros_like(ds["box_lo"]).rename(spatial="box_param"))
    parts = [p.drop_vars([c for c in p.coords if c != "frame"]) for p in parts]
    return xr.concat(parts, dim="box_param").astype(float)


def _make_box(params: np.ndarray, periodic: tuple[bool, bool, bool]) -> SimulationBox | None:
    params = np.asarray(params, dtype=float)
    if not np.all(np.isfinite(params[:6])):
        return None
    return SimulationBox.from_lohi(params[:3], params[3:6], params[6:9], periodic)


def _periodic(ds: xr.Dataset) -> tuple[bool, bool, bool]:
    return periodic_flags(ds.attrs.get("boundary"))


def _per_frame(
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
    :func:`xarray.apply_ufunc` with one task per chunk of frames.
    """
    kwargs = kwargs or {}
    loop_dims = [[d for d in a.dims if d not in core] for a, core in zip(arrays, core_dims,
                                                                            strict=True)]
    if all(a.chunks is None for a in arrays) and all(set(d) <= {"frame"} for d in loop_dims):
        values = [a.transpose(*loop, *core).values
                  for a, loop, core in zip(arrays, loop_dims, core_dims, strict=True)]
        framed = ["frame" in loop for loop in loop_dims]
        if not any(framed):
            out = np.asarray(func(*values, **kwargs), dtype=output_dtype)
            return xr.DataArray(out, dims=list(output_core_dims))
        n = next(a.sizes["frame"] for a, f in zip(arrays, framed, strict=True) if f)
        out = np.stack([np.asarray(func(*[v[k] if f else v for v, f in
                                          zip(values, framed, strict=True)], **kwargs),
                                   dtype=output_dtype) for k in range(n)]) if n else np.empty(
            (0, *[(output_sizes or {})[d] for d in output_core_dims]), dtype=output_dtype)
        first = next(a for a, f in zip(arrays, framed, strict=True) if f)
        coords = {k: c for k, c in first.coords.items() if set(c.dims) <= {"frame"}}
        return xr.DataArray(out, dims=["frame", *output_core_dims], coords=coords)
    return xr.apply_ufunc(
        func,
        *arrays,
        input_core_dims=[list(c) for c in core_dims],
        output_core_dims=[list(output_core_dims)],
        vectorize=True,
        dask="parallelized",
        output_dtypes=[output_dtype],
        dask_gufunc_kwargs={"output_sizes": output_sizes or {}, "allow_rechunk": True},
        kwargs=kwargs,
        keep_attrs=False,
    )


def _positions(ds: xr.Dataset) -> list[xr.DataArray]:
    _require(ds, _AXES, "this analysis")
    return [ds[a] for a in _AXES]


def _weights(ds: xr.Dataset, weights: str | None, what: str) -> xr.DataArray:
    """Per-particle weights: ``mass``, ``volume`` (from ``radius``) or ``None`` (all 1)."""
    present = ds["x"].notnull()
    if weights is None or weights == "number":
        return present.astype(float).where(present)
    if weights == "mass":
        if "mass" not in ds:
            raise KeyError(f"{what} with weights='mass' needs a 'mass' variable; "
                           "use weights='volume' or give mass")
        return ds["mass"].where(present)
    if weights == "volume":
        _require(ds, ["radius"], f"{what} with weights='volume'")
        return (4.0 / 3.0 * np.pi * ds["radius"] ** 3).where(present)
    raise ValueError(f"weights must be 'mass', 'volume' or None, got {weights!r}")


def _unwrapped(ds: xr.Dataset, unwrap: bool) -> list[xr.DataArray]:
    """x, y, z with image flags added along periodic dimensions (lazy)."""
    pos = _positions(ds)
    flags = _periodic(ds)
    if not unwrap or not any(flags) or not all(f"i{a}" in ds for a in _AXES):
        return pos
    if "box_lo" not in ds:
        return pos
    par = _box_params(ds)
    tilt = par.isel(box_param=slice(6, 9))
    # rows of the box matrix: a = (lx, 0, 0), b = (xy, ly, 0), c = (xz, yz, lz)
    lx = par.isel(box_param=3) - par.isel(box_param=0)
    ly = par.isel(box_param=4) - par.isel(box_param=1)
    lz = par.isel(box_param=5) - par.isel(box_param=2)
    xy, xz, yz = (tilt.isel(box_param=k) for k in range(3))
    img = [ds[f"i{a}"].where(ds["x"].notnull()).astype(float) if flags[k]
           else xr.zeros_like(ds["x"]) for k, a in enumerate(_AXES)]
    ix, iy, iz = img
    return [pos[0] + ix * lx + iy * xy + iz * xz, pos[1] + iy * ly + iz * yz, pos[2] + iz * lz]


def _frame_coords(ds: xr.Dataset, da: xr.DataArray) -> xr.DataArray:
    """Carry the per-frame coordinates (timestep, time, natoms) onto a result."""
    if "frame" not in da.dims:
        return da
    keep = {k: v for k, v in ds.coords.items() if v.dims == ("frame",)}
    return da.assign_coords(keep)


# -- lattices (known answers for tests and docs) --------------------------------------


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
    count = len(pos)
    shape = (n_frames, count)
    lo = np.asarray(origin, float)
    hi = lo + spacing * n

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
    coords = {"particle": np.arange(1, count + 1), "frame": np.arange(n_frames),
              "spatial": ["x", "y", "z"]}
    return xr.Dataset(data, coords=coords,
                      attrs={"boundary": boundary, "units_system": "si",
                             "source": f"granxr.analysis.structure.cubic_lattice({kind!r})"})


# -- radial distribution function ------------------------------------------------------


def _shell_integral(r: np.ndarray, wall_lengths: Sequence[float]) -> np.ndarray:
    """Integral of 4 pi s^2 gamma(s)/V ds from 0 to r for a box with walls of the given lengths.

    gamma(s)/V is the isotropic set covariance of the box divided by its
    volume, the average over directions u of the product of (1 - s |u_d| / L_d)
    over wall dimensions d (periodic dimensions contribute 1). With E|u_d| = 1/2,
    E|u_d u_e| = 2/(3 pi), E|u_x u_y u_z| = 1/(4 pi) this is a polynomial; it
    is exact for s up to the shortest wall length (Ohser & Stoyan, 1981).
    """
    inv = [1.0 / L for L in wall_lengths]
    c1 = 0.5 * sum(inv)
    c2 = 2.0 / (3.0 * np.pi) * sum(inv[a] * inv[b] for a in range(len(inv))
                                   for b in range(a + 1, len(inv)))
    c3 = (1.0 / (4.0 * np.pi)) * float(np.prod(inv)) if len(inv) == 3 else 0.0
    return (4.0 * np.pi * r**3 / 3.0 - c1 * np.pi * r**4 + c2 * 4.0 * np.pi * r**5 / 5.0
            - c3 * 2.0 * np.pi * r**6 / 3.0)


def _rdf_frame(x, y, z, box_par, type_a, type_b, *, edges, periodic, same):
    """Pair histogram of one frame normalised by the ideal-gas expectation."""
    from granxr.analysis.neighbors import find_pairs

    pos = np.stack([x, y, z], axis=1)
    ok = np.all(np.isfinite(pos), axis=1)
    box = _make_box(box_par, periodic)
    sel_a = ok & type_a
    sel_b = ok & type_b
    if same:
        pts = pos[sel_a]
        n_pairs = len(pts) * (len(pts) - 1) / 2.0
    else:
        keep = sel_a | sel_b
        pts = pos[keep]
        in_a, in_b = sel_a[keep], sel_b[keep]
        n_pairs = float(in_a.sum()) * float(in_b.sum()) - float((in_a & in_b).sum())
    if box is None:  # free space: the particles' bounding box with walls everywhere
        if len(pts) < 2:
            return np.full(len(edges) - 1, np.nan)
        lo, hi = pts.min(axis=0), pts.max(axis=0)
        box = SimulationBox.from_lohi(lo, np.where(hi > lo, hi, lo + 1.0), None, (False,) * 3)
    if n_pairs <= 0:
        return np.full(len(edges) - 1, np.nan)
    i, j, d = find_pairs(pts, box, edges[-1], sort=False)
    if not same:  # unordered pairs with one end in A and the other in B
        cross = (in_a[i] & in_b[j]).astype(float) + (in_b[i] & in_a[j]).astype(float)
        counts = np.histogram(d, bins=edges, weights=cross)[0]
    else:
        counts = np.histogram(d, bins=edges)[0].astype(float)
    walls = [box.lengths[k] for k in range(3) if not box.periodic[k]]
    if walls and box.is_triclinic:
        raise ValueError("rdf: the wall edge correction needs an orthogonal box; this triclinic "
                         "box has non-periodic dimensions")
    if walls and edges[-1] > min(walls):
        raise ValueError(f"r_max {edges[-1]:g} exceeds the shortest wall length {min(walls):g}: "
                         "the edge correction of the RDF holds only up to it")
    expected = n_pairs / box.volume * np.diff(_shell_integral(edges, walls))
    return counts / expected


def rdf(
    ds: xr.Dataset,
    *,
    r_max: float | None = None,
    bins: int = 100,
    types: tuple[int, int] | None = None,
) -> xr.DataArray:
    """Radial distribution function g(r) per frame, normalised so an ideal gas gives 1.

    Pair distances come from an O(N) cell-list search
    (:func:`granxr.analysis.neighbors.find_pairs`) with the minimum-image
    convention along periodic dimensions, triclinic boxes included. In wall
    dimensions the ideal-gas expectation uses the exact isotropic set
    covariance of the box (the translation edge correction of Ohser & Stoyan),
    so uniformly random points in a closed box also give g = 1 up to
    ``r_max <= min(wall lengths)`` (orthogonal boxes only: a triclinic box
    with non-periodic dimensions is refused).

    Parameters
    ----------
    ds : xarray.Dataset
        Particles Dataset with ``x``, ``y``, ``z`` (and ``type`` for ``types``).
        Without ``box_lo``/``box_hi`` the particles' bounding box is used.
    r_max : float, optional
        Largest distance. Default: a quarter of the smallest box width (read from
        the first frame). At most half a periodic width; at most the shortest
        wall length in wall dimensions.
    bins : int
        Number of equal-width bins in ``[0, r_max]``.
    types : (int, int), optional
        Partial RDF between particles of type ``a`` and type ``b``.

    Returns
    -------
    xarray.DataArray
        ``g(frame, r)``; ``r`` holds bin centres, ``r_edges`` (attr) the edges.

    Examples
    --------
    >>> ds = cubic_lattice("sc", cells=5, spacing=1.0)
    >>> g = rdf(ds, r_max=1.5, bins=5)  # first neighbours at 1.0, in the bin [0.9, 1.2)
    >>> g.isel(frame=0).round(2).values.tolist()
    [0.0, 0.0, 0.0, 1.45, 1.75]
    """
    _require(ds, _AXES, "rdf")
    periodic = _periodic(ds)
    if r_max is None:
        if "box_lo" not in ds:
            raise ValueError("rdf needs r_max when the Dataset has no box_lo/box_hi")
        first = _box_params(ds.isel(frame=0) if "frame" in ds.dims else ds).values
        r_max = 0.25 * float(np.min(_make_box(first, periodic).widths))
    r_max = float(r_max)
    if not r_max > 0:
        raise ValueError(f"r_max must be > 0, got {r_max}")
    bins = int(bins)
    if bins < 1:
        raise ValueError(f"bins must be >= 1, got {bins}")
    edges = np.linspace(0.0, r_max, bins + 1)
    if types is None:
        mask_a = mask_b = ds["x"].notnull()
        same = True
    else:
        _require(ds, ["type"], "rdf with types")
        a, b = (int(t) for t in types)
        mask_a, mask_b = ds["type"] == a, ds["type"] == b
        same = a == b
    g = _per_frame(
        _rdf_frame,
        [*_positions(ds), _box_params(ds), mask_a, mask_b],
        [["particle"]] * 3 + [["box_param"], ["particle"], ["particle"]],
        output_core_dims=["r"],
        output_sizes={"r": bins},
        kwargs={"edges": edges, "periodic": periodic, "same": same},
    )
    g = g.assign_coords(r=("r", 0.5 * (edges[1:] + edges[:-1]),
                           {"units": ds["x"].attrs.get("units", "m"), "long_name": "distance"}))
    g.attrs.update(long_name="radial distribution function", units="1",
                   r_edges=edges, types=str(types) if types is not None else "all")
    return _frame_coords(ds, g.rename("g"))


# -- centre of mass, radius of gyration -------------------------------------------------


def center_of_mass(
    ds: xr.Dataset, *, weights: Literal["mass", "volume"] | None = "mass", unwrap: bool = True
) -> xr.DataArray:
    """Centre of mass (or of volume, or of number) per frame.

    Parameters
    ----------
    ds : xarray.Dataset
        Particles Dataset with ``x``, ``y``, ``z`` and ``mass`` (or ``radius``).
    weights : {'mass', 'volume', None}
        ``'mass'`` uses the ``mass`` variable, ``'volume'`` the sphere volumes
        from ``radius``, ``None`` weighs every particle equally.
    unwrap : bool
        Add image flags (``ix``, ``iy``, ``iz``) along periodic dimensions first.

    Returns
    -------
    xarray.DataArray
        ``(frame, spatial)``.

    Examples
    --------
    >>> ds = cubic_lattice("sc", cells=2, spacing=1.0)
    >>> center_of_mass(ds, weights="volume").isel(frame=0).values.tolist()  # sites 0.25, 1.25
    [0.75, 0.75, 0.75]
    """
    w = _weights(ds, weights, "center_of_mass")
    pos = _unwrapped(ds, unwrap)
    total = w.sum("particle")
    parts = [(p * w).sum("particle") / total for p in pos]
    com = xr.concat(parts, dim="spatial").assign_coords(spatial=list(_AXES))
    com = com.transpose(*[d for d in com.dims if d != "spatial"], "spatial")
    com.attrs.update(long_name=f"centre of {weights or 'number'}",
                     units=ds["x"].attrs.get("units", "m"))
    return _frame_coords(ds, com.rename("center_of_mass"))


def radius_of_gyration(
    ds: xr.Dataset, *, weights: Literal["mass", "volume"] | None = "mass", unwrap: bool = True
) -> xr.DataArray:
    """Radius of gyration ``sqrt(sum w |r - r_c|^2 / sum w)`` per frame.

    Point particles are assumed (each particle's own moment is not added).

    Parameters
    ----------
    ds : xarray.Dataset
        Particles Dataset.
    weights : {'mass', 'volume', None}
        As in :func:`center_of_mass`.
    unwrap : bool
        Add image flags along periodic dimensions first.

    Returns
    -------
    xarray.DataArray
        ``(frame)``.

    Examples
    --------
    >>> ds = cubic_lattice("sc", cells=2, spacing=2.0)
    >>> round(float(radius_of_gyration(ds, weights=None)[0]), 6)  # corners of a cube of side 2
    1.732051
    """
    w = _weights(ds, weights, "radius_of_gyration")
    pos = _unwrapped(ds, unwrap)
    total = w.sum("particle")
    sq = None
    for p in pos:
        c = (p * w).sum("particle") / total
        term = ((p - c) ** 2 * w).sum("particle")
        sq = term if sq is None else sq + term
    rg = np.sqrt(sq / total)
    rg.attrs.update(long_name="radius of gyration", units=ds["x"].attrs.get("units", "m"))
    return _frame_coords(ds, rg.rename("radius_of_gyration"))


# -- packing fraction --------------------------------------------------------------------


def _aligned_axis(vector: Any, what: str) -> tuple[int, float]:
    """Index and sign of a coordinate axis given as a name or a unit vector."""
    if isinstance(vector, str | int | np.integer):
        return _axis_index(vector), 1.0
    v = np.asarray(vector, dtype=float)
    k = int(np.argmax(np.abs(v)))
    if not np.allclose(np.delete(v, k), 0.0):
        raise ValueError(f"packing_fraction needs a {what} aligned with x, y or z, got axis {v}")
    return k, float(np.sign(v[k]))


def _region_shape(region: Any) -> tuple[str, dict[str, Any]]:
    """Describe a granxr.regions region by its kind and parameters."""
    if region is None:
        return "simulation_box", {}
    kind = type(region).__name__.lower()
    if kind == "box":
        return "box", {"lo": np.asarray(region.lo, float), "hi": np.asarray(region.hi, float)}
    if kind == "slab":
        k, sign = _aligned_axis(region.axis, "Slab")
        lo, hi = sorted((sign * float(region.lo), sign * float(region.hi)))
        return "slab", {"axis": k, "lo": lo, "hi": hi}
    if kind == "cylinder":
        k, _ = _aligned_axis(region.axis, "Cylinder")
        center = np.asarray(region.center, float)
        half = float(getattr(region, "height", np.inf)) / 2.0
        return "cylinder", {"axis": k, "center": center, "radius": float(region.radius),
                            "lo": center[k] - half, "hi": center[k] + half}
    if kind == "sphere":
        return "sphere", {"center": np.asarray(region.center, float),
                          "radius": float(region.radius)}
    raise TypeError(
        f"packing_fraction supports None (the simulation box), Box, Slab, Cylinder and Sphere "
        f"regions, got {type(region).__name__}"
    )


def _images(pos: np.ndarray, rad: np.ndarray, box: SimulationBox | None,
            lo: np.ndarray, hi: np.ndarray):
    """Spheres and their periodic images that reach into the bounding box [lo, hi].

    Works in fractional coordinates, one periodic dimension after the other,
    so triclinic boxes and regions larger than the box are handled too.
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


def _region_bounds(kind: str, par: dict[str, Any]) -> tuple[np.ndarray, np.ndarray]:
    if kind == "box":
        return par["lo"], par["hi"]
    if kind == "sphere":
        return par["center"] - par["radius"], par["center"] + par["radius"]
    k = par["axis"]  # cylinder
    others = [d for d in range(3) if d != k]
    center = par["center"][others] if par["center"].size == 3 else par["center"]
    lo, hi = np.empty(3), np.empty(3)
    lo[others], hi[others] = center - par["radius"], center + par["radius"]
    lo[k], hi[k] = par["lo"], par["hi"]
    return lo, hi


def _inside_volume(pos, rad, kind, par, box):
    """Solid volume inside the region and the region's volume, for one frame."""
    if kind == "simulation_box":
        if box is None:
            raise ValueError("packing_fraction(region=None) needs box_lo/box_hi")
        if all(box.periodic):
            return float(_sphere_volume(rad).sum()), box.volume
        if box.is_triclinic:
            raise ValueError("packing_fraction(region=None) of a non-periodic triclinic box "
                             "is not supported; give a Box region")
        kind, par = "box", {"lo": box.origin, "hi": box.origin + box.lengths}
    if kind == "slab":
        if box is None:
            raise ValueError("a Slab region needs box_lo/box_hi for its extent")
        lo = box.origin.copy()
        hi = box.origin + box.lengths
        lo[par["axis"]], hi[par["axis"]] = par["lo"], par["hi"]
        kind, par = "box", {"lo": lo, "hi": hi}
    if kind == "cylinder" and not np.isfinite(par["hi"] - par["lo"]):
        if box is None:
            raise ValueError("an infinite Cylinder region needs box_lo/box_hi for its length")
        k = par["axis"]
        par = {**par, "lo": max(par["lo"], box.origin[k]),
               "hi": min(par["hi"], box.origin[k] + box.lengths[k])}
    pos, rad = _images(pos, rad, box, *_region_bounds(kind, par))
    if kind == "box":
        lo, hi = par["lo"], par["hi"]
        return float(_sphere_box_volume(pos, rad, lo, hi).sum()), float(np.prod(hi - lo))
    if kind == "cylinder":
        k = par["axis"]
        others = [d for d in range(3) if d != k]
        center = par["center"]
        center = center[others] if center.size == 3 else center
        radial = np.hypot(pos[:, others[0]] - center[0], pos[:, others[1]] - center[1])
        vol = _sphere_cylinder_volume(pos[:, k], radial, rad, par["radius"], par["lo"], par["hi"])
        return float(vol.sum()), np.pi * par["radius"] ** 2 * (par["hi"] - par["lo"])
    if kind == "sphere":
        vol = _sphere_sphere_volume(pos, rad, par["center"], par["radius"])
        return float(vol.sum()), float(_sphere_volume(par["radius"]))
    raise AssertionError(kind)


def _packing_frame(x, y, z, r, box_par, *, kind, par, periodic):
    pos = np.stack([x, y, z], axis=1)
    ok = np.all(np.isfinite(pos), axis=1) & np.isfinite(r)
    solid, volume = _inside_volume(pos[ok], r[ok], kind, par, _make_box(box_par, periodic))
    return solid / volume


def packing_fraction(ds: xr.Dataset, region: Any = None) -> xr.DataArray:
    """Solid volume fraction of a region per frame, spheres cut exactly by its boundary.

    A sphere that straddles the region's boundary counts with the exact
    volume of its inside part (closed form for slabs and spheres, a
    breakpoint-split Gauss–Legendre integral of closed-form slice areas for
    boxes and cylinders, accurate to ~1e-14 relative). Periodic images are
    included along periodic dimensions. Overlaps between particles are not
    subtracted (each sphere counts its own volume).

    Parameters
    ----------
    ds : xarray.Dataset
        Particles Dataset with ``x``, ``y``, ``z``, ``radius``.
    region : granxr.regions.Box, Slab, Cylinder or Sphere, optional
        The region; ``None`` is the simulation box of each frame. A ``Slab``
        spans the simulation box in its two other dimensions, an infinite
        ``Cylinder`` its length along the axis. Slabs and cylinders must be
        aligned with x, y or z; half-spaces (``Plane``) and combinations are
        refused.

    Returns
    -------
    xarray.DataArray
        ``(frame)``, dimensionless.

    Examples
    --------
    >>> ds = cubic_lattice("sc", cells=3)
    >>> round(float(packing_fraction(ds)[0]), 6)  # pi / 6
    0.523599
    """
    _require(ds, [*_AXES, "radius"], "packing_fraction")
    kind, par = _region_shape(region)
    phi = _per_frame(
        _packing_frame,
        [*_positions(ds), ds["radius"], _box_params(ds)],
        [["particle"]] * 4 + [["box_param"]],
        kwargs={"kind": kind, "par": par, "periodic": _periodic(ds)},
    )
    phi.attrs.update(long_name="packing fraction", units="1", region=repr(region))
    return _frame_coords(ds, phi.rename("packing_fraction"))


# -- density profile -----------------------------------------------------------------------


def _profile_frame(c, r, w, box_par, *, axis, edges, quantity, periodic):
    box = _make_box(box_par, periodic)
    ok = np.isfinite(c) & np.isfinite(w)
    c, r, w = c[ok], r[ok], w[ok]
    if box is None:
        area = np.nan
    else:
        area = box.volume / box.lengths[axis]
    widths = np.diff(edges)
    if quantity == "volume_fraction":
        if box is not None and box.periodic[axis]:  # spheres reaching across the periodic face
            length = box.lengths[axis]
            lo = box.origin[axis]
            low, high = c - r < lo, c + r > lo + length
            c = np.concatenate([c, c[low] + length, c[high] - length])
            r = np.concatenate([r, r[low], r[high]])
        total = _slab_split(c, r, edges)
    else:
        total = np.histogram(c, bins=edges, weights=w)[0]
    return total / (widths * area)


def _slab_split(c: np.ndarray, r: np.ndarray, edges: np.ndarray) -> np.ndarray:
    """Exact volume of the spheres in every slab between consecutive edges.

    Only the edges that cut a sphere are evaluated: a sphere adds the volume
    below each such edge to the slab under it and removes it from the slab
    above, and its whole volume to the slab holding its top.
    """
    nb = len(edges) - 1
    first = np.searchsorted(edges, c - r, side="right")  # first edge above the bottom
    last = np.searchsorted(edges, c + r, side="left")  # first edge at or above the top
    full = 4.0 / 3.0 * np.pi * r**3
    top = last - 1
    total = np.bincount(top[(top >= 0) & (top < nb)],
                        weights=full[(top >= 0) & (top < nb)], minlength=nb)[:nb]
    count = np.maximum(last - first, 0)
    sphere = np.repeat(np.arange(len(r)), count)
    edge = np.repeat(first - np.concatenate([[0], np.cumsum(count)[:-1]]), count)
    edge = edge + np.arange(int(count.sum()))
    below = _sphere_slab_volume(c[sphere], r[sphere], -np.inf, edges[edge])
    for shift, sign in ((-1, 1.0), (0, -1.0)):
        b = edge + shift
        ok = (b >= 0) & (b < nb)
        total += sign * np.bincount(b[ok], weights=below[ok], minlength=nb)[:nb]
    return total


def density_profile(
    ds: xr.Dataset,
    axis: str = "z",
    *,
    bins: int | Sequence[float] = 50,
    range: tuple[float, float] | None = None,
    quantity: Literal["number", "mass", "volume_fraction"] = "number",
) -> xr.DataArray:
    """Profile of number density, mass density or solid volume fraction along an axis.

    Bins are slabs perpendicular to ``axis`` spanning the simulation box in
    the other two dimensions (their area is the box volume divided by its
    length along ``axis``). ``number`` and ``mass`` count particle centres;
    ``volume_fraction`` splits each sphere exactly between the slabs it cuts.

    Parameters
    ----------
    ds : xarray.Dataset
        Particles Dataset with the coordinate of ``axis`` (``radius`` for
        ``volume_fraction``, ``mass`` for ``mass``) and ``box_lo``/``box_hi``.
    axis : {'x', 'y', 'z'}
        Direction of the profile.
    bins : int or sequence of float
        Number of equal bins over ``range``, or the bin edges.
    range : (float, float), optional
        Default: the box extent along ``axis`` in the first frame.
    quantity : {'number', 'mass', 'volume_fraction'}
        Particles per unit volume (m-3), kg m-3, or dimensionless.

    Returns
    -------
    xarray.DataArray
        ``(frame, <axis>_bin)`` with bin centres as coordinate and edges in attrs.

    Examples
    --------
    >>> ds = cubic_lattice("sc", cells=4, spacing=1.0)
    >>> prof = density_profile(ds, "z", bins=4, quantity="volume_fraction")
    >>> prof.isel(frame=0).round(6).values.tolist()
    [0.523599, 0.523599, 0.523599, 0.523599]
    """
    k = _axis_index(axis)
    name = _AXES[k]
    if quantity not in ("number", "mass", "volume_fraction"):
        raise ValueError(
            f"quantity must be 'number', 'mass' or 'volume_fraction', got {quantity!r}")
    if np.ndim(bins) == 0:
        if range is None:
            if "box_lo" not in ds:
                raise ValueError("density_profile needs range= when the Dataset has no box")
            first = _box_params(ds.isel(frame=0) if "frame" in ds.dims else ds).values
            range = (float(first[k]), float(first[3 + k]))
        edges = np.linspace(range[0], range[1], int(bins) + 1)
    else:
        edges = np.asarray(bins, dtype=float)
    if quantity == "mass":
        _require(ds, ["mass"], "density_profile(quantity='mass')")
        w = ds["mass"]
    else:
        w = xr.ones_like(ds[name]).where(ds[name].notnull())
    rad = ds["radius"] if quantity == "volume_fraction" else xr.zeros_like(ds[name])
    if quantity == "volume_fraction":
        _require(ds, ["radius"], "density_profile(quantity='volume_fraction')")
    dim = f"{name}_bin"
    prof = _per_frame(
        _profile_frame,
        [ds[name], rad, w, _box_params(ds)],
        [["particle"]] * 3 + [["box_param"]],
        output_core_dims=[dim],
        output_sizes={dim: len(edges) - 1},
        kwargs={"axis": k, "edges": edges, "quantity": quantity, "periodic": _periodic(ds)},
    )
    units = {"number": "m-3", "mass": "kg m-3", "volume_fraction": "1"}[quantity]
    prof = prof.assign_coords({dim: (dim, 0.5 * (edges[1:] + edges[:-1]),
                                     {"units": ds[name].attrs.get("units", "m")})})
    prof.attrs.update(long_name=f"{quantity.replace('_', ' ')} profile along {name}",
                      units=units, bin_edges=edges)
    return _frame_coords(ds, prof.rename(f"{quantity}_profile"))


# -- angle of repose ------------------------------------------------------------------------


def _repose_frame(x, y, z, r, *, up, kind, along, center, bins, fit):
    pos = np.stack([x, y, z], axis=1)
    ok = np.all(np.isfinite(pos), axis=1) & np.isfinite(r)
    pos, r = pos[ok], r[ok]
    if len(r) < 3:
        return np.nan
    height = pos[:, up] + r
    horizontal = [d for d in range(3) if d != up]
    if kind == "conical":
        c = (np.asarray(center, float) if center is not None
             else pos[:, horizontal].mean(axis=0))
        dist = np.hypot(pos[:, horizontal[0]] - c[0], pos[:, horizontal[1]] - c[1])
    else:
        c = float(center) if center is not None else float(pos[:, along].mean())
        dist = np.abs(pos[:, along] - c)
    extent = dist.max()
    edges = np.linspace(0.0, extent, bins + 1)
    which = np.clip(np.searchsorted(edges, dist, side="right") - 1, 0, bins - 1)
    top = np.full(bins, -np.inf)
    np.maximum.at(top, which, height)
    mids = 0.5 * (edges[1:] + edges[:-1])
    use = (mids >= fit[0] * extent) & (mids <= fit[1] * extent) & np.isfinite(top)
    if use.sum() < 2:
        return np.nan
    slope = np.polyfit(mids[use], top[use], 1)[0]
    return float(np.degrees(np.arctan(-slope)))


def angle_of_repose(
    ds: xr.Dataset,
    *,
    axis: str = "z",
    kind: Literal["conical", "planar"] = "conical",
    along: str = "x",
    center: Sequence[float] | float | None = None,
    bins: int = 20,
    fit: tuple[float, float] = (0.2, 0.8),
) -> xr.DataArray:
    """Angle of repose of a heap from its free surface, per frame (degrees).

    The heap is cut into bins of horizontal distance from its axis (radial
    for a ``conical`` heap, along ``along`` for a ``planar`` (quasi-2-D)
    heap); the surface height of a bin is the highest ``z + radius`` in it. A
    straight line fitted to the surface over the fraction ``fit`` of the heap's
    extent (leaving out the rounded top and the toe) gives the angle
    ``arctan(-slope)``.

    Parameters
    ----------
    ds : xarray.Dataset
        Particles Dataset with ``x``, ``y``, ``z``, ``radius``.
    axis : {'x', 'y', 'z'}
        Vertical axis (against gravity).
    kind : {'conical', 'planar'}
        Heap shape.
    along : {'x', 'y', 'z'}
        For a planar heap, the horizontal axis along which it slopes.
    center : sequence of 2 float, or float, optional
        Heap axis (horizontal coordinates; one value for planar heaps).
        Default: the mean horizontal position of the particles.
    bins : int
        Number of distance bins.
    fit : (float, float)
        Fraction of the extent over which the surface is fitted.

    Returns
    -------
    xarray.DataArray
        ``(frame)`` in degrees.

    Examples
    --------
    >>> import numpy as np, xarray as xr
    >>> rng = np.random.default_rng(0)
    >>> p = rng.uniform(-1, 1, (20000, 3)) * [1, 1, 0.58]
    >>> cone = p[p[:, 2] >= 0]
    >>> cone = cone[cone[:, 2] <= (1 - np.hypot(cone[:, 0], cone[:, 1])) * np.tan(np.radians(30))]
    >>> ds = xr.Dataset({k: (("frame", "particle"), cone[None, :, i])
    ...                  for i, k in enumerate("xyz")})
    >>> ds["radius"] = xr.zeros_like(ds.x)
    >>> round(float(angle_of_repose(ds)[0]))
    30
    """
    up = _axis_index(axis)
    if kind not in ("conical", "planar"):
        raise ValueError(f"kind must be 'conical' or 'planar', got {kind!r}")
    ang = _per_frame(
        _repose_frame,
        [*_positions(ds), ds["radius"] if "radius" in ds else xr.zeros_like(ds["x"])],
        [["particle"]] * 4,
        kwargs={"up": up, "kind": kind, "along": _axis_index(along), "center": center,
                "bins": int(bins), "fit": tuple(fit)},
    )
    ang.attrs.update(long_name="angle of repose", units="degree")
    return _frame_coords(ds, ang.rename("angle_of_repose"))


# -- exact volumes of spheres cut by boxes, slabs, cylinders and spheres ---------------------
#
# A sphere cut by an axis-aligned box or cylinder is integrated slice by slice
# along one axis: each slice is a disc cut by a rectangle or by a disc, whose
# area has a closed form. The integrand is smooth between the heights where
# the disc starts or stops touching an edge or a corner; those heights split
# the interval. On every piece the substitution t = R sin(phi) keeps the slice
# radius analytic and a cosine map removes the square-root behaviour at the
# piece's ends, so Gauss–Legendre converges exponentially (relative error
# ~1e-13 with 16 nodes). Spheres wholly inside or outside are not integrated.

_NODES = 16
_theta, _gauss_w = np.polynomial.legendre.leggauss(_NODES)
# Gauss nodes on theta in [0, pi], mapped to u = (1 - cos theta) / 2 in [0, 1]
_THETA = (_theta + 1.0) * np.pi / 2.0
_U = (1.0 - np.cos(_THETA)) / 2.0
_DU = np.sin(_THETA) / 2.0 * _gauss_w * np.pi / 2.0
_FIXED_SPLITS = np.sin(np.linspace(-np.pi / 2, np.pi / 2, 9)[1:-1])


def _sphere_volume(radius: np.ndarray) -> np.ndarray:
    return 4.0 / 3.0 * np.pi * np.asarray(radius, dtype=float) ** 3


def _antideriv(x: np.ndarray, rho: np.ndarray) -> np.ndarray:
    """Integral of sqrt(rho^2 - t^2) dt from 0 to x, for |x| <= rho."""
    with np.errstate(invalid="ignore", divide="ignore"):
        s = np.sqrt(np.maximum(rho**2 - x**2, 0.0))
        ratio = np.where(rho > 0, np.clip(x / np.where(rho > 0, rho, 1.0), -1.0, 1.0), 0.0)
    return 0.5 * (x * s + rho**2 * np.arcsin(ratio))


def _disc_quadrant(X: np.ndarray, Y: np.ndarray, rho: np.ndarray) -> np.ndarray:
    """Area of the disc (centre 0, radius rho) with x <= X and y <= Y."""
    Xc = np.clip(X, -rho, rho)
    Yc = np.clip(Y, -rho, rho)
    w = np.sqrt(np.maximum(rho**2 - Yc**2, 0.0))  # |x| where the line y = Y meets the circle

    def F(x):
        return _antideriv(x, rho)

    upper = Yc >= 0
    # |x| >= w: the whole chord (2 s) counts when Y >= 0, nothing when Y < 0
    left_hi = np.minimum(Xc, -w)
    left = np.where(upper, 2.0 * (F(left_hi) - F(-rho)), 0.0)
    mid_hi = np.clip(Xc, -w, w)
    mid = Yc * (mid_hi + w) + F(mid_hi) - F(-w)  # chord from -s to Y
    right_hi = np.maximum(Xc, w)
    right = np.where(upper, 2.0 * (F(right_hi) - F(w)), 0.0)
    return left + mid + right


def _disc_rectangle_area(x0, x1, y0, y1, rho):
    """Area of the disc (centre 0, radius rho) inside [x0, x1] x [y0, y1]."""
    q = _disc_quadrant
    return q(x1, y1, rho) - q(x0, y1, rho) - q(x1, y0, rho) + q(x0, y0, rho)


def _disc_disc_area(d, rho, rc):
    """Area of the intersection of two discs of radii rho and rc whose centres are d apart."""
    d, rho, rc = np.broadcast_arrays(np.asarray(d, float), np.asarray(rho, float),
                                     np.asarray(rc, float))
    small = np.minimum(rho, rc)
    out = np.where(d <= np.abs(rc - rho), np.pi * small**2, 0.0)
    lens = (d > np.abs(rc - rho)) & (d < rho + rc)
    if np.any(lens):
        dl, rl, cl = d[lens], rho[lens], rc[lens]
        a1 = np.arccos(np.clip((dl**2 + rl**2 - cl**2) / (2 * dl * rl), -1, 1))
        a2 = np.arccos(np.clip((dl**2 + cl**2 - rl**2) / (2 * dl * cl), -1, 1))
        k = (-dl + rl + cl) * (dl + rl - cl) * (dl - rl + cl) * (dl + rl + cl)
        out = out.copy()
        out[lens] = rl**2 * a1 + cl**2 * a2 - 0.5 * np.sqrt(np.maximum(k, 0.0))
    return out


def _integrate(area, radius, t_lo, t_hi, breaks):
    """Integrate ``area(t)`` (t relative to the sphere centre) over [t_lo, t_hi] per sphere.

    ``area`` takes t of shape (M, P, n) and returns the slice areas; ``breaks``
    (M, K) are heights where the integrand has a kink (NaN: none). The
    integral runs over phi with t = R sin(phi), which keeps the slice radius
    R cos(phi) analytic up to the poles.
    """
    breaks = np.where(np.isnan(breaks), t_hi[:, None], breaks)
    # fixed splits in phi keep complex singularities (tangencies just outside the sphere) far
    # from every piece relative to its length
    breaks = np.concatenate([breaks, radius[:, None] * _FIXED_SPLITS[None, :]], axis=1)
    pts = np.sort(np.concatenate([t_lo[:, None], t_hi[:, None],
                                  np.clip(breaks, t_lo[:, None], t_hi[:, None])], axis=1), axis=1)
    phi = np.arcsin(np.clip(pts / radius[:, None], -1.0, 1.0))
    a, b = phi[:, :-1, None], phi[:, 1:, None]
    p = a + (b - a) * _U
    r = radius[:, None, None]
    return np.sum(area(r * np.sin(p)) * r * np.cos(p) * (b - a) * _DU, axis=(1, 2))


def _heights(radius, d):
    """Heights t = +-sqrt(R^2 - d^2) where a slice disc has radius |d| (NaN when |d| >= R)."""
    with np.errstate(invalid="ignore"):
        h = np.sqrt(radius[:, None] ** 2 - d**2)
    h = np.where(np.abs(d) < radius[:, None], h, np.nan)
    return np.concatenate([h, -h], axis=1)


def _sphere_box_volume(centers, radius, lo, hi):
    """Volume of each sphere inside the axis-aligned box [lo, hi] (exact)."""
    c = np.asarray(centers, float).reshape(-1, 3)
    r = np.asarray(radius, float).reshape(-1)
    lo = np.asarray(lo, float)
    hi = np.asarray(hi, float)
    out = np.zeros(len(r))
    inside = np.all((c - r[:, None] >= lo) & (c + r[:, None] <= hi), axis=1)
    out[inside] = _sphere_volume(r[inside])
    touching = ~inside & np.all((c + r[:, None] > lo) & (c - r[:, None] < hi), axis=1)
    # spheres cut along one axis only (most of them) are slab pieces: closed form
    cut_axes = (c - r[:, None] < lo) | (c + r[:, None] > hi)
    one_axis = touching & (cut_axes.sum(axis=1) == 1)
    if np.any(one_axis):
        k = np.argmax(cut_axes[one_axis], axis=1)
        out[one_axis] = _sphere_slab_volume(c[one_axis, k], r[one_axis], lo[k], hi[k])
    touching &= ~one_axis
    if np.any(touching):
        ct, rt = c[touching], r[touching]
        x0, x1 = lo[0] - ct[:, 0], hi[0] - ct[:, 0]
        y0, y1 = lo[1] - ct[:, 1], hi[1] - ct[:, 1]
        t_lo = np.clip(lo[2] - ct[:, 2], -rt, rt)
        t_hi = np.clip(hi[2] - ct[:, 2], -rt, rt)
        edges = np.stack([x0, x1, y0, y1], axis=1)
        corners = np.sqrt(np.stack([x0**2 + y0**2, x0**2 + y1**2,
                                    x1**2 + y0**2, x1**2 + y1**2], axis=1))
        breaks = np.concatenate([_heights(rt, edges), _heights(rt, corners)], axis=1)
        sl = (slice(None), None, None)

        def area(t):
            rho = np.sqrt(np.maximum(rt[sl] ** 2 - t**2, 0.0))
            return _disc_rectangle_area(x0[sl], x1[sl], y0[sl], y1[sl], rho)

        out[touching] = _integrate(area, rt, t_lo, t_hi, breaks)
    return out


def _sphere_slab_volume(coord, radius, lo, hi):
    """Volume of each sphere between the planes ``lo <= coord <= hi`` (closed form)."""
    c = np.asarray(coord, float)
    r = np.asarray(radius, float)
    a = np.clip(lo - c, -r, r)
    b = np.clip(hi - c, -r, r)
    return np.pi * (r**2 * (b - a) - (b**3 - a**3) / 3.0)


def _sphere_cylinder_volume(axial, radial_distance, radius, cyl_radius, lo, hi):
    """Volume of each sphere inside a cylinder (exact).

    ``axial`` is the centre coordinate along the cylinder axis, ``radial_distance``
    the distance of the centre from the axis.
    """
    z = np.asarray(axial, float).reshape(-1)
    d = np.asarray(radial_distance, float).reshape(-1)
    r = np.asarray(radius, float).reshape(-1)
    out = np.zeros(len(r))
    inside = (d + r <= cyl_radius) & (z - r >= lo) & (z + r <= hi)
    out[inside] = _sphere_volume(r[inside])
    touching = ~inside & (d - r < cyl_radius) & (z + r > lo) & (z - r < hi)
    if np.any(touching):
        zt, dt, rt = z[touching], d[touching], r[touching]
        t_lo = np.clip(lo - zt, -rt, rt)
        t_hi = np.clip(hi - zt, -rt, rt)
        kinks = np.stack([np.abs(cyl_radius - dt), cyl_radius + dt], axis=1)
        breaks = _heights(rt, kinks)
        sl = (slice(None), None, None)

        def area(t):
            rho = np.sqrt(np.maximum(rt[sl] ** 2 - t**2, 0.0))
            return _disc_disc_area(dt[sl], rho, cyl_radius)

        out[touching] = _integrate(area, rt, t_lo, t_hi, breaks)
    return out


def _sphere_sphere_volume(centers, radius, center, big_radius):
    """Volume of each sphere inside the sphere (``center``, ``big_radius``) (closed form)."""
    c = np.asarray(centers, float).reshape(-1, 3)
    r = np.asarray(radius, float).reshape(-1)
    R = float(big_radius)
    d = np.linalg.norm(c - np.asarray(center, float), axis=1)
    small = np.minimum(r, R)
    out = np.where(d <= np.abs(R - r), _sphere_volume(small), 0.0)
    lens = (d > np.abs(R - r)) & (d < R + r)
    dl, rl = d[lens], r[lens]
    out[lens] = (np.pi * (R + rl - dl) ** 2
                 * (dl**2 + 2 * dl * rl - 3 * rl**2 + 2 * dl * R + 6 * rl * R - 3 * R**2)
                 / (12 * dl))
    return out
