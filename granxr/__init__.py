"""granxr: LIGGGHTS DEM output as lazily loaded xarray objects.

Examples
--------
>>> import granxr
>>> ds = granxr.testing.make_trajectory(n_particles=10, n_frames=2, seed=0)
>>> ds.sizes["particle"], ds.sizes["frame"]
(10, 2)
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING

from granxr import accessor as _accessor  # noqa: F401  (registers the .gran accessor)
from granxr.options import get_options, set_options

__version__ = "0.1.0"

# Public names resolved on first use, so `import granxr` stays fast and needs
# none of the heavy optional parts (numba, matplotlib, LIGGGHTS, MPI).
_LAZY = {
    "open_trajectory": "granxr.io.trajectory:open_trajectory",
    "open_mesh": "granxr.io.mesh:open_mesh",
    "open_contacts": "granxr.io.local:open_contacts",
    "open_bodies": "granxr.io.bodies:open_bodies",
    "open_system": "granxr.io.system:open_system",
    "read_log": "granxr.io.log:read_log",
    "concat": "granxr.analysis.concat:concat",
    "regions": "granxr.regions",
    "params": "granxr.params",
    "units": "granxr.units",
    "conventions": "granxr.conventions",
    "errors": "granxr.errors",
    "testing": "granxr.testing",
    "analysis": "granxr.analysis",
    "simulation": "granxr.simulation",
    "io": "granxr.io",
}

__all__ = ["__version__", "get_options", "set_options", *_LAZY]


def __getattr__(name: str):
    try:
        target = _LAZY[name]
    except KeyError:
        raise AttributeError(f"module 'granxr' has no attribute {name!r}") from None
    module_name, _, attr = target.partition(":")
    module = importlib.import_module(module_name)
    value = getattr(module, attr) if attr else module
    globals()[name] = value
    return value


def __dir__():
    return sorted(set(globals()) | set(_LAZY))


if TYPE_CHECKING:  # for type checkers and IDEs only
    from granxr import (
        analysis,
        conventions,
        errors,
        io,
        params,
        regions,
        simulation,
        testing,
        units,
    )
    from granxr.analysis.concat import concat
    from granxr.io.bodies import open_bodies
    from granxr.io.local import open_contacts
    from granxr.io.log import read_log
    from granxr.io.mesh import open_mesh
    from granxr.io.system import open_system
    from granxr.io.trajectory import open_trajectory
