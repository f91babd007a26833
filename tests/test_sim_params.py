"""granxr.params: PyGran's materials as frozen Material values."""

import dataclasses

import pytest

from granxr import params
from granxr.errors import SceneError

FIELDS = [
    "youngs_modulus",
    "poisson_ratio",
    "restitution",
    "friction",
    "rolling_friction",
    "rolling_damping",
    "cohesion_energy_density",
    "yield_stress",
    "density",
    "characteristic_velocity",
]


def test_field_names_are_the_contract():
    assert [f.name for f in dataclasses.fields(params.Material)] == FIELDS


@pytest.mark.parametrize(
    "name, E, nu, coh, yield_, rho",
    [
        ("glass", 63e9, 0.24, 0.05, 62e9, 2500.0),
        ("stearic_acid", 4.15e7, 0.25, 0.033, 2.2e6, 997.164),
        ("organic", 1e7, 0.25, 0.0, 2.2e6, 1000.0),
        ("cohesionless", 1e7, 0.25, 0.0, 2.2e6, 1000.0),
        ("cohesive", 1e7, 0.25, 2e5, 2.2e6, 1000.0),
        ("steel", 2e11, 0.3, 0.0, 2e10, 8050.0),
    ],
)
def test_pygran_values(name, E, nu, coh, yield_, rho):
    m = getattr(params, name)
    assert params.MATERIALS[name] is m
    assert (m.youngs_modulus, m.poisson_ratio, m.cohesion_energy_density) == (E, nu, coh)
    assert (m.yield_stress, m.density) == (yield_, rho)
    assert (m.friction, m.restitution, m.rolling_friction, m.rolling_damping) == (
        0.5,
        0.9,
        0.0,
        0.1,
    )
    assert m.characteristic_velocity == 0.1
    assert all(type(getattr(m, f)) is float for f in FIELDS)


def test_frozen_and_replace_validates():
    with pytest.raises(dataclasses.FrozenInstanceError):
        params.glass.friction = 0.1
    assert params.glass.replace(friction=0.2).friction == 0.2
    with pytest.raises(SceneError, match="restitution"):
        params.glass.replace(restitution=1.5)
    with pytest.raises(SceneError, match="finite"):
        params.glass.replace(density=float("nan"))
    with pytest.raises(SceneError, match="number"):
        params.glass.replace(density="heavy")
