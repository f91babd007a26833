"""The ``.gran`` accessor on Dataset, DataArray and DataTree.

Every method is a one-line delegation to a pure function in ``granxr.analysis``
or ``granxr.io`` that takes the object as its first argument, with the same
parameters written out (so ``ds.gran.rdf?`` and type checkers see them;
``tests/test_accessor_signatures.py`` keeps them equal). The accessor holds no
logic and no state. Each function is imported inside its method so that
``import granxr`` stays fast.

The Dataset accessor composes its methods by area: units and export in
``granxr/_accessor_export.py``, selection and neighbours in
``granxr/_accessor_neighbours.py``, the rest (structure, mixing, temporal, imaging,
meshes) here.

Examples
--------
>>> import granxr
>>> ds = granxr.testing.make_trajectory(n_particles=5, n_frames=1, seed=0)
>>> ds.gran.to_units("micro").x.attrs["units"]
'um'
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import xarray as xr

from granxr._accessor_export import _ExportMethods
from granxr._accessor_neighbours import _NeighbourMethods

if TYPE_CHECKING:
    import os
    from collections.abc import Callable, Mapping, Sequence
    from pathlib import Path
    from typing import Literal

    import numpy as np


class _GranBase:
    __slots__ = ("_obj",)

    def __init__(self, obj: Any) -> None:
        self._obj = obj


@xr.register_dataset_accessor("gran")
class GranDatasetAccessor(_ExportMethods, _NeighbourMethods, _GranBase):
    """DEM analysis and export for particle, mesh and contact Datasets (``ds.gran``)."""

    __slots__ = ()

    # -- structure and mixing -------------------------------------------
    def rdf(
        self,
        *,
        r_max: float | None = None,
        bins: int = 100,
        types: tuple[int, int] | None = None,
        region: Any = None,
        volume: float | None = None,
    ) -> xr.DataArray:
        """Radial distribution function (density over the box, a ``region`` window or a
        ``volume``); see :func:`granxr.analysis.structure.rdf`."""
        from granxr.analysis.structure import rdf

        return rdf(self._obj, r_max=r_max, bins=bins, types=types, region=region, volume=volume)

    def radius_of_gyration(
        self,
        *,
        weights: Literal["mass", "volume"] | None = "mass",
        unwrap: bool = True,
    ) -> xr.DataArray:
        """See :func:`granxr.analysis.structure.radius_of_gyration`."""
        from granxr.analysis.structure import radius_of_gyration

        return radius_of_gyration(self._obj, weights=weights, unwrap=unwrap)

    def center_of_mass(
        self,
        *,
        weights: Literal["mass", "volume"] | None = "mass",
        unwrap: bool = True,
    ) -> xr.DataArray:
        """See :func:`granxr.analysis.structure.center_of_mass`."""
        from granxr.analysis.structure import center_of_mass

        return center_of_mass(self._obj, weights=weights, unwrap=unwrap)

    def particle_volume(self) -> xr.DataArray:
        """Sphere volume of each particle;
        see :func:`granxr.analysis.properties.particle_volume`."""
        from granxr.analysis.properties import particle_volume

        return particle_volume(self._obj)

    def particle_mass(self, *, density: float | None = None) -> xr.DataArray:
        """Mass of each particle (``mass``, or density x volume);
        see :func:`granxr.analysis.properties.particle_mass`."""
        from granxr.analysis.properties import particle_mass

        return particle_mass(self._obj, density=density)

    def bounding_volume(
        self,
        *,
        shape: Literal["box", "cylinder-x", "cylinder-y", "cylinder-z"] = "box",
    ) -> xr.DataArray:
        """Volume spanned by the particle centres per frame (PyGran's ``computeVolume``);
        see :func:`granxr.analysis.properties.bounding_volume`."""
        from granxr.analysis.properties import bounding_volume

        return bounding_volume(self._obj, shape=shape)

    def outer_radius(self, *, n: int = 100) -> xr.DataArray:
        """Radius of the particle cloud (PyGran's ``computeRadius``);
        see :func:`granxr.analysis.properties.outer_radius`."""
        from granxr.analysis.properties import outer_radius

        return outer_radius(self._obj, n=n)

    def packing_fraction(self, region: Any = None) -> xr.DataArray:
        """Solid volume fraction of a region (default the box), spheres cut exactly; see
        :func:`granxr.analysis.structure.packing_fraction`."""
        from granxr.analysis.structure import packing_fraction

        return packing_fraction(self._obj, region)

    def density_profile(
        self,
        axis: str = "z",
        *,
        bins: int | Sequence[float] = 50,
        range: tuple[float, float] | None = None,
        quantity: Literal["number", "mass", "volume_fraction"] = "number",
    ) -> xr.DataArray:
        """See :func:`granxr.analysis.structure.density_profile`."""
        from granxr.analysis.structure import density_profile

        return density_profile(self._obj, axis, bins=bins, range=range, quantity=quantity)

    def angle_of_repose(
        self,
        *,
        axis: str = "z",
        kind: Literal["conical", "planar"] = "conical",
        along: str = "x",
        center: Sequence[float] | float | None = None,
        bins: int = 20,
        fit: tuple[float, float] = (0.2, 0.8),
    ) -> xr.DataArray:
        """See :func:`granxr.analysis.structure.angle_of_repose`."""
        from granxr.analysis.structure import angle_of_repose

        return angle_of_repose(
            self._obj,
            axis=axis,
            kind=kind,
            along=along,
            center=center,
            bins=bins,
            fit=fit,
        )

    def segregation_intensity(
        self,
        *,
        component: int = 1,
        var: str = "type",
        bins: int | Sequence[int] = 5,
        range: Sequence[tuple[float, float]] | None = None,
        by: Literal["number", "volume", "mass"] = "number",
        min_count: int = 1,
    ) -> xr.DataArray:
        """Danckwerts intensity of segregation;
        see :func:`granxr.analysis.mixing.segregation_intensity`."""
        from granxr.analysis.mixing import segregation_intensity

        return segregation_intensity(
            self._obj,
            component=component,
            var=var,
            bins=bins,
            range=range,
            by=by,
            min_count=min_count,
        )

    def scale_of_segregation(
        self,
        *,
        component: int = 1,
        var: str = "type",
        bins: int | Sequence[int] = 10,
        range: Sequence[tuple[float, float]] | None = None,
        by: Literal["number", "volume", "mass"] = "number",
        min_count: int = 1,
        r_bins: int | None = None,
    ) -> xr.Dataset:
        """Danckwerts scale of segregation;
        see :func:`granxr.analysis.mixing.scale_of_segregation`."""
        from granxr.analysis.mixing import scale_of_segregation

        return scale_of_segregation(
            self._obj,
            component=component,
            var=var,
            bins=bins,
            range=range,
            by=by,
            min_count=min_count,
            r_bins=r_bins,
        )

    def lacey_index(
        self,
        *,
        component: int = 1,
        var: str = "type",
        bins: int | Sequence[int] = 5,
        range: Sequence[tuple[float, float]] | None = None,
        by: Literal["number", "volume", "mass"] = "number",
        min_count: int = 1,
    ) -> xr.DataArray:
        """Lacey mixing index; see :func:`granxr.analysis.mixing.lacey_index`."""
        from granxr.analysis.mixing import lacey_index

        return lacey_index(
            self._obj,
            component=component,
            var=var,
            bins=bins,
            range=range,
            by=by,
            min_count=min_count,
        )

    # -- temporal -------------------------------------------------------
    def msd(
        self,
        *,
        reference: int | None = None,
        method: Literal["auto", "images", "minimum_image", "direct"] = "auto",
    ) -> xr.DataArray:
        """Mean squared displacement (from each particle's first frame unless ``reference=``);
        see :func:`granxr.analysis.temporal.msd`."""
        from granxr.analysis.temporal import msd

        return msd(self._obj, reference=reference, method=method)

    def kinetic_energy(
        self,
        *,
        density: float | None = None,
        rotational: bool | None = None,
    ) -> xr.Dataset:
        """See :func:`granxr.analysis.temporal.kinetic_energy`."""
        from granxr.analysis.temporal import kinetic_energy

        return kinetic_energy(self._obj, density=density, rotational=rotational)

    def granular_temperature(
        self,
        *,
        weights: Literal["mass"] | None = None,
        density: float | None = None,
    ) -> xr.DataArray:
        """See :func:`granxr.analysis.temporal.granular_temperature`."""
        from granxr.analysis.temporal import granular_temperature

        return granular_temperature(self._obj, weights=weights, density=density)

    def mean_temperature(
        self,
        *,
        per_type: bool = False,
        species: Sequence[str] | None = None,
        variable: str = "f_Temp",
    ) -> xr.DataArray:
        """Mean particle temperature over time (all, or per type/species); see
        :func:`granxr.analysis.thermal.mean_temperature`."""
        from granxr.analysis.thermal import mean_temperature

        return mean_temperature(self._obj, per_type=per_type, species=species, variable=variable)

    def flow_rate(self, plane: Any, *, density: float | None = None) -> xr.Dataset:
        """Mass and number flow through a plane; see :func:`granxr.analysis.temporal.flow_rate`."""
        from granxr.analysis.temporal import flow_rate

        return flow_rate(self._obj, plane, density=density)

    def series(
        self,
        var: str,
        reduce: str | Callable[[np.ndarray], float] = "mean",
    ) -> xr.DataArray:
        """Per-frame reduction of a variable; see :func:`granxr.analysis.temporal.series`."""
        from granxr.analysis.temporal import series

        return series(self._obj, var, reduce)

    def wall_collisions(
        self,
        walls: Mapping[str, float] | None = None,
        *,
        tolerance: float = 0.0,
        **bounds: float,
    ) -> xr.Dataset:
        """See :func:`granxr.analysis.temporal.wall_collisions`."""
        from granxr.analysis.temporal import wall_collisions

        return wall_collisions(self._obj, walls, tolerance=tolerance, **bounds)

    # -- imaging --------------------------------------------------------
    def slice_image(
        self,
        lo: float,
        hi: float,
        *,
        axis: Literal["x", "y", "z"] = "z",
        resolution: float | None = None,
        extent: Sequence[tuple[float, float]] | None = None,
    ) -> xr.DataArray:
        """Rasterised cross-sections of spheres in a slab; see
        :func:`granxr.analysis.imaging.slice_image`."""
        from granxr.analysis.imaging import slice_image

        return slice_image(self._obj, lo, hi, axis=axis, resolution=resolution, extent=extent)

    def voxelize(
        self,
        resolution: float,
        *,
        bounds: Sequence[tuple[float, float]] | None = None,
    ) -> xr.DataArray:
        """3D boolean occupancy; see :func:`granxr.analysis.imaging.voxelize`."""
        from granxr.analysis.imaging import voxelize

        return voxelize(self._obj, resolution, bounds=bounds)

    # -- meshes (Datasets from granxr.open_mesh) ------------------------
    def wall_force(
        self,
        *,
        stress: str = "stress",
        area: str = "area",
        mesh: str | None = None,
    ) -> xr.DataArray:
        """Force on a wall per frame (sum of stress x area);
        see :func:`granxr.analysis.walls.wall_force`."""
        from granxr.analysis.walls import wall_force

        return wall_force(self._obj, stress=stress, area=area, mesh=mesh)

    def mean_pressure(
        self,
        *,
        stress: str = "normal_stress_average",
        area: str = "area",
        mesh: str | None = None,
    ) -> xr.DataArray:
        """Area-weighted mean wall pressure per frame;
        see :func:`granxr.analysis.walls.mean_pressure`."""
        from granxr.analysis.walls import mean_pressure

        return mean_pressure(self._obj, stress=stress, area=area, mesh=mesh)

    def cell_average(
        self,
        variables: str | Sequence[str] | None = None,
        *,
        weights: str | None = "auto",
    ) -> xr.Dataset:
        """Volume- (or area-) weighted mean of cell data per frame (PyGran's
        ``avgCellData``); see :func:`granxr.analysis.cell_data.cell_average`."""
        from granxr.analysis.cell_data import cell_average

        return cell_average(self._obj, variables, weights=weights)


@xr.register_dataarray_accessor("gran")
class GranDataArrayAccessor(_GranBase):
    """``da.gran``: unit conversion for single variables."""

    __slots__ = ()

    def to_units(self, system: str) -> xr.DataArray:
        """Convert to a unit system; see :func:`granxr.units.to_units`."""
        from granxr.units import to_units

        return to_units(self._obj, system)


@xr.register_datatree_accessor("gran")
class GranDataTreeAccessor(_GranBase):
    """``tree.gran``: systems of particles, meshes and contacts."""

    __slots__ = ()

    def to_netcdf(
        self,
        path: str | os.PathLike,
        *,
        overwrite: bool = False,
        compression: str | None = None,
        complevel: int = 4,
        encoding: Mapping | None = None,
        progress: bool | None = None,
    ) -> Path:
        """Write the system as NetCDF groups (atomic); see :func:`granxr.io.system.to_netcdf`."""
        from granxr.io.system import to_netcdf

        return to_netcdf(
            self._obj, path, overwrite=overwrite, compression=compression, complevel=complevel,
            encoding=encoding, progress=progress,
        )  # fmt: skip

    def at_timestep(self, timestep: int) -> xr.DataTree:
        """The parts of the system at one MD step; see :func:`granxr.io.system.at_timestep`."""
        from granxr.io.system import at_timestep

        return at_timestep(self._obj, timestep)
