"""Scenes, LIGGGHTS decks, runs, sweeps, ingest, and two-body contact models.

Importing the package needs neither LIGGGHTS nor MPI.
"""

from __future__ import annotations

import importlib

# ``run``, ``sweep`` and ``ingest`` are both functions and submodules of the same name. Binding
# the functions here, after their submodules are imported, keeps ``granxr.simulation.run`` the
# function whatever is imported later (a lazy name would be shadowed by the submodule).
from granxr.simulation.ingest import ingest
from granxr.simulation.run import RunResult, run
from granxr.simulation.sweep import sweep

_LAZY = {
    "Scene": "granxr.simulation.scene:Scene",
    "read_log": "granxr.io.log:read_log",
    "recommend_timestep": "granxr.simulation.timestep:recommend_timestep",
    "contact": "granxr.simulation.contact",
}

__all__ = ["run", "RunResult", "sweep", "ingest", *_LAZY]


def __getattr__(name: str):
    try:
        target = _LAZY[name]
    except KeyError:
        raise AttributeError(f"module 'granxr.simulation' has no attribute {name!r}") from None
    module_name, _, attr = target.partition(":")
    module = importlib.import_module(module_name)
    value = getattr(module, attr) if attr else module
    globals()[name] = value
    return value
