"""Two-body contact mechanics: LIGGGHTS force laws, integrators and single collisions.

Models (:mod:`~granxr.simulation.contact.models`) are vectorised numpy force laws built from
materials and radii; :func:`collide` integrates one collision (or a batch of them, broadcast
over xarray dims) with a chosen scheme and returns time series and outcomes.

Examples
--------
>>> from granxr.simulation import contact
>>> m = contact.Hooke(radius=1e-3, youngs_modulus=1e8, poisson_ratio=0.3, density=2500.0,
...                   restitution=0.9, characteristic_velocity=1.0)
>>> out = contact.collide(m, 1.0, steps_per_contact=200)
>>> bool(abs(float(out.restitution) - 0.9) < 2e-3)
True
"""

from __future__ import annotations

import importlib

_LAZY = {
    "ContactModel": "granxr.simulation.contact.models:ContactModel",
    "Hooke": "granxr.simulation.contact.models:Hooke",
    "SpringDashpot": "granxr.simulation.contact.models:Hooke",
    "Hertz": "granxr.simulation.contact.models:Hertz",
    "HertzMindlin": "granxr.simulation.contact.models:Hertz",
    "ThorntonNing": "granxr.simulation.contact.models:ThorntonNing",
    "ThorntonNingLIGGGHTS": "granxr.simulation.contact.thornton_ning_liggghts:ThorntonNingLIGGGHTS",
    "LudingLIGGGHTS": "granxr.simulation.contact.luding_liggghts:LudingLIGGGHTS",
    "HookeHysteresisLIGGGHTS": "granxr.simulation.contact.luding_liggghts:HookeHysteresisLIGGGHTS",
    "HertzStiffnessLIGGGHTS": "granxr.simulation.contact.stiffness_liggghts:HertzStiffnessLIGGGHTS",
    "JKR": "granxr.simulation.contact.models:JKR",
    "KuwabaraKono": "granxr.simulation.contact.models:KuwabaraKono",
    "MaterialValues": "granxr.simulation.contact.models:MaterialValues",
    "ContactKernel": "granxr.simulation.contact.kernels:ContactKernel",
    "INTEGRATORS": "granxr.simulation.contact.integrators:INTEGRATORS",
    "integrate": "granxr.simulation.contact.integrators:integrate",
}

__all__ = [*_LAZY, "collide"]

# Bound eagerly: the submodule of the same name would otherwise replace a lazily resolved
# ``collide`` function on this package as soon as anything imports
# ``granxr.simulation.contact.collide`` (doctests, benchmarks), and ``contact.collide(...)``
# would then call a module.
from granxr.simulation.contact.collide import collide  # noqa: E402


def __getattr__(name: str):
    try:
        target = _LAZY[name]
    except KeyError:
        raise AttributeError(
            f"module 'granxr.simulation.contact' has no attribute {name!r}"
        ) from None
    module_name, _, attr = target.partition(":")
    value = getattr(importlib.import_module(module_name), attr)
    globals()[name] = value
    return value


def __dir__():
    return sorted(set(globals()) | set(_LAZY))
