"""Materials database: PyGran's six materials as frozen :class:`Material` values.

Values are those of PyGran's params module (``pygran_params/__init__.py`` of the
PyGran.params repository, commit 9bce954, PyGran 1.x era), all SI units. PyGran's
``cohesionless`` material has no cohesion entry; it is ``0.0`` here, which is what
the name means. PyGran's ``yieldPress`` is :attr:`Material.yield_stress`.

Examples
--------
>>> from granxr import params
>>> params.glass.youngs_modulus
63000000000.0
>>> wet = params.glass.replace(cohesion_energy_density=1e4)
>>> wet.cohesion_energy_density, params.glass.cohesion_energy_density
(10000.0, 0.05)
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

from granxr.errors import SceneError

__all__ = [
    "Material",
    "glass",
    "stearic_acid",
    "organic",
    "cohesionless",
    "cohesive",
    "steel",
    "MATERIALS",
]


@dataclasses.dataclass(frozen=True)
class Material:
    """Mechanical properties of one particle or wall material (SI units).

    Parameters
    ----------
    youngs_modulus : float
        Young's modulus E (Pa), > 0.
    poisson_ratio : float
        Poisson's ratio, in (-1, 0.5].
    restitution : float
        Coefficient of restitution, in (0, 1].
    friction : float
        Coefficient of (sliding) friction, >= 0.
    rolling_friction : float
        Coefficient of rolling friction, >= 0.
    rolling_damping : float
        Coefficient of rolling viscous damping (LIGGGHTS
        ``coefficientRollingViscousDamping``), >= 0.
    cohesion_energy_density : float
        Cohesion energy density (J m-3), >= 0 (used by ``sjkr``/``sjkr2``).
    yield_stress : float
        Yield pressure (Pa), > 0 (PyGran ``yieldPress``; elasto-plastic models).
    density : float
        Particle density (kg m-3), > 0.
    characteristic_velocity : float
        Characteristic impact velocity (m s-1), > 0 (needed by LIGGGHTS' ``hooke``).

    Examples
    --------
    >>> m = Material(1e7, 0.25, 0.9, 0.5, 0.0, 0.1, 0.0, 2.2e6, 1000.0, 0.1)
    >>> m.replace(friction=0.3).friction
    0.3
    """

    youngs_modulus: float
    poisson_ratio: float
    restitution: float
    friction: float
    rolling_friction: float
    rolling_damping: float
    cohesion_energy_density: float
    yield_stress: float
    density: float
    characteristic_velocity: float

    def __post_init__(self) -> None:
        for field in dataclasses.fields(self):
            value = getattr(self, field.name)
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise SceneError(f"Material.{field.name} must be a number, got {value!r}")
            value = float(value)
            if not math.isfinite(value):
                raise SceneError(f"Material.{field.name} must be finite, got {value!r}")
            object.__setattr__(self, field.name, value)
        checks = {
            "youngs_modulus": self.youngs_modulus > 0,
            "poisson_ratio": -1.0 < self.poisson_ratio <= 0.5,
            "restitution": 0.0 < self.restitution <= 1.0,
            "friction": self.friction >= 0,
            "rolling_friction": self.rolling_friction >= 0,
            "rolling_damping": self.rolling_damping >= 0,
            "cohesion_energy_density": self.cohesion_energy_density >= 0,
            "yield_stress": self.yield_stress > 0,
            "density": self.density > 0,
            "characteristic_velocity": self.characteristic_velocity > 0,
        }
        for name, ok in checks.items():
            if not ok:
                raise SceneError(f"Material.{name} out of range: {getattr(self, name)!r}")

    def replace(self, **changes: Any) -> Material:
        """Return a copy with some properties changed (validated again).

        Examples
        --------
        >>> steel.replace(restitution=0.5).restitution
        0.5
        """
        return dataclasses.replace(self, **changes)

    def to_dict(self) -> dict[str, float]:
        """Return the properties as a plain ``dict`` (for TOML and NetCDF attrs).

        Examples
        --------
        >>> organic.to_dict()["density"]
        1000.0
        """
        return dataclasses.asdict(self)


def _pygran(d: dict[str, float]) -> Material:
    # PyGran's LIGGGHTS-style keys -> granxr field names
    return Material(
        youngs_modulus=d["youngsModulus"],
        poisson_ratio=d["poissonsRatio"],
        restitution=d["coefficientRestitution"],
        friction=d["coefficientFriction"],
        rolling_friction=d["coefficientRollingFriction"],
        rolling_damping=d["coefficientRollingViscousDamping"],
        cohesion_energy_density=d.get("cohesionEnergyDensity", 0.0),
        yield_stress=d["yieldPress"],
        density=d["density"],
        characteristic_velocity=d["characteristicVelocity"],
    )


_COMMON = {
    "coefficientFriction": 0.5,
    "coefficientRollingFriction": 0.0,
    "coefficientRestitution": 0.9,
    "coefficientRollingViscousDamping": 0.1,
    "characteristicVelocity": 0.1,
}

glass = _pygran(
    {
        **_COMMON,
        "youngsModulus": 63e9,
        "poissonsRatio": 0.24,
        "cohesionEnergyDensity": 0.05,
        "yieldPress": 62e9,
        "density": 2500.0,
    }
)
stearic_acid = _pygran(
    {
        **_COMMON,
        "youngsModulus": 4.15e7,
        "poissonsRatio": 0.25,
        "cohesionEnergyDensity": 0.033,
        "yieldPress": 2.2e6,
        "density": 997.164,
    }
)
organic = _pygran(
    {
        **_COMMON,
        "youngsModulus": 1e7,
        "poissonsRatio": 0.25,
        "cohesionEnergyDensity": 0.0,
        "yieldPress": 2.2e6,
        "density": 1000.0,
    }
)
cohesionless = _pygran(
    {**_COMMON, "youngsModulus": 1e7, "poissonsRatio": 0.25, "yieldPress": 2.2e6, "density": 1000.0}
)
cohesive = _pygran(
    {
        **_COMMON,
        "youngsModulus": 1e7,
        "poissonsRatio": 0.25,
        "cohesionEnergyDensity": 2e5,
        "yieldPress": 2.2e6,
        "density": 1000.0,
    }
)
steel = _pygran(
    {
        **_COMMON,
        "youngsModulus": 2e11,
        "poissonsRatio": 0.3,
        "cohesionEnergyDensity": 0.0,
        "yieldPress": 2e10,
        "density": 8050.0,
    }
)

#: The six built-in materials by name (as used in TOML scenes).
MATERIALS: dict[str, Material] = {
    "glass": glass,
    "stearic_acid": stearic_acid,
    "organic": organic,
    "cohesionless": cohesionless,
    "cohesive": cohesive,
    "steel": steel,
}
