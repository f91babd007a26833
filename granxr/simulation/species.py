"""Particle species of a scene: :class:`Species` (material, radius distribution, number
fraction), rigid multisphere :class:`Clump` shapes, and :class:`Insertion` (how particles
enter the domain). Validated, frozen dataclasses, re-exported by
:mod:`granxr.simulation.parts` and :mod:`granxr.simulation.scene`.

Examples
--------
>>> from granxr.regions import Box
>>> from granxr.simulation.species import Insertion
>>> Insertion("pack", region=Box((0, 0, 0), (1, 1, 1)), count=10).region.volume
1.0
"""

from __future__ import annotations

import dataclasses

from granxr.errors import SceneError
from granxr.params import Material
from granxr.simulation._validate import (
    Region,
    check_identifier,
    choice,
    integer,
    material,
    number,
    scene_region,
    set_field,
    vector,
)
from granxr.simulation.distributions import RadiusDistribution, radius_distribution

__all__ = ["Clump", "Species", "Insertion"]


@dataclasses.dataclass(frozen=True)
class Clump:
    """A rigid multisphere particle (LIGGGHTS ``fix particletemplate/multisphere``):
    ``spheres`` as ``(x, y, z, r)`` in the body frame (m), ``ntry`` Monte Carlo points
    LIGGGHTS uses for its mass, centre and inertia. A species with a clump inserts clumps
    (``fix multisphere`` integrates them; the plain sphere species of the same scene are
    integrated by ``fix nve/sphere``, and LIGGGHTS writes ``mol`` -1 for them).

    Examples
    --------
    >>> c = Clump(((0, 0, 0, 0.002), (0.002, 0, 0, 0.002)))
    >>> c.nspheres, c.max_radius
    (2, 0.002)
    """

    spheres: tuple[tuple[float, float, float, float], ...]
    ntry: int = 100000

    def __post_init__(self) -> None:
        spheres = tuple(vector(s, "Clump sphere (x, y, z, r)", 4) for s in self.spheres)
        if not spheres:
            raise SceneError("a Clump needs at least one sphere")
        for s in spheres:
            number(s[3], "Clump sphere radius", positive=True)
        set_field(self, "spheres", spheres)
        integer(self.ntry, "Clump.ntry")

    @property
    def nspheres(self) -> int:
        """Number of spheres."""
        return len(self.spheres)

    @property
    def max_radius(self) -> float:
        """The largest sphere radius."""
        return max(s[3] for s in self.spheres)


@dataclasses.dataclass(frozen=True)
class Species:
    """A kind of particle: its material, radius distribution and number fraction
    (a mass fraction with ``Scene.fraction_basis="mass"``). With a :class:`Clump` the
    particles are rigid multisphere bodies; ``radius`` is then None (set to the clump's
    largest sphere radius).

    Examples
    --------
    >>> from granxr.simulation.distributions import Constant
    >>> Species("grain", "stearic_acid", Constant(0.001)).material.density
    997.164
    """

    name: str
    material: Material
    radius: RadiusDistribution
    fraction: float = 1.0
    clump: Clump | None = None

    def __post_init__(self) -> None:
        check_identifier(self.name, "species name")
        set_field(self, "material", material(self.material, f"species {self.name!r} material"))
        if self.clump is not None:
            _clump_species(self)
        set_field(self, "radius", radius_distribution(self.radius, f"species {self.name!r} radius"))
        set_field(self, "fraction", number(self.fraction, "Species.fraction", positive=True))


def _clump_species(sp: Species) -> None:
    """A clump species: its radius is the clump's largest sphere radius (None or that)."""
    from granxr.simulation.distributions import Constant

    clump = Clump(**sp.clump) if isinstance(sp.clump, dict) else sp.clump
    if not isinstance(clump, Clump):
        raise SceneError(f"species {sp.name!r} clump must be a Clump, got {sp.clump!r}")
    set_field(sp, "clump", clump)
    if sp.radius is not None:
        given = radius_distribution(sp.radius, f"species {sp.name!r} radius")
        if [float(r) for r in given.bins()[0]] != [clump.max_radius]:
            raise SceneError(
                f"species {sp.name!r} has a clump: its radius is the clump's largest sphere "
                f"radius {clump.max_radius!r} (give radius=None), not {sp.radius!r}"
            )
    set_field(sp, "radius", Constant(clump.max_radius))


@dataclasses.dataclass(frozen=True)
class Insertion:
    """How particles enter: ``pack`` (fill a region once, by ``count`` or
    ``volume_fraction``), ``rate`` (``count`` particles at ``rate`` per second into a
    region) or ``stream`` (``count`` at ``rate`` per second through the STL ``face``
    named in :attr:`Scene.meshes`, extruded by ``extrude_length``).

    ``species`` (names) limits a stage's insertion (:attr:`Stage.insertion`) to those
    species, in their number fractions.
    ``velocity_spread`` (m/s per component) draws each particle's velocity uniformly in
    ``velocity +- velocity_spread`` (LIGGGHTS ``vel uniform``); ``orientation="random"``
    inserts clumps in random orientations (only for :class:`Clump` species).

    Examples
    --------
    >>> from granxr.regions import Box
    >>> Insertion("pack", region=Box((0, 0, 0), (1, 1, 1)), volume_fraction=0.3).kind
    'pack'
    """

    kind: str
    region: Region | None = None
    count: int | None = None
    volume_fraction: float | None = None
    rate: float | None = None
    face: str | None = None
    extrude_length: float | None = None
    velocity: tuple[float, float, float] = (0.0, 0.0, 0.0)
    insert_every: int | None = None
    velocity_spread: tuple[float, float, float] | None = None
    orientation: str | None = None
    species: tuple[str, ...] | None = None

    def __post_init__(self) -> None:
        if self.species is not None:
            if isinstance(self.species, str) or not self.species:
                raise SceneError(f"Insertion.species must name species, got {self.species!r}")
            set_field(self, "species", tuple(
                check_identifier(n, "Insertion.species name") for n in self.species))  # fmt: skip
        choice(self.kind, "Insertion.kind", ("pack", "rate", "stream"))
        set_field(self, "velocity", vector(self.velocity, "Insertion.velocity"))
        if self.velocity_spread is not None:
            spread = vector(self.velocity_spread, "Insertion.velocity_spread")
            if any(v < 0 for v in spread):
                raise SceneError(f"Insertion.velocity_spread must be >= 0, got {spread}")
            set_field(self, "velocity_spread", spread)
        choice(self.orientation, "Insertion.orientation", (None, "random"))
        if self.count is not None:
            integer(self.count, "Insertion.count")
        if self.insert_every is not None:
            integer(self.insert_every, "Insertion.insert_every")
        if self.kind in ("pack", "rate"):
            if self.region is None:
                raise SceneError(f"Insertion {self.kind!r} needs a region")
            set_field(self, "region", scene_region(self.region, "Insertion.region"))
        if self.kind == "pack":
            if (self.count is None) == (self.volume_fraction is None):
                raise SceneError("Insertion 'pack' needs exactly one of count, volume_fraction")
            if self.volume_fraction is not None:
                vf = number(self.volume_fraction, "Insertion.volume_fraction", positive=True)
                if vf >= 0.74:
                    raise SceneError("Insertion.volume_fraction must be < 0.74")
                set_field(self, "volume_fraction", vf)
        else:
            if self.count is None or self.rate is None:
                raise SceneError(f"Insertion {self.kind!r} needs count and rate")
            set_field(self, "rate", number(self.rate, "Insertion.rate", positive=True))
        if self.kind == "stream":
            if self.face is None:
                raise SceneError("Insertion 'stream' needs face (the name of an STL mesh)")
            check_identifier(self.face, "Insertion.face")
            if self.extrude_length is not None:
                set_field(
                    self,
                    "extrude_length",
                    number(self.extrude_length, "Insertion.extrude_length", positive=True),
                )
