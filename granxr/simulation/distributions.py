"""Particle radius distributions of a scene's species.

:class:`Constant` and :class:`Discrete` are written to the deck as they are.
LIGGGHTS-PUBLIC 3.8 particle templates only take constant radii, so the continuous
:class:`Gaussian` and :class:`Lognormal` are written as five radius classes at
``mean + k*std`` (k = -2..2) with Gaussian number weights.

Examples
--------
>>> from granxr.simulation.distributions import Discrete, radius_distribution
>>> Discrete((0.001, 0.002), (1, 1)).bins()
((0.001, 0.002), (0.5, 0.5))
>>> radius_distribution(0.001, "radius")
Constant(radius=0.001)
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from typing import Any

from granxr.errors import SceneError
from granxr.simulation._validate import number, set_field, vector

__all__ = [
    "Constant",
    "Discrete",
    "Gaussian",
    "Lognormal",
    "RadiusDistribution",
    "radius_distribution",
]


@dataclasses.dataclass(frozen=True)
class Constant:
    """One radius (m).

    Examples
    --------
    >>> Constant(0.001).bins()
    ((0.001,), (1.0,))
    """

    radius: float
    kind = "constant"

    def __post_init__(self) -> None:
        set_field(self, "radius", number(self.radius, "Constant.radius", positive=True))

    def bins(self) -> tuple[tuple[float, ...], tuple[float, ...]]:
        """Radii and number fractions written to the deck."""
        return (self.radius,), (1.0,)


@dataclasses.dataclass(frozen=True)
class Discrete:
    """Several radii (m) with number fractions ``weights`` (normalised to 1).

    Examples
    --------
    >>> Discrete((0.001, 0.002), (1, 3)).bins()
    ((0.001, 0.002), (0.25, 0.75))
    """

    radii: tuple[float, ...]
    weights: tuple[float, ...]
    kind = "discrete"

    def __post_init__(self) -> None:
        if len(self.radii) == 0 or len(self.radii) != len(self.weights):
            raise SceneError("Discrete needs as many weights as radii (at least one)")
        set_field(self, "radii", vector(self.radii, "Discrete.radii", len(self.radii)))
        set_field(self, "weights", vector(self.weights, "Discrete.weights", len(self.weights)))
        if any(r <= 0 for r in self.radii) or any(w < 0 for w in self.weights):
            raise SceneError("Discrete radii must be > 0 and weights >= 0")
        if sum(self.weights) <= 0:
            raise SceneError("Discrete weights must not all be zero")

    def bins(self) -> tuple[tuple[float, ...], tuple[float, ...]]:
        """Radii and number fractions written to the deck."""
        total = sum(self.weights)
        return self.radii, tuple(w / total for w in self.weights)


# five classes at mean + k*std, k = -2..2, with Gaussian number weights
_Z = (-2.0, -1.0, 0.0, 1.0, 2.0)
_ZW = tuple(math.exp(-0.5 * z * z) for z in _Z)


def _normal_bins(values: Sequence[float]) -> tuple[tuple[float, ...], tuple[float, ...]]:
    total = sum(_ZW)
    return tuple(values), tuple(w / total for w in _ZW)


@dataclasses.dataclass(frozen=True)
class Gaussian:
    """Normal radius distribution (number based), ``mean`` and ``std`` in m.

    Written as five radius classes at ``mean + k*std`` (k = -2..2) with normal weights;
    ``mean - 2*std`` must stay above 3 % of the mean.

    Examples
    --------
    >>> radii, weights = Gaussian(0.001, 0.0001).bins()
    >>> radii[2], round(sum(weights), 12)
    (0.001, 1.0)
    """

    mean: float
    std: float
    kind = "gaussian"

    def __post_init__(self) -> None:
        set_field(self, "mean", number(self.mean, "Gaussian.mean", positive=True))
        set_field(self, "std", number(self.std, "Gaussian.std", positive=True))
        if self.mean - 2 * self.std <= 0.03 * self.mean:
            raise SceneError("Gaussian.std too large: mean - 2*std must stay > 0")

    def bins(self) -> tuple[tuple[float, ...], tuple[float, ...]]:
        """Radii and number fractions written to the deck."""
        return _normal_bins([self.mean + z * self.std for z in _Z])


@dataclasses.dataclass(frozen=True)
class Lognormal:
    """Log-normal radius distribution: ``ln(r)`` has mean ``mu`` and std ``sigma``.

    Written as five radius classes at ``exp(mu + k*sigma)`` (k = -2..2), which must all be
    finite and > 0 (``mu`` is the log of a radius in m: ``Lognormal(1000, 1)`` is refused).

    Examples
    --------
    >>> import math
    >>> radii, _ = Lognormal(math.log(0.001), 0.1).bins()
    >>> round(radii[2], 9)
    0.001
    >>> Lognormal(1000, 1)  # doctest: +ELLIPSIS
    Traceback (most recent call last):
    ...
    granxr.errors.SceneError: Lognormal(mu=1000.0, sigma=1.0): the radius classes ... > 0 ...
    """

    mu: float
    sigma: float
    kind = "lognormal"

    def __post_init__(self) -> None:
        set_field(self, "mu", number(self.mu, "Lognormal.mu"))
        set_field(self, "sigma", number(self.sigma, "Lognormal.sigma", positive=True))
        try:
            radii = self.bins()[0]
        except OverflowError:
            radii = (math.inf,)
        if not all(0 < r < math.inf for r in radii):
            raise SceneError(f"{self!r}: the radius classes exp(mu + k*sigma), k = -2..2, must "
                             "be finite and > 0 (mu is ln of a radius in m)")  # fmt: skip

    def bins(self) -> tuple[tuple[float, ...], tuple[float, ...]]:
        """Radii and number fractions written to the deck."""
        return _normal_bins([math.exp(self.mu + z * self.sigma) for z in _Z])


RadiusDistribution = Constant | Discrete | Gaussian | Lognormal
_RADIUS_KINDS = {c.kind: c for c in (Constant, Discrete, Gaussian, Lognormal)}


def radius_distribution(value: Any, what: str) -> RadiusDistribution:
    """A radius distribution from itself, a number (:class:`Constant`) or a table with ``kind``.

    Raises
    ------
    SceneError
        For an unknown ``kind`` or a value that is none of these.

    Examples
    --------
    >>> radius_distribution({"kind": "gaussian", "mean": 0.001, "std": 1e-4}, "radius")
    Gaussian(mean=0.001, std=0.0001)
    """
    if isinstance(value, tuple(_RADIUS_KINDS.values())):
        return value
    if isinstance(value, (int, float)) and not isinstance(value, bool):
        return Constant(value)
    if isinstance(value, dict):
        data = dict(value)
        cls = _RADIUS_KINDS.get(data.pop("kind", "constant"))
        if cls is None:
            raise SceneError(f"{what}: unknown radius kind; known: {sorted(_RADIUS_KINDS)}")
        try:
            return cls(**data)
        except TypeError as exc:
            raise SceneError(f"{what}: {exc}") from None
    raise SceneError(f"{what} must be a radius distribution, got {value!r}")
