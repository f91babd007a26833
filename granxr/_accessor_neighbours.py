"""Selection, concatenation and neighbour methods of ``ds.gran`` (composed by
:class:`granxr.accessor.GranDatasetAccessor`; one-line delegations, see
:mod:`granxr.accessor`).

Examples
--------
>>> import granxr
>>> ds = granxr.testing.make_trajectory(n_particles=5, n_frames=1, seed=0)
>>> int(ds.gran.select("radius > 0").sizes["particle"])
5
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import xarray as xr

if TYPE_CHECKING:
    from collections.abc import Iterator, Sequence
    from typing import Literal

    from granxr.analysis.regions import Plane, Region


class _NeighbourMethods:
    """``ds.gran`` methods: selection, concatenation, contacts and neighbours."""

    __slots__ = ()
    _obj: Any

    # -- selection and concatenation ------------------------------------
    def select(self, selection: Region | xr.DataArray | str, *, drop: bool = False) -> xr.Dataset:
        """Keep, per frame, particles in a region / mask / query string (``drop`` removes the
        never-selected); see :func:`granxr.analysis.select.select`."""
        from granxr.analysis.select import select

        return select(self._obj, selection, drop=drop)

    def concat(
        self,
        b: xr.Dataset,
        *,
        mode: Literal["+", "+="] = "+",
        ids: Literal["offset", "error"] = "offset",
    ) -> xr.Dataset:
        """Concatenate along ``particle`` (PyGran ``+`` / ``+=``, id-clash rule ``ids``); see
        :func:`granxr.analysis.concat.concat_pair`."""
        from granxr.analysis.concat import concat_pair

        return concat_pair(self._obj, b, mode=mode, ids=ids)

    def iter_particles(self) -> Iterator[xr.Dataset]:
        """Iterate over the particles of one frame (slow path); see
        :func:`granxr.analysis.select.iter_particles`."""
        from granxr.analysis.select import iter_particles

        return iter_particles(self._obj)

    # -- neighbours -----------------------------------------------------
    def contacts(
        self,
        *,
        cutoff: float | None = None,
        skin: float = 0.0,
        backend: Literal["auto", "c", "numpy", "numba"] = "auto",
        progress: bool | None = None,
        among: xr.Dataset | Literal["all", "selection"] = "all",
        body: str | None = None,
    ) -> xr.Dataset:
        """Particle pairs in contact (on a selection, also with particles outside it unless
        ``among="selection"``; ``body="mol"``: not inside one clump); see
        :func:`granxr.analysis.neighbors.contacts`."""
        from granxr.analysis.neighbors import contacts

        return contacts(
            self._obj,
            cutoff=cutoff,
            skin=skin,
            backend=backend,
            progress=progress,
            among=among,
            body=body,
        )

    def overlaps(
        self,
        *,
        skin: float = 0.0,
        backend: Literal["auto", "c", "numpy", "numba"] = "auto",
        progress: bool | None = None,
        among: xr.Dataset | Literal["all", "selection"] = "all",
        body: str | None = None,
    ) -> xr.DataArray:
        """Overlap of every touching pair; see :func:`granxr.analysis.neighbors.overlaps`."""
        from granxr.analysis.neighbors import overlaps

        return overlaps(
            self._obj, skin=skin, backend=backend, progress=progress, among=among, body=body
        )

    def coordination(
        self,
        *,
        cutoff: float | None = None,
        skin: float = 0.0,
        backend: Literal["auto", "c", "numpy", "numba"] = "auto",
        among: xr.Dataset | Literal["all", "selection"] = "all",
        body: str | None = None,
        by_type: bool = False,
    ) -> xr.DataArray:
        """Contacts per particle (on a selection, counted among all particles unless
        ``among="selection"``; ``by_type=True``: per neighbour type, dim ``type_j``);
        see :func:`granxr.analysis.neighbors.coordination`."""
        from granxr.analysis.neighbors import coordination

        return coordination(
            self._obj,
            cutoff=cutoff,
            skin=skin,
            backend=backend,
            among=among,
            body=body,
            by_type=by_type,
        )

    def body_coordination(
        self,
        *,
        body: str = "mol",
        cutoff: float | None = None,
        skin: float = 0.0,
        backend: Literal["auto", "c", "numpy", "numba"] = "auto",
    ) -> xr.DataArray:
        """Bodies (clumps) or free spheres touching each body; see
        :func:`granxr.analysis.neighbors.body_coordination`."""
        from granxr.analysis.neighbors import body_coordination

        return body_coordination(self._obj, body=body, cutoff=cutoff, skin=skin, backend=backend)

    def overlap_filter(
        self,
        fraction: float,
        *,
        backend: Literal["auto", "c", "numpy", "numba"] = "auto",
        among: xr.Dataset | Literal["all", "selection"] = "all",
        body: str | None = None,
    ) -> xr.DataArray:
        """Mask of the particles in no pair overlapping by more than ``fraction`` of the
        reduced radius (PyGran's ``Neighbors.filter``);
        see :func:`granxr.analysis.neighbors.overlap_filter`."""
        from granxr.analysis.neighbors import overlap_filter

        return overlap_filter(self._obj, fraction, backend=backend, among=among, body=body)

    def wall_contacts(self, walls: Plane | Sequence[Plane], *, skin: float = 0.0) -> xr.Dataset:
        """Contacts with primitive walls; see :func:`granxr.analysis.neighbors.wall_contacts`."""
        from granxr.analysis.neighbors import wall_contacts

        return wall_contacts(self._obj, walls, skin=skin)

    def force_chains(
        self,
        *,
        particles: xr.Dataset | None = None,
        angle: float = 45.0,
        min_particles: int = 3,
    ) -> xr.DataArray:
        """Force-chain id per contact of a contacts Dataset (Peters et al. 2005); see
        :func:`granxr.analysis.forcechains.force_chains`."""
        from granxr.analysis.forcechains import force_chains

        return force_chains(
            self._obj,
            particles=particles,
            angle=angle,
            min_particles=min_particles,
        )
