"""Unit conversion and export methods of ``ds.gran`` (composed by
:class:`granxr.accessor.GranDatasetAccessor`; one-line delegations, see
:mod:`granxr.accessor`).

Examples
--------
>>> import granxr
>>> ds = granxr.testing.make_trajectory(n_particles=5, n_frames=1, seed=0)
>>> ds.gran.to_units("cgs").x.attrs["units"]
'cm'
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import xarray as xr

if TYPE_CHECKING:
    import os
    from collections.abc import Sequence
    from pathlib import Path


class _ExportMethods:
    """``ds.gran`` methods: units and export (to_units, to_netcdf, to_dump, to_h5md, to_vtk)."""

    __slots__ = ()
    _obj: Any

    # -- units and export -----------------------------------------------
    def to_units(self, system: str) -> xr.Dataset:
        """Convert to a unit system; see :func:`granxr.units.to_units`."""
        from granxr.units import to_units

        return to_units(self._obj, system)

    def to_netcdf(
        self,
        path: str | os.PathLike,
        *,
        convention: str = "cf",
        compression: str | None = None,
        complevel: int = 4,
        overwrite: bool = False,
        float_type: str | None = None,
        layout: str | None = None,
        progress: bool | None = None,
    ) -> None:
        """Write NetCDF (``convention="cf"`` or ``"amber"``);
        see :func:`granxr.io.export.netcdf.to_netcdf`."""
        from granxr.io.export.netcdf import to_netcdf

        return to_netcdf(
            self._obj,
            path,
            convention=convention,
            compression=compression,
            complevel=complevel,
            overwrite=overwrite,
            float_type=float_type,
            layout=layout,
            progress=progress,
        )

    def to_dump(
        self,
        path: str | os.PathLike,
        *,
        fmt: str = "%.17g",
        overwrite: bool = False,
        columns: Sequence[str] | None = None,
        label: str | None = None,
        progress: bool | None = None,
    ) -> None:
        """Write a LIGGGHTS text dump; see :func:`granxr.io.dump.write.to_dump`."""
        from granxr.io.dump.write import to_dump

        return to_dump(
            self._obj,
            path,
            fmt=fmt,
            overwrite=overwrite,
            columns=columns,
            label=label,
            progress=progress,
        )

    def to_h5md(
        self,
        path: str | os.PathLike,
        *,
        overwrite: bool = False,
        units: str | None = None,
        group: str = "all",
        author: str = "unknown",
        compression: str | None = None,
        progress: bool | None = None,
    ) -> Path:
        """Write H5MD 1.1; see :func:`granxr.io.export.h5md.to_h5md`."""
        from granxr.io.export.h5md import to_h5md

        return to_h5md(
            self._obj,
            path,
            overwrite=overwrite,
            units=units,
            group=group,
            author=author,
            compression=compression,
            progress=progress,
        )

    def to_vtk(
        self,
        folder: str | os.PathLike,
        *,
        overwrite: bool = False,
        name: str | None = None,
        compress: bool = False,
        progress: bool | None = None,
    ) -> Path:
        """Write a ``.vtu`` per frame and a ``.pvd``; see :func:`granxr.io.vtk.write.to_vtk`."""
        from granxr.io.vtk.write import to_vtk

        return to_vtk(
            self._obj,
            folder,
            overwrite=overwrite,
            name=name,
            compress=compress,
            progress=progress,
        )
