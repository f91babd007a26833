"""The ``.gran`` accessor on Dataset, DataArray and DataTree.

Every method is a one-line delegation to a pure function in ``granxr.analysis``
or ``granxr.io`` that takes the object as its first argument; the accessor holds
no logic and no state. Functions are imported when first called so that
``import granxr`` stays fast.

Examples
--------
>>> import granxr
>>> ds = granxr.testing.make_trajectory(n_particles=5, n_frames=1, seed=0)
>>> ds.gran.to_units("micro").x.attrs["units"]
'um'
"""

from __future__ import annotations

import importlib
from typing import Any

import xarray as xr


def _call(target: str, obj: Any, *args: Any, **kwargs: Any) -> Any:
    module_name, _, attr = target.partition(":")
    return getattr(importlib.import_module(module_name), attr)(obj, *args, **kwargs)


class _GranBase:
    __slots__ = ("_obj",)

    def __init__(self, obj: Any) -> None:
        self._obj = obj


@xr.register_dataset_accessor("gran")
class GranDatasetAccessor(_GranBase):
    """DEM analysis and export for particle, mesh and contact Datasets (``ds.gran``)."""

    __slots__ = ()

    # -- units and export -------------------------------------------------
    def to_units(self, system: str) -> xr.Dataset:
        """Convert to a unit system; see :func:`granxr.units.to_units`."""
        return _call("granxr.units:to_units", self._obj, system)

    def to_netcdf(self, path, **kwargs):
        """Write NetCDF (``convention="cf"`` or ``"amber"``);
        see :func:`granxr.io.netcdf.to_netcdf`."""
        return _call("granxr.io.netcdf:to_netcdf", self._obj, path, **kwargs)

    def to_dump(self, path, **kwargs):
        """Write a LIGGGHTS text dump; see :func:`granxr.io.dump_write.to_dump`."""
        return _call("granxr.io.dump_write:to_dump", self._obj, path, **kwargs)

    def to_h5md(self, path, **kwargs):
        """Write H5MD 1.1; see :func:`granxr.io.h5md.to_h5md`."""
        return _call("granxr.io.h5md:to_h5md", self._obj, path, **kwargs)

    def to_vtk(self, folder, **kwargs):
        """Write a ``.vtu`` per frame and a ``.pvd``; see :func:`granxr.io.vtk_write.to_vtk`."""
        return _call("granxr.io.vtk_write:to_vtk", self._obj, folder, **kwargs)

    # -- selection and concatenation --------------------------------------
    def select(self, selection, *, drop=False):
        """Keep, per frame, particles in a region / mask / query string (``drop`` removes the
        never-selected); see :func:`granxr.analysis.select.select`."""
        return _call("granxr.analysis.select:select", self._obj, selection, drop=drop)

    def concat(self, other, *, mode="+", ids="offset"):
        """Concatenate along ``particle`` (PyGran ``+`` / ``+=``, id-clash rule ``ids``); see
        :func:`granxr.analysis.concat.concat_pair`."""
        return _call("granxr.analysis.concat:concat_pair", self._obj, other, mode=mode, ids=ids)

    def iter_particles(self):
        """Iterate over the particles of one frame (slow path); see
        :func:`granxr.analysis.select.iter_particles`."""
        return _call("granxr.analysis.select:iter_particles", self._obj)

    # -- neighbours -------------------------------------------------------
    def contacts(self, **kwargs):
        """Particle pairs in contact; see :func:`granxr.analysis.neighbors.contacts`."""
        return _call("granxr.analysis.neighbors:contacts", self._obj, **kwargs)

    def overlaps(self, **kwargs):
        """Overlap of every touching pair; see :func:`granxr.analysis.neighbors.overlaps`."""
        return _call("granxr.analysis.neighbors:overlaps", self._obj, **kwargs)

    def coordination(self, **kwargs):
        """Contacts per particle; see :func:`granxr.analysis.neighbors.coordination`."""
        return _call("granxr.analysis.neighbors:coordination", self._obj, **kwargs)

    def wall_contacts(self, walls, **kwargs):
        """Contacts with primitive walls; see :func:`granxr.analysis.neighbors.wall_contacts`."""
        return _call("granxr.analysis.neighbors:wall_contacts", self._obj, walls, **kwargs)

    def force_chains(self, **kwargs):
        """Force-chain id per contact of a contacts Dataset (Peters et al. 2005); see
        :func:`granxr.analysis.forcechains.force_chains`."""
        return _call("granxr.analysis.forcechains:force_chains", self._obj, **kwargs)

    # -- structure and mixing ---------------------------------------------
    def rdf(self, **kwargs):
        """Radial distribution function; see :func:`granxr.analysis.structure.rdf`."""
        return _call("granxr.analysis.structure:rdf", self._obj, **kwargs)

    def radius_of_gyration(self, **kwargs):
        """See :func:`granxr.analysis.structure.radius_of_gyration`."""
        return _call("granxr.analysis.structure:radius_of_gyration", self._obj, **kwargs)

    def center_of_mass(self, **kwargs):
        """See :func:`granxr.analysis.structure.center_of_mass`."""
        return _call("granxr.analysis.structure:center_of_mass", self._obj, **kwargs)

    def packing_fraction(self, region=None, **kwargs):
        """Solid volume fraction of a region (default the box), spheres cut exactly; see
        :func:`granxr.analysis.structure.packing_fraction`."""
        return _call("granxr.analysis.structure:packing_fraction", self._obj, region, **kwargs)

    def density_profile(self, axis="z", **kwargs):
        """See :func:`granxr.analysis.structure.density_profile`."""
        return _call("granxr.analysis.structure:density_profile", self._obj, axis, **kwargs)

    def angle_of_repose(self, **kwargs):
        """See :func:`granxr.analysis.structure.angle_of_repose`."""
        return _call("granxr.analysis.structure:angle_of_repose", self._obj, **kwargs)

    def segregation_intensity(self, **kwargs):
        """Danckwerts intensity of segregation;
        see :func:`granxr.analysis.mixing.segregation_intensity`."""
        return _call("granxr.analysis.mixing:segregation_intensity", self._obj, **kwargs)

    def scale_of_segregation(self, **kwargs):
        """Danckwerts scale of segregation;
        see :func:`granxr.analysis.mixing.scale_of_segregation`."""
        return _call("granxr.analysis.mixing:scale_of_segregation", self._obj, **kwargs)

    def lacey_index(self, **kwargs):
        """Lacey mixing index; see :func:`granxr.analysis.mixing.lacey_index`."""
        return _call("granxr.analysis.mixing:lacey_index", self._obj, **kwargs)

    # -- temporal ---------------------------------------------------------
    def msd(self, **kwargs):
        """Mean squared displacement; see :func:`granxr.analysis.temporal.msd`."""
        return _call("granxr.analysis.temporal:msd", self._obj, **kwargs)

    def kinetic_energy(self, **kwargs):
        """See :func:`granxr.analysis.temporal.kinetic_energy`."""
        return _call("granxr.analysis.temporal:kinetic_energy", self._obj, **kwargs)

    def granular_temperature(self, **kwargs):
        """See :func:`granxr.analysis.temporal.granular_temperature`."""
        return _call("granxr.analysis.temporal:granular_temperature", self._obj, **kwargs)

    def flow_rate(self, plane, **kwargs):
        """Mass and number flow through a plane; see :func:`granxr.analysis.temporal.flow_rate`."""
        return _call("granxr.analysis.temporal:flow_rate", self._obj, plane, **kwargs)

    def series(self, var, reduce="mean", **kwargs):
        """Per-frame reduction of a variable; see :func:`granxr.analysis.temporal.series`."""
        return _call("granxr.analysis.temporal:series", self._obj, var, reduce, **kwargs)

    def wall_collisions(self, *args, **kwargs):
        """See :func:`granxr.analysis.temporal.wall_collisions`."""
        return _call("granxr.analysis.temporal:wall_collisions", self._obj, *args, **kwargs)

    # -- imaging ----------------------------------------------------------
    def slice_image(self, lo, hi, **kwargs):
        """Rasterised cross-sections of spheres in a slab; see
        :func:`granxr.analysis.imaging.slice_image`."""
        return _call("granxr.analysis.imaging:slice_image", self._obj, lo, hi, **kwargs)

    def voxelize(self, resolution, **kwargs):
        """3D boolean occupancy; see :func:`granxr.analysis.imaging.voxelize`."""
        return _call("granxr.analysis.imaging:voxelize", self._obj, resolution, **kwargs)

    # -- meshes (Datasets from granxr.open_mesh) --------------------------
    def wall_force(self, **kwargs):
        """Force on a wall per frame (sum of stress x area);
        see :func:`granxr.analysis.walls.wall_force`."""
        return _call("granxr.analysis.walls:wall_force", self._obj, **kwargs)

    def mean_pressure(self, **kwargs):
        """Area-weighted mean wall pressure per frame;
        see :func:`granxr.analysis.walls.mean_pressure`."""
        return _call("granxr.analysis.walls:mean_pressure", self._obj, **kwargs)


@xr.register_dataarray_accessor("gran")
class GranDataArrayAccessor(_GranBase):
    """``da.gran``: unit conversion for single variables."""

    __slots__ = ()

    def to_units(self, system: str) -> xr.DataArray:
        """Convert to a unit system; see :func:`granxr.units.to_units`."""
        return _call("granxr.units:to_units", self._obj, system)


if hasattr(xr, "register_datatree_accessor"):

    @xr.register_datatree_accessor("gran")
    class GranDataTreeAccessor(_GranBase):
        """``tree.gran``: systems of particles, meshes and contacts."""

        __slots__ = ()

        def to_netcdf(self, path, **kwargs):
            """Write the system as NetCDF groups (atomic);
            see :func:`granxr.io.system.to_netcdf`."""
            return _call("granxr.io.system:to_netcdf", self._obj, path, **kwargs)

        def at_timestep(self, timestep):
            """The parts of the system at one MD step; see :func:`granxr.io.system.at_timestep`."""
            return _call("granxr.io.system:at_timestep", self._obj, timestep)
