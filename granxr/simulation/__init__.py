"""Scenes, LIGGGHTS decks, runs, sweeps, ingest, and two-body contact models.

Names are resolved on first use so importing the package needs neither LIGGGHTS nor MPI.
"""

from __future__ import annotations

import importlib

_LAZY = {
    "Scene": "granxr.simulation.scene:Scene",
    "run": "granxr.simulation.run:run",
    "RunResult": "granxr.simulation.run:RunResult",
    "sweep": "granxr.simulation.sweep:sweep",
    "ingest": "granxr.simulation.ingest:ingest",
    "read_log": "granxr.io.log:read_log",
    "recommend_timestep": "granxr.simulation.timestep:recommend_timestep",
    "contact": "granxr.simulation.contact",
}

__all__ = list(_LAZY)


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
