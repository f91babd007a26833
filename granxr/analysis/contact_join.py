"""Join LIGGGHTS contact output with the particles of a trajectory.

A contacts Dataset (:func:`granxr.open_contacts`) names particles by id and
frames by timestep; a particles Dataset (:func:`granxr.open_trajectory`) holds
their radii, masses, positions. These helpers line the two up:

* :func:`attach_particles` copies per-particle variables onto each contact
  (``radius_i``, ``radius_j``, ...) and adds the overlap the geometry gives;
* :func:`attach_forces` puts LIGGGHTS' contact forces on pairs found from the
  geometry (e.g. by ``ds.gran.contacts()``), matched on ``(timestep, i, j)``;
* :func:`particle_forces` sums the contact forces on every particle of every
  frame (force on ``i``, its reaction on ``j``) and counts its contacts.

The particles must be aligned by id (``align="id"``, the default), so that
the ``particle`` coordinate is the atom id.
"""

from __future__ import annotations

import warnings
from collections.abc import Sequence

import numpy as np
import xarray as xr

__all__ = ["attach_particles", "attach_forces", "particle_forces"]


def _check_particles(particles: xr.Dataset) -> None:
    if "particle" not in particles.coords or "id" in particles.data_vars:
        raise ValueError(
            "particles must be aligned by id (open_trajectory(..., align='id')): "
            "the 'particle' coordinate has to be the atom id"
        )


def _frame_index(contacts: xr.Dataset, particles: xr.Dataset) -> np.ndarray:
    """Particle-frame index of every contact (-1 where the trajectory lacks its timestep)."""
    steps = np.asarray(particles.timestep.values, dtype=np.int64)
    wanted = np.asarray(contacts.timestep.values, dtype=np.int64)
    index = _lookup(steps, wanted)
    missing = np.unique(wanted[index < 0])
    if missing.size:
        warnings.warn(
            f"{missing.size} contact timestep(s) are not frames of the trajectory "
            f"(first: {int(missing[0])}); their particle values are NaN",
            UserWarning,
            stacklevel=3,
        )
    return index


def _lookup(table: np.ndarray, wanted: np.ndarray) -> np.ndarray:
    """Index in ``table`` of each ``wanted`` value, -1 where it is absent."""
    if table.size == 0:
        return np.full(wanted.shape, -1, dtype=np.int64)
    order = np.argsort(table, kind="stable")
    pos = np.clip(np.searchsorted(table[order], wanted), 0, table.size - 1)
    return np.where(table[order][pos] == wanted, order[pos], -1)


def _particle_index(ids: np.ndarray, particles: xr.Dataset) -> np.ndarray:
    known = np.asarray(particles.particle.values, dtype=np.int64)
    ids = np.asarray(ids)
    valid = np.isfinite(ids) if ids.dtype.kind == "f" else np.ones(ids.shape, bool)
    index = _lookup(known, np.where(valid, ids, -1).astype(np.int64))
    return np.where(valid, index, -1)


def _gather(particles: xr.Dataset, name: str, frame: np.ndarray, row: np.ndarray) -> np.ndarray:
    """``particles[name][frame, row]`` for many (frame, row) pairs, reading only those frames."""
    var = particles[name].transpose("frame", "particle", ...)
    frames = np.unique(frame[frame >= 0])
    out = np.full((frame.size, *var.shape[2:]), np.nan)
    if frames.size == 0:
        return out
    values = np.asarray(var.isel(frame=frames).values, dtype=np.float64)
    if np.issubdtype(var.dtype, np.integer) and "_FillValue" in var.encoding:
        values[values == var.encoding["_FillValue"]] = np.nan
    local = np.searchsorted(frames, frame)
    ok = (frame >= 0) & (row >= 0)
    out[ok] = values[local[ok], row[ok]]
    return out


def attach_particles(
    contacts: xr.Dataset,
    particles: xr.Dataset,
    variables: Sequence[str] = ("radius",),
) -> xr.Dataset:
    """Copy per-particle variables of the matching trajectory frame onto each contact.

    Parameters
    ----------
    contacts : xarray.Dataset
        From :func:`granxr.open_contacts` (pair or wall contacts).
    particles : xarray.Dataset
        From :func:`granxr.open_trajectory` (``align="id"``); frames are
        matched on ``timestep``.
    variables : sequence of str
        Particle variables to copy; each gives ``<name>_i`` (and ``<name>_j``
        for pairs) on the ``contact`` dimension. NaN where the particle or the
        frame is missing (with a warning for missing frames).

    Returns
    -------
    xarray.Dataset
        The contacts with the new variables. With ``"radius"`` and a
        ``distance``, also ``overlap_geometric``: ``radius_i + radius_j -
        distance`` for pairs, ``radius_i - distance`` for walls (the contact
        point lies on the wall), to compare with LIGGGHTS' ``overlap``.

    Examples
    --------
    >>> import numpy as np, xarray as xr, granxr
    >>> parts = granxr.testing.make_trajectory(n_particles=4, n_frames=1, seed=0)
    >>> contacts = xr.Dataset({"i": ("contact", [1]), "j": ("contact", [3]),
    ...                        "distance": ("contact", [0.0004])},
    ...                       coords={"timestep": ("contact", [0])})
    >>> out = attach_particles(contacts, parts)
    >>> r = parts.radius.isel(frame=0)
    >>> bool(np.isclose(out.overlap_geometric[0], r.sel(particle=1) + r.sel(particle=3) - 0.0004))
    True
    """
    _check_particles(particles)
    frame = _frame_index(contacts, particles)
    sides = ["i"] if "j" not in contacts else ["i", "j"]
    out = contacts.copy()
    for side in sides:
        row = _particle_index(contacts[side].values, particles)
        for name in variables:
            values = _gather(particles, name, frame, row)
            dims = ("contact",) + (("spatial",) if values.ndim == 2 else ())
            attrs = dict(particles[name].attrs)
            attrs["long_name"] = f"{attrs.get('long_name', name)} of particle {side}"
            out[f"{name}_{side}"] = (dims, values, attrs)
    if "radius" in variables and "distance" in contacts:
        total = out["radius_i"] + (out["radius_j"] if "j" in contacts else 0.0)
        out["overlap_geometric"] = (total - contacts["distance"]).assign_attrs(
            units="m", long_name="overlap from the radii and the distance"
        )
    return out


def attach_forces(
    pairs: xr.Dataset,
    contacts: xr.Dataset,
    variables: Sequence[str] | None = None,
) -> xr.Dataset:
    """Put LIGGGHTS' contact forces on pairs found from the geometry.

    Parameters
    ----------
    pairs : xarray.Dataset
        Pairs with ``i``, ``j`` and ``timestep`` on a ``contact`` dimension,
        e.g. from ``ds.gran.contacts()``.
    contacts : xarray.Dataset
        From :func:`granxr.open_contacts` (pair contacts).
    variables : sequence of str, optional
        Contact variables to copy (default: ``force``, ``force_normal``,
        ``force_tangential``, ``torque``, ``contact_area`` where present;
        ``overlap`` is copied as ``overlap_liggghts``).

    Returns
    -------
    xarray.Dataset
        ``pairs`` with the copied variables (NaN for pairs LIGGGHTS did not
        report) and ``has_force(contact)`` telling which were matched. Forces
        are on the pair's ``i``: a pair listed with ``i > j`` gets the
        reaction (negated force vectors, NaN torque).

    Examples
    --------
    >>> import xarray as xr
    >>> pairs = xr.Dataset({"i": ("contact", [1, 2]), "j": ("contact", [2, 3])},
    ...                    coords={"timestep": ("contact", [0, 0])})
    >>> lig = xr.Dataset({"i": ("contact", [2]), "j": ("contact", [3]),
    ...                   "contact_area": ("contact", [1e-6])},
    ...                  coords={"timestep": ("contact", [0])})
    >>> attach_forces(pairs, lig).has_force.values.tolist()
    [False, True]
    """
    if "j" not in contacts:
        raise ValueError("attach_forces needs pair contacts (with 'j'), not wall contacts")
    if variables is None:
        variables = [
            v
            for v in (
                "force",
                "force_normal",
                "force_tangential",
                "torque",
                "contact_area",
                "overlap",
            )
            if v in contacts
        ]
    src = _lookup(_pair_keys(contacts), _pair_keys(pairs))
    hit = src >= 0
    # the contacts hold forces on particle min(i, j); a pair written (j, i) wants the reaction
    flipped = np.asarray(pairs.i.values) > np.asarray(pairs.j.values)
    out = pairs.copy()
    for name in variables:
        var = contacts[name]
        values = np.full((src.size, *var.shape[1:]), np.nan)
        values[hit] = np.asarray(var.values, dtype=np.float64)[src[hit]]
        if name in ("force", "force_normal", "force_tangential"):
            values[flipped] = -values[flipped]
        elif name == "torque":
            values[flipped] = np.nan  # the other particle's torque needs its lever arm
        target = "overlap_liggghts" if name == "overlap" and "overlap" in pairs else name
        out[target] = (var.dims, values, dict(var.attrs))
    out["has_force"] = ("contact", hit, {"long_name": "LIGGGHTS reported this pair"})
    return out


def _pair_keys(ds: xr.Dataset) -> np.ndarray:
    """One sortable key per row from (timestep, min id, max id)."""
    i = np.asarray(ds.i.values, dtype=np.int64)
    j = np.asarray(ds.j.values, dtype=np.int64)
    lo, hi = np.minimum(i, j), np.maximum(i, j)
    step = np.asarray(ds.timestep.values, dtype=np.int64)
    # a structured key sorts lexicographically, with no risk of packing overflow
    keys = np.empty(i.size, dtype=[("s", "i8"), ("a", "i8"), ("b", "i8")])
    keys["s"], keys["a"], keys["b"] = step, lo, hi
    return keys


def particle_forces(contacts: xr.Dataset, particles: xr.Dataset) -> xr.Dataset:
    """Sum the contact forces on every particle, frame by frame.

    Parameters
    ----------
    contacts : xarray.Dataset
        From :func:`granxr.open_contacts` with a ``force`` variable (pair
        contacts: force on ``i``, its reaction ``-force`` on ``j``; wall
        contacts: force on ``i``).
    particles : xarray.Dataset
        From :func:`granxr.open_trajectory` (``align="id"``); its ``frame``
        and ``particle`` coordinates give the grid of the result.

    Returns
    -------
    xarray.Dataset
        ``contact_force(frame, particle, spatial)`` (N) and
        ``n_contacts(frame, particle)``; frames of the trajectory that have no
        contact output are NaN / -1.

    Examples
    --------
    >>> import numpy as np, xarray as xr, granxr
    >>> parts = granxr.testing.make_trajectory(n_particles=3, n_frames=1, seed=0)
    >>> c = xr.Dataset({"i": ("contact", [1]), "j": ("contact", [2]),
    ...                 "force": (("contact", "spatial"), [[1.0, 0.0, 0.0]])},
    ...                coords={"timestep": ("contact", [0]), "step": ("step", [0])})
    >>> out = particle_forces(c, parts)
    >>> out.contact_force.isel(frame=0).sel(spatial="x").values.tolist()
    [1.0, -1.0, 0.0]
    """
    _check_particles(particles)
    frame = _frame_index(contacts, particles)
    n_frames, n_particles = particles.sizes["frame"], particles.sizes["particle"]
    force = np.zeros((n_frames, n_particles, 3))
    count = np.zeros((n_frames, n_particles), dtype=np.int64)
    f = np.asarray(contacts.force.values, dtype=np.float64)
    sides = [("i", 1.0)] + ([("j", -1.0)] if "j" in contacts else [])
    for side, sign in sides:
        row = _particle_index(contacts[side].values, particles)
        ok = (frame >= 0) & (row >= 0)
        for k in range(3):
            np.add.at(force[:, :, k], (frame[ok], row[ok]), sign * f[ok, k])
        np.add.at(count, (frame[ok], row[ok]), 1)
    reported = _reported_frames(contacts, particles)
    force[~reported] = np.nan
    count[~reported] = -1
    coords = {
        "frame": particles.frame,
        "particle": particles.particle,
        "spatial": ("spatial", np.asarray(["x", "y", "z"])),
    }
    if "timestep" in particles.coords:
        coords["timestep"] = particles.timestep
    return xr.Dataset(
        {
            "contact_force": (
                ("frame", "particle", "spatial"),
                force,
                {"units": "N", "long_name": "sum of the contact forces"},
            ),
            "n_contacts": (
                ("frame", "particle"),
                count,
                {"units": "1", "long_name": "number of contacts (-1: no data)"},
            ),
        },
        coords=coords,
    )


def _reported_frames(contacts: xr.Dataset, particles: xr.Dataset) -> np.ndarray:
    """Frames of the trajectory that the contact output covers (its ``step`` list)."""
    steps = contacts.step.values if "step" in contacts.coords else np.unique(contacts.timestep)
    return np.isin(np.asarray(particles.timestep.values), np.asarray(steps))
