"""Per-particle volume and mass, and the size of the particle cloud, per frame.

What PyGran's ``Particles.computeMass``, ``computeVolume`` and ``computeRadius``
give, on every frame at once:

* :func:`particle_volume`: the sphere volume ``4/3 pi r^3`` of each particle.
* :func:`particle_mass`: the ``mass`` variable, or ``density * 4/3 pi r^3`` (a given
  density, PyGran's ``computeMass(tdensity)``, or the ``density`` column).
* :func:`bounding_volume`: the volume of the box (or cylinder) spanned by the particle
  centres (PyGran's ``computeVolume(shape)``, the denominator of its ``computeDensity``).
* :func:`outer_radius`: mean distance from the centroid of the ``n`` particles farthest
  from it (PyGran's ``computeRadius(N)``: the radius of the cloud, not of a particle).

All are xarray expressions, lazy on dask.

Examples
--------
>>> from granxr.testing import cubic_lattice
>>> ds = cubic_lattice("sc", cells=2, spacing=1.0)
>>> round(float(particle_volume(ds).sum("particle")[0]), 6)  # 8 spheres of radius 1/2
4.18879
"""

from __future__ import annotations

from typing import Literal

import numpy as np
import xarray as xr

from granxr.analysis import _frames as fr

__all__ = ["particle_volume", "particle_mass", "bounding_volume", "outer_radius"]


def _cubed(units: str | None) -> str | None:
    return None if units is None else (f"{units}3" if units.isalpha() else f"({units})3")


def particle_volume(ds: xr.Dataset) -> xr.DataArray:
    """Volume ``4/3 pi r^3`` of each (spherical) particle.

    Parameters
    ----------
    ds : xarray.Dataset
        Particles Dataset with ``radius``.

    Returns
    -------
    xarray.DataArray
        Like ``radius`` (``(frame, particle)``; NaN where the particle is absent),
        named ``volume``, in the cube of ``radius``' units (``m3``).

    Raises
    ------
    granxr.errors.MissingVariableError
        Without ``radius``.

    Examples
    --------
    >>> import xarray as xr
    >>> ds = xr.Dataset({"radius": ("particle", [1.0, 2.0], {"units": "m"})})
    >>> v = particle_volume(ds)
    >>> [round(float(x), 4) for x in v], v.attrs["units"]
    ([4.1888, 33.5103], 'm3')
    """
    fr.require_variables(ds, ["radius"], "particle_volume")
    out = (4.0 / 3.0 * np.pi) * ds["radius"] ** 3
    units = _cubed(ds["radius"].attrs.get("units"))
    out.attrs = {"long_name": "particle volume (sphere)"} | ({"units": units} if units else {})
    return out.rename("volume")


def particle_mass(ds: xr.Dataset, *, density: float | None = None) -> xr.DataArray:
    """Mass of each particle: ``mass``, or density times the sphere volume.

    Parameters
    ----------
    ds : xarray.Dataset
        Particles Dataset with ``mass``, or ``radius`` and a density.
    density : float, optional
        True (solid) density, in the units of ``ds`` (kg m-3 for SI): the mass is then
        ``density * 4/3 pi r^3`` whether or not ``ds`` has a ``mass`` variable
        (PyGran's ``computeMass(tdensity)``). Default: the ``mass`` variable, else the
        ``density`` variable (a ``dump custom ... density`` column) times the volume.

    Returns
    -------
    xarray.DataArray
        Like ``radius`` or ``mass`` (``(frame, particle)``), named ``mass``.

    Raises
    ------
    granxr.errors.MissingVariableError
        Without ``mass`` and without a density (or without ``radius``).

    Examples
    --------
    >>> import xarray as xr
    >>> ds = xr.Dataset({"radius": ("particle", [0.5]), "mass": ("particle", [1.0])})
    >>> float(particle_mass(ds)[0]), round(float(particle_mass(ds, density=3.0)[0]), 6)
    (1.0, 1.570796)
    """
    if density is not None:
        if not np.isfinite(density) or density <= 0:
            raise ValueError(f"density must be a positive number, got {density!r}")
        ds = ds.drop_vars("mass", errors="ignore")
    out = fr.particle_mass(
        ds, "particle_mass", density=density, hint="or 'radius' with density= or 'density'"
    )
    attrs = dict(out.attrs) if "mass" in ds else {"long_name": "particle mass (density x volume)"}
    if "mass" not in ds and ds["radius"].attrs.get("units") == "m":
        attrs["units"] = "kg"
    out = out.rename("mass")
    out.attrs = attrs
    return out


def bounding_volume(
    ds: xr.Dataset,
    *,
    shape: Literal["box", "cylinder-x", "cylinder-y", "cylinder-z"] = "box",
) -> xr.DataArray:
    """Volume spanned by the particle centres per frame (PyGran's ``computeVolume``).

    ``'box'``: ``(x_max - x_min)(y_max - y_min)(z_max - z_min)``. ``'cylinder-z'``: a
    cylinder of height ``z_max - z_min`` and radius ``(x_max - x_min + y_max - y_min)
    / 4`` (``cylinder-x``, ``cylinder-y`` along the other axes). The particles' own
    extent is not added (centres only, as in PyGran): for a packing fraction or a bulk
    density inside a known region, :func:`granxr.analysis.packing.packing_fraction`
    counts the solid exactly.

    Parameters
    ----------
    ds : xarray.Dataset
        Particles Dataset with ``x``, ``y``, ``z``.
    shape : {'box', 'cylinder-x', 'cylinder-y', 'cylinder-z'}
        The enclosing shape.

    Returns
    -------
    xarray.DataArray
        Per frame, named ``bounding_volume`` (NaN for a frame without particles).

    Raises
    ------
    ValueError
        For another ``shape``.

    Examples
    --------
    >>> from granxr.testing import cubic_lattice
    >>> ds = cubic_lattice("sc", cells=3, spacing=1.0)  # centres span 2 x 2 x 2
    >>> float(bounding_volume(ds)[0]), round(float(bounding_volume(ds, shape="cylinder-z")[0]), 4)
    (8.0, 6.2832)
    """
    axes = {"box": None, "cylinder-x": "x", "cylinder-y": "y", "cylinder-z": "z"}
    if shape not in axes:
        raise ValueError(f"shape must be one of {list(axes)}, got {shape!r}")
    pos = fr.coordinates(ds, "bounding_volume")
    span = {a: c.max("particle") - c.min("particle") for a, c in zip(fr.AXES, pos, strict=True)}
    if axes[shape] is None:
        out = span["x"] * span["y"] * span["z"]
    else:
        height = span[axes[shape]]
        across = [span[a] for a in fr.AXES if a != axes[shape]]
        out = np.pi * (0.25 * (across[0] + across[1])) ** 2 * height
    units = _cubed(ds["x"].attrs.get("units"))
    out.attrs = {"long_name": f"volume of the {shape} spanned by the particle centres"}
    if units:
        out.attrs["units"] = units
    return fr.frame_coords(ds, out.rename("bounding_volume"))


def outer_radius(ds: xr.Dataset, *, n: int = 100) -> xr.DataArray:
    """Radius of the particle cloud: mean distance from the centroid of the ``n`` farthest.

    PyGran's ``computeRadius(N)``: the centroid is the plain mean of the positions;
    the distances of the ``n`` particles farthest from it are averaged (all particles
    when a frame has fewer than ``n``).

    Parameters
    ----------
    ds : xarray.Dataset
        Particles Dataset with ``x``, ``y``, ``z``.
    n : int
        How many of the farthest particles to average (``>= 1``).

    Returns
    -------
    xarray.DataArray
        Per frame, named ``outer_radius`` (NaN for a frame without particles).

    Examples
    --------
    >>> import xarray as xr
    >>> pts = [[1.0, -1.0, 0.0, 0.0, 0.0]]  # two at distance 1 and three at the centre
    >>> zero = [[0.0] * 5]
    >>> ds = xr.Dataset({"x": (("frame", "particle"), pts), "y": (("frame", "particle"), zero),
    ...                  "z": (("frame", "particle"), zero)}, coords={"frame": [0]})
    >>> float(outer_radius(ds, n=2)[0]), float(outer_radius(ds, n=4)[0])
    (1.0, 0.5)
    """
    if not (isinstance(n, (int, np.integer)) and not isinstance(n, bool) and n >= 1):
        raise ValueError(f"n must be an integer >= 1, got {n!r}")
    pos = fr.coordinates(ds, "outer_radius")
    dist = np.sqrt(sum((c - c.mean("particle")) ** 2 for c in pos))

    def top_mean(d):
        d = np.sort(d[np.isfinite(d)])
        return d[-n:].mean() if d.size else np.nan

    out = fr.per_frame(top_mean, [dist], [["particle"]])
    out.attrs = {"long_name": f"mean distance from the centroid of the {n} farthest particles"}
    if "units" in ds["x"].attrs:
        out.attrs["units"] = ds["x"].attrs["units"]
    return fr.frame_coords(ds, out.rename("outer_radius"))
