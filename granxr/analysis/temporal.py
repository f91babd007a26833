"""Time series of a trajectory: MSD, kinetic energy, granular temperature, flow, wall collisions.

PyGran's ``Temporal`` features, as pure functions returning ``(frame)``-indexed
xarray objects. They are lazy over frames on dask-backed Datasets: values
that link two frames (displacements, crossings, new contacts) use
:meth:`xarray.DataArray.shift` / ``diff`` / ``cumsum``, which dask evaluates
chunk by chunk. Particles that appear or disappear (NaN in a frame) are left
out of every quantity for the frames where they are absent; quantities that
link two frames count only particles present in both.

Examples
--------
>>> from granxr.testing import make_trajectory
>>> from granxr.analysis.temporal import kinetic_energy
>>> ds = make_trajectory(n_particles=10, n_frames=3, seed=0)
>>> sorted(kinetic_energy(ds).data_vars)
['rotational', 'total', 'translational']
"""

from __future__ import annotations

import warnings
from collections.abc import Callable, Mapping
from typing import Any, Literal

import numpy as np
import xarray as xr

from granxr.analysis import _frames as fr

__all__ = [
    "msd",
    "kinetic_energy",
    "granular_temperature",
    "flow_rate",
    "series",
    "wall_collisions",
]


def _minimum_image_frame(dx, dy, dz, box_par, *, periodic):
    d = np.stack([dx, dy, dz], axis=-1)
    box = fr.make_box(box_par, periodic)
    if box is None or not any(periodic):
        return d
    ok = np.all(np.isfinite(d), axis=1)
    out = np.full_like(d, np.nan)
    out[ok] = box.minimum_image(d[ok])
    return out


def _step_displacements(ds: xr.Dataset) -> xr.DataArray:
    """Minimum-image displacement from the previous frame, ``(frame, particle, spatial)``.

    Frame 0 holds zeros (NaN for absent particles).
    """
    pos = fr.coordinates(ds)
    steps = [p - p.shift(frame=1) for p in pos]
    params = fr.box_params(ds)
    n = ds.sizes["particle"]
    out = xr.apply_ufunc(
        _minimum_image_frame,
        *steps,
        params,
        input_core_dims=[["particle"]] * 3 + [["box_param"]],
        output_core_dims=[["particle", "spatial"]],
        vectorize=True,
        dask="parallelized",
        output_dtypes=[float],
        dask_gufunc_kwargs={"output_sizes": {"particle": n, "spatial": 3}, "allow_rechunk": True},
        kwargs={"periodic": fr.periodic(ds)},
    )
    # a track starts (step 0) where a particle first appears; after a gap (absent, then back)
    # the displacement over the gap is unknown, so the step is NaN and the track ends
    present = pos[0].notnull()
    before = present.shift(frame=1, fill_value=False)
    seen = present.astype(int).cumsum("frame").shift(frame=1, fill_value=0) > 0
    start = present & ~seen
    return out.where(~start, 0.0).where(present & (before | start))


def msd(
    ds: xr.Dataset,
    *,
    reference: int | None = None,
    method: Literal["auto", "images", "minimum_image", "direct"] = "auto",
) -> xr.DataArray:
    """Mean squared displacement from each particle's reference position, per frame.

    By default each particle's reference is the first frame it is present in,
    so particles inserted after frame 0 (LIGGGHTS writes step 0 before the
    insertion, often with no atoms) count from their insertion on. With
    ``reference=k`` every particle is measured from frame ``k`` and only
    particles present in frame ``k`` count. A result with no value at all
    (no particle present in the reference frame and a later one) warns with a
    ``RuntimeWarning`` (checked on numpy-backed data; a dask-backed result is
    not computed to check it).

    Parameters
    ----------
    ds : xarray.Dataset
        Particles Dataset aligned by id (``particle`` follows one grain).
    reference : int, optional
        Positional index of a common reference frame. Default: each
        particle's first frame (the mean at frame k then mixes displacements
        over different times when particles are inserted over time).
    method : {'auto', 'images', 'minimum_image', 'direct'}
        ``'images'``: unwrap with the image flags ``ix, iy, iz``.
        ``'minimum_image'``: add up minimum-image displacements between
        consecutive frames (needs a step smaller than half the box); a particle
        that disappears and comes back drops out from then on (its
        displacement over the gap is unknown). ``'direct'``: plain
        differences (no periodic correction). ``'auto'`` picks ``'images'``
        in periodic boxes with image flags, ``'minimum_image'`` in periodic
        boxes without them, ``'direct'`` otherwise.

    Returns
    -------
    xarray.DataArray
        ``(frame)`` in m2; the mean is over particles present in both frames.

    Examples
    --------
    >>> from granxr.testing import make_trajectory
    >>> ds = make_trajectory(n_particles=5, n_frames=3, seed=0)  # straight lines
    >>> m = msd(ds)
    >>> v2 = float((ds.vx[0]**2 + ds.vy[0]**2 + ds.vz[0]**2).mean())
    >>> bool(abs(float(m[2]) - v2 * float(ds.time[2])**2) < 1e-15)
    True
    """
    if "id" in ds and "particle" in ds.dims:
        raise ValueError("msd needs a trajectory aligned by id (align='id'), not by row")
    if method not in ("auto", "images", "minimum_image", "direct"):
        raise ValueError(
            f"method must be 'auto', 'images', 'minimum_image' or 'direct', got {method!r}"
        )
    periodic = any(fr.periodic(ds))
    has_images = all(f"i{a}" in ds for a in fr.AXES)
    if method == "auto":
        method = ("images" if has_images else "minimum_image") if periodic else "direct"
    if method == "images":
        fr.require_variables(ds, ["ix", "iy", "iz"], "msd(method='images')")
        pos = fr.unwrapped(ds, True)
    elif method == "minimum_image":
        steps = _step_displacements(ds)
        travelled = steps.cumsum("frame", skipna=False)
        pos = [travelled.isel(spatial=k) for k in range(3)]
    else:
        pos = fr.coordinates(ds)
    # drop non-index coordinates: comparing lazy ones while aligning would compute them
    pos = [p.reset_coords(drop=True) for p in pos]
    if reference is None:
        # each particle's first frame: present there and in no frame before
        present = pos[0].notnull()
        first = present & (present.astype(int).cumsum("frame") == 1)
        refs = [p.where(first).sum("frame", min_count=1) for p in pos]
        described = "first frame of each particle"
    else:
        n = ds.sizes["frame"]
        if not -n <= int(reference) < n:
            raise ValueError(f"reference must be a frame index in [{-n}, {n}), got {reference}")
        refs = [p.isel(frame=int(reference), drop=True) for p in pos]
        described = f"frame {int(reference)}"
    sq = sum((p - r) ** 2 for p, r in zip(pos, refs, strict=True))
    out = sq.mean("particle", skipna=True)
    out.attrs.update(
        long_name="mean squared displacement", units="m2", method=method, reference=described
    )
    out = out.drop_vars([c for c in out.coords if c not in ("frame",)], errors="ignore")
    if out.chunks is None and not np.isfinite(out.values).any():
        source = ds.attrs.get("source")
        where = f"{source}: " if source else ""
        warnings.warn(
            f"{where}msd is NaN in every frame: "
            + (
                f"no particle is present in the reference frame {int(reference)} (an empty "
                "frame? reference=None measures each particle from its first frame)"
                if reference is not None
                else "no particle is present in any frame"
            ),
            RuntimeWarning,
            stacklevel=2,
        )
    return fr.frame_coords(ds, out.rename("msd"))


def _mass(ds: xr.Dataset, density: float | None, what: str) -> xr.DataArray:
    return fr.particle_mass(
        ds, what, density=density, hint="or a 'density' variable, or give density= (with 'radius')"
    )


def kinetic_energy(
    ds: xr.Dataset, *, density: float | None = None, rotational: bool | None = None
) -> xr.Dataset:
    """Translational and rotational kinetic energy of all particles, per frame.

    ``translational = sum m |v|^2 / 2`` and, for solid spheres (moment of
    inertia ``2/5 m R^2``), ``rotational = sum I |omega|^2 / 2``.

    Parameters
    ----------
    ds : xarray.Dataset
        Particles Dataset with ``vx, vy, vz`` and ``mass`` (or ``radius`` and
        ``density=``); ``omegax, omegay, omegaz`` and ``radius`` for the
        rotational part.
    density : float, optional
        Particle density when there is no ``mass`` variable.
    rotational : bool, optional
        Include the rotational energy; default: when angular velocities exist.

    Returns
    -------
    xarray.Dataset
        ``translational``, ``rotational`` (when included) and ``total``, in J,
        each ``(frame)``.

    Examples
    --------
    >>> from granxr.testing import make_trajectory
    >>> ds = make_trajectory(n_particles=4, n_frames=1, seed=0)
    >>> ke = kinetic_energy(ds)
    >>> direct = float((0.5 * ds.mass * (ds.vx**2 + ds.vy**2 + ds.vz**2)).sum())
    >>> bool(abs(float(ke.translational[0]) - direct) <= 1e-12 * direct)
    True
    """
    fr.require_variables(ds, ["vx", "vy", "vz"], "kinetic_energy")
    m = _mass(ds, density, "kinetic_energy")
    omegas = ["omegax", "omegay", "omegaz"]
    has_omega = all(w in ds for w in omegas)
    if rotational is None:
        rotational = has_omega and "radius" in ds
    v, mv = ds.variables, m.variable  # arithmetic on Variables: see fr.summed_coords
    v2 = v["vx"] ** 2 + v["vy"] ** 2 + v["vz"] ** 2
    out = {"translational": (0.5 * mv * v2).sum("particle", skipna=True)}
    operands = [v["vx"], v["vy"], v["vz"], mv]
    total = out["translational"]
    if rotational:
        fr.require_variables(ds, [*omegas, "radius"], "kinetic_energy(rotational=True)")
        w2 = v["omegax"] ** 2 + v["omegay"] ** 2 + v["omegaz"] ** 2
        inertia = 0.4 * mv * v["radius"] ** 2
        out["rotational"] = (0.5 * inertia * w2).sum("particle", skipna=True)
        operands += [v[w] for w in omegas] + [v["radius"]]
        total = total + out["rotational"]
    out["total"] = total
    for key, var in out.items():
        out[key] = var.copy(deep=False)  # total may be translational itself: own attrs
        out[key].attrs = {"units": "J", "long_name": f"{key} kinetic energy"}
    return xr.Dataset(out, coords=fr.summed_coords(ds, operands))


def granular_temperature(
    ds: xr.Dataset, *, weights: Literal["mass"] | None = None, density: float | None = None
) -> xr.DataArray:
    """Granular temperature ``T = <|v - <v>|^2> / 3`` per frame (m2 s-2).

    Velocity fluctuations are taken about the mean velocity of the frame
    (mass-weighted when ``weights="mass"``), so a uniformly moving bed has
    T = 0.

    Parameters
    ----------
    ds : xarray.Dataset
        Particles Dataset with ``vx, vy, vz``.
    weights : {'mass', None}
        Mass-weighted means (``mass`` variable or ``density``) or equal weights.
    density : float, optional
        Particle density when weighting by mass without a ``mass`` variable.

    Returns
    -------
    xarray.DataArray
        ``(frame)``.

    Examples
    --------
    >>> import numpy as np, xarray as xr
    >>> v = xr.DataArray([[1.0, -1.0]], dims=("frame", "particle"))
    >>> ds = xr.Dataset({"vx": v, "vy": v * 0, "vz": v * 0 + 5.0})
    >>> float(granular_temperature(ds)[0])  # fluctuation +-1 along x only
    0.3333333333333333
    """
    fr.require_variables(ds, ["vx", "vy", "vz"], "granular_temperature")
    v = ds.variables  # arithmetic on Variables: see fr.summed_coords
    present = v["vx"].notnull()
    operands = [v["vx"], v["vy"], v["vz"]]
    if weights == "mass":
        m = _mass(ds, density, "granular_temperature").variable
        operands.append(m)
        w = m.where(present)
    elif weights is None:
        w = present.astype(float).where(present)
    else:
        raise ValueError(f"weights must be 'mass' or None, got {weights!r}")
    total = fr.particle_sum(w)
    fluct = 0
    for c in ("vx", "vy", "vz"):
        mean = fr.particle_sum(v[c] * w) / total
        fluct = fluct + fr.particle_sum((v[c] - mean) ** 2 * w)
    temp = fluct / (3.0 * total)
    temp.attrs = {"units": "m2 s-2", "long_name": "granular temperature"}
    return xr.DataArray(temp, coords=fr.summed_coords(ds, operands), name="granular_temperature")


def _plane(plane: Any) -> tuple[np.ndarray, np.ndarray]:
    if hasattr(plane, "point") and hasattr(plane, "normal"):
        point, normal = plane.point, plane.normal
    elif isinstance(plane, tuple | list) and len(plane) == 2:
        point, normal = plane
    else:
        raise TypeError(
            "plane must be a granxr.regions.Plane or a (point, normal) pair, "
            f"got {type(plane).__name__}"
        )
    from granxr.analysis.regions import axis_vector

    return np.asarray(point, dtype=float).reshape(3), axis_vector(normal)


def _crossings_frame(x0, y0, z0, dx, dy, dz, box_par, *, point, normal, periodic):
    start = np.stack([x0, y0, z0], axis=1)
    step = np.stack([dx, dy, dz], axis=1)
    ok = np.all(np.isfinite(start), axis=1) & np.all(np.isfinite(step), axis=1)
    s0 = (start[ok] - point) @ normal
    s1 = s0 + step[ok] @ normal
    out = np.zeros(len(x0))
    box = fr.make_box(box_par, periodic)
    k = int(np.argmax(np.abs(normal)))
    aligned = np.isclose(abs(normal[k]), 1.0)
    if box is not None and periodic[k] and aligned and not box.is_triclinic:
        # the plane repeats every box length: count the images passed, signed
        length = box.lengths[k]
        out[ok] = np.floor(s1 / length) - np.floor(s0 / length)
    else:
        out[ok] = (s1 >= 0).astype(float) - (s0 >= 0).astype(float)
    return out


def flow_rate(ds: xr.Dataset, plane: Any, *, density: float | None = None) -> xr.Dataset:
    """Particles and mass crossing a plane between consecutive frames, signed.

    A particle counts +1 when it moves from the back of the plane to the side
    its normal points to, -1 the other way. Displacements are minimum-image in
    periodic boxes, and a plane perpendicular to a periodic axis repeats every
    box length (a particle leaving through the face and re-entering counts
    once). Particles that appear or disappear between two frames are not
    counted (insertion and deletion are not flow).

    Parameters
    ----------
    ds : xarray.Dataset
        Particles Dataset aligned by id with ``x, y, z`` and ``mass`` (or
        ``radius`` and ``density=``) and a ``time`` or ``timestep`` coordinate.
    plane : granxr.regions.Plane or (point, normal)
        The plane; ``normal`` may be ``'x'``, ``'y'``, ``'z'`` or a vector.
    density : float, optional
        Particle density when there is no ``mass`` variable.

    Returns
    -------
    xarray.Dataset
        ``number(frame)`` and ``mass(frame)``: net crossings since the previous
        frame (NaN at frame 0); ``number_rate`` and ``mass_rate``: those per
        second (``time``) or per timestep (when only ``timestep`` is known).

    Examples
    --------
    >>> import xarray as xr
    >>> z = xr.DataArray([[0.5, 2.0], [1.5, 2.5], [0.5, 3.0]], dims=("frame", "particle"))
    >>> ds = xr.Dataset({"x": z * 0, "y": z * 0, "z": z, "mass": z * 0 + 2.0},
    ...                 coords={"time": ("frame", [0.0, 0.1, 0.2])})
    >>> flow_rate(ds, ([0, 0, 1.0], "z")).number.values.tolist()
    [nan, 1.0, -1.0]
    """
    if "id" in ds and "particle" in ds.dims:
        raise ValueError("flow_rate needs a trajectory aligned by id (align='id'), not by row")
    point, normal = _plane(plane)
    m = _mass(ds, density, "flow_rate")
    pos = fr.coordinates(ds)
    steps = _step_displacements(ds)
    start = [p.shift(frame=1) for p in pos]
    cross = xr.apply_ufunc(
        _crossings_frame,
        *start,
        *[steps.isel(spatial=k) for k in range(3)],
        fr.box_params(ds),
        input_core_dims=[["particle"]] * 6 + [["box_param"]],
        output_core_dims=[["particle"]],
        vectorize=True,
        dask="parallelized",
        output_dtypes=[float],
        dask_gufunc_kwargs={"allow_rechunk": True},
        kwargs={"point": point, "normal": normal, "periodic": fr.periodic(ds)},
    )
    first = xr.DataArray(np.arange(ds.sizes["frame"]) == 0, dims="frame")
    number = cross.sum("particle").where(~first)
    mass = (cross * m.fillna(0.0)).sum("particle").where(~first)
    if "time" in ds.coords:
        clock, unit = ds["time"], "s-1"
    else:
        fr.require_variables(
            ds, ["timestep"], "flow_rate (for the rates)", hint="or a 'time' coordinate"
        )
        clock, unit = ds["timestep"].astype(float), "timestep-1"
    interval = clock - clock.shift(frame=1)
    out = xr.Dataset(
        {
            "number": number,
            "mass": mass,
            "number_rate": number / interval,
            "mass_rate": mass / interval,
        }
    )
    out["number"].attrs.update(units="1", long_name="net particles crossed since last frame")
    out["mass"].attrs.update(units="kg", long_name="net mass crossed since last frame")
    out["number_rate"].attrs.update(units=unit, long_name="particle flow rate")
    out["mass_rate"].attrs.update(units=f"kg {unit}", long_name="mass flow rate")
    out.attrs.update(plane_point=point, plane_normal=normal)
    return out.assign_coords({k: v for k, v in ds.coords.items() if v.dims == ("frame",)})


_REDUCERS = ("mean", "sum", "min", "max", "std", "var", "median", "count")


def series(
    ds: xr.Dataset,
    var: str,
    reduce: str | Callable[[np.ndarray], float] = "mean",
) -> xr.DataArray:
    """Reduce one variable over the particles of each frame (PyGran's ``Temporal.series``).

    Parameters
    ----------
    ds : xarray.Dataset
        Particles Dataset.
    var : str
        Variable name (``"z"``, ``"radius"``, ``"c_ke"``, ...).
    reduce : {'mean', 'sum', 'min', 'max', 'std', 'var', 'median', 'count'} or callable
        Reduction over present particles; a callable gets the 1-D array of the
        frame's present values and returns a float.

    Returns
    -------
    xarray.DataArray
        ``(frame)``.

    Examples
    --------
    >>> from granxr.testing import make_trajectory
    >>> ds = make_trajectory(n_particles=30, n_frames=3, seed=0, insert_over_time=True)
    >>> series(ds, "z", "count").values.tolist()
    [10, 20, 30]
    >>> series(ds, "z", lambda z: float(np.percentile(z, 90))).dims
    ('frame',)
    """
    fr.require_variables(ds, [var], "series")
    da = ds[var]
    if "particle" not in da.dims:
        raise ValueError(f"series needs a per-particle variable; {var!r} has dims {da.dims}")
    if "_FillValue" in da.encoding and np.issubdtype(da.dtype, np.integer):
        da = da.where(da != da.encoding["_FillValue"])
    if callable(reduce):

        def one(values):
            values = values[~np.isnan(values)] if values.dtype.kind == "f" else values
            return float(reduce(values))

        out = xr.apply_ufunc(
            one,
            da.astype(float),
            input_core_dims=[["particle"]],
            vectorize=True,
            dask="parallelized",
            output_dtypes=[float],
            dask_gufunc_kwargs={"allow_rechunk": True},
        )
        name = getattr(reduce, "__name__", "custom")
    elif reduce in _REDUCERS:
        out = getattr(da, reduce)("particle")
        name = reduce
    else:
        raise ValueError(f"reduce must be one of {_REDUCERS} or a callable, got {reduce!r}")
    out.attrs.update(long_name=f"{name} of {var}")
    if reduce != "count" and "units" in ds[var].attrs:
        out.attrs["units"] = ds[var].attrs["units"]
    return fr.frame_coords(ds, out.rename(f"{var}_{name}"))


_WALL_NAMES = ("xmin", "xmax", "ymin", "ymax", "zmin", "zmax")


def wall_collisions(
    ds: xr.Dataset,
    walls: Mapping[str, float] | None = None,
    *,
    tolerance: float = 0.0,
    **bounds: float,
) -> xr.Dataset:
    """Particles touching flat walls, and new collisions, per frame and wall.

    A particle touches a wall when the distance of its centre to the wall is
    at most its radius (plus ``tolerance``). A collision is counted when a
    particle present in the previous frame, and then not touching, touches
    now. Walls are named as in PyGran's ``Temporal.wallCollision``:
    ``xmin`` is the plane ``x = xmin`` with the particles on its high side.

    Parameters
    ----------
    ds : xarray.Dataset
        Particles Dataset with ``x, y, z, radius``.
    walls : mapping of str to float, optional
        Wall positions by name (``{"zmin": 0.0}``). With neither ``walls`` nor
        keywords, the box faces of the non-periodic dimensions are used
        (``box_lo``/``box_hi`` of each frame).
    tolerance : float
        Extra gap counted as contact.
    **bounds : float
        Walls as keywords, e.g. ``zmin=0.0, xmax=0.1``.

    Returns
    -------
    xarray.Dataset
        ``in_contact(frame, wall)``, ``collisions(frame, wall)`` (NaN at frame
        0) and, with a ``time`` coordinate, ``collision_rate`` (s-1).

    Examples
    --------
    >>> import xarray as xr
    >>> z = xr.DataArray([[0.5, 2.0], [0.05, 2.0], [0.08, 0.09]], dims=("frame", "particle"))
    >>> ds = xr.Dataset({"x": z * 0, "y": z * 0, "z": z, "radius": z * 0 + 0.1})
    >>> wall_collisions(ds, zmin=0.0).collisions.sel(wall="zmin").values.tolist()
    [nan, 1.0, 1.0]
    """
    fr.require_variables(ds, [*fr.AXES, "radius"], "wall_collisions")
    given = dict(walls or {}, **bounds)
    unknown = sorted(set(given) - set(_WALL_NAMES))
    if unknown:
        raise ValueError(f"unknown walls {unknown}; use {list(_WALL_NAMES)}")
    if not given:
        fr.require_variables(
            ds, ["box_lo", "box_hi"], "wall_collisions", hint="or give walls (e.g. zmin=0.0)"
        )
        flags = fr.periodic(ds)
        given = {}
        for k, a in enumerate(fr.AXES):
            if not flags[k]:
                given[f"{a}min"] = ds["box_lo"].isel(spatial=k, drop=True)
                given[f"{a}max"] = ds["box_hi"].isel(spatial=k, drop=True)
    names = [w for w in _WALL_NAMES if w in given]
    if not names:
        raise ValueError("no walls: every dimension is periodic; give walls explicitly")
    present = ds["x"].notnull()
    before = present.shift(frame=1, fill_value=False)
    touching_all, collisions_all = [], []
    for name in names:
        coord = ds[name[0]]
        gap = coord - given[name] if name.endswith("min") else given[name] - coord
        touching = (gap <= ds["radius"] + tolerance) & present
        was = touching.shift(frame=1, fill_value=False)
        touching_all.append(touching.sum("particle"))
        collisions_all.append((touching & before & ~was).sum("particle"))
    wall = xr.DataArray(names, dims="wall", name="wall")
    first = xr.DataArray(np.arange(ds.sizes["frame"]) == 0, dims="frame")
    out = xr.Dataset(
        {
            "in_contact": xr.concat(touching_all, dim=wall),
            "collisions": xr.concat(collisions_all, dim=wall).where(~first),
        }
    )
    out = out.transpose("frame", "wall")
    out["in_contact"].attrs.update(units="1", long_name="particles touching the wall")
    out["collisions"].attrs.update(units="1", long_name="new particle-wall contacts")
    if "time" in ds.coords:
        interval = ds["time"] - ds["time"].shift(frame=1)
        out["collision_rate"] = out["collisions"] / interval
        out["collision_rate"].attrs.update(units="s-1", long_name="particle-wall collision rate")
    return out.assign_coords({k: v for k, v in ds.coords.items() if v.dims == ("frame",)})
