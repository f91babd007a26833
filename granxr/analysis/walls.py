"""Forces and pressures on wall meshes (Datasets from ``granxr.open_mesh``).

LIGGGHTS' ``fix mesh/surface/stress`` gives per-triangle stresses:
``stress`` (``stresscomponents``: force / area, a 3-vector),
``normal_stress_average`` and ``shear_stress_average``. With the triangle
``area`` (from the geometry, in 3D) they give the force on the wall and the
area-weighted mean pressure per frame.

Examples
--------
>>> import numpy as np, xarray as xr
>>> from granxr.analysis.walls import wall_force, mean_pressure
>>> ds = xr.Dataset({
...     "area": ("cell", [1.0, 3.0]),
...     "normal_stress_average": (("frame", "cell"), [[10.0, 20.0]]),
...     "stress": (("frame", "cell", "spatial"), [[[0, 0, 10.0], [0, 1.0, 20.0]]]),
... }, coords={"spatial": ["x", "y", "z"]})
>>> wall_force(ds).values.tolist()
[[0.0, 3.0, 70.0]]
>>> mean_pressure(ds).values.tolist()
[17.5]
"""

from __future__ import annotations

import xarray as xr

from granxr.analysis._frames import require_variables

__all__ = ["wall_force", "mean_pressure"]


def _units(ds: xr.Dataset, si_units: str) -> str:
    """Units string of a result in the Dataset's unit system (``attrs["units_system"]``)."""
    system = ds.attrs.get("units_system", "si")
    if system == "si":
        return si_units
    from granxr.units import conversion

    return conversion(si_units, system)[1]


def _cells(ds: xr.Dataset, mesh: str | None) -> xr.Dataset:
    if mesh is None:
        return ds
    require_variables(
        ds,
        ["mesh"],
        f"the triangles of mesh {mesh!r}",
        hint="a coordinate present only when several meshes were read",
    )
    return ds.isel(cell=(ds["mesh"] == mesh).values)


def _cell_values(ds: xr.Dataset, name: str) -> xr.DataArray:
    """A cell variable; point data (``output interpolate``) is averaged over the vertices."""
    var = ds[name]
    return var.mean("vertex") if "vertex" in var.dims else var


def wall_force(
    ds: xr.Dataset,
    *,
    stress: str = "stress",
    area: str = "area",
    mesh: str | None = None,
) -> xr.DataArray:
    """Total force on a wall per frame: the sum over triangles of stress x area.

    Parameters
    ----------
    ds : xarray.Dataset
        Mesh Dataset (:func:`granxr.open_mesh`).
    stress : str
        The per-triangle stress vector (LIGGGHTS ``stresscomponents`` ->
        ``stress``, force per area). When it was not dumped, the normal part
        ``normal_stress_average * area * normal`` is used instead (shear is left
        out: LIGGGHTS does not write its direction), and the result's
        ``attrs["comment"]`` says so.
    area : str
        Triangle areas (default: the 3D geometric ``area`` of ``open_mesh``).
    mesh : str, optional
        Only the triangles of this mesh (``mesh`` coordinate).

    Returns
    -------
    xarray.DataArray
        ``(frame, spatial)`` in N (or the force unit of the Dataset's unit
        system); dask stays lazy.

    Examples
    --------
    >>> import xarray as xr
    >>> ds = xr.Dataset({"area": ("cell", [2.0]),
    ...                  "stress": (("frame", "cell", "spatial"), [[[0.0, 0.0, -5.0]]])})
    >>> wall_force(ds).values.tolist()
    [[0.0, 0.0, -10.0]]
    """
    ds = _cells(ds, mesh)
    require_variables(ds, [area], "wall_force")
    a = ds[area]
    if stress in ds:
        force = (_cell_values(ds, stress) * a).sum("cell")
        comment = f"sum over triangles of {stress} x {area}"
    elif "normal_stress_average" in ds and "normal" in ds:
        force = (_cell_values(ds, "normal_stress_average") * a * ds["normal"]).sum("cell")
        comment = (
            "normal part only: sum of normal_stress_average x area x normal "
            "(stress components were not dumped)"
        )
    else:
        require_variables(
            ds,
            [stress],
            "wall_force",  # raises: stress is missing
            hint="or normal_stress_average and normal (dump mesh/vtk with "
            "'stresscomponents' or 'stress')",
        )
    return force.rename("wall_force").assign_attrs(
        units=_units(ds, "N"), long_name="force on the wall", comment=comment
    )


def mean_pressure(
    ds: xr.Dataset,
    *,
    stress: str = "normal_stress_average",
    area: str = "area",
    mesh: str | None = None,
) -> xr.DataArray:
    """Area-weighted mean normal stress on a wall per frame.

    Parameters
    ----------
    ds : xarray.Dataset
        Mesh Dataset (:func:`granxr.open_mesh`).
    stress : str
        Per-triangle normal stress (default ``normal_stress_average``; point
        data from ``output interpolate`` is averaged over each triangle's
        vertices). When absent, ``|stress . normal|`` of the stress vector is used.
    area : str
        Triangle areas (default: the 3D geometric ``area``).
    mesh : str, optional
        Only the triangles of this mesh (``mesh`` coordinate).

    Returns
    -------
    xarray.DataArray
        ``(frame,)`` in Pa (or the Dataset's unit system):
        ``sum(sigma_n * A) / sum(A)``.

    Examples
    --------
    >>> import xarray as xr
    >>> ds = xr.Dataset({"area": ("cell", [1.0, 1.0]),
    ...                  "normal_stress_average": (("frame", "cell"), [[100.0, 300.0]])})
    >>> mean_pressure(ds).values.tolist()
    [200.0]
    """
    ds = _cells(ds, mesh)
    require_variables(ds, [area], "mean_pressure")
    a = ds[area]
    if stress in ds:
        sigma = _cell_values(ds, stress)
    elif "stress" in ds and "normal" in ds:
        sigma = abs((_cell_values(ds, "stress") * ds["normal"]).sum("spatial"))
    else:
        require_variables(
            ds,
            [stress],
            "mean_pressure",  # raises: stress is missing
            hint="or stress and normal (dump mesh/vtk with 'stress')",
        )
    pressure = (sigma * a).sum("cell") / a.sum("cell")
    return pressure.rename("mean_pressure").assign_attrs(
        units=_units(ds, "Pa"), long_name="area-weighted mean normal stress"
    )
