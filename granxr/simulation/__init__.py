"""Scenes, LIGGGHTS decks, runs, sweeps, ingest, and two-body contact models.

Importing the package needs neither LIGGGHTS nor MPI.
"""

from __future__ import annotations

import importlib

# ``run``, ``sweep`` and ``ingest`` live in ``runner``, ``sweeps`` and ``ingestion``, so the
# names are the functions only (no function shadows its own submodule).
from granxr.simulation.ingestion import ingest
from granxr.simulation.runner import RunResult, run
from granxr.simulation.sweeps import sweep

_LAZY = {
    "Scene": "granxr.simulation.scene:Scene",
    "read_log": "granxr.io.log:read_log",
    "recommend_timestep": "granxr.simulation.timestep:recommend_timestep",
    "contact": "granxr.simulation.contact",
    "calibrate": "granxr.simulation.calibration:calibrate",
    "observables": "granxr.simulation.observables",
    "open_sweep": "granxr.simulation.results:open_sweep",
    "continue_run": "granxr.simulation.restart:continue_run",
    "resume_run": "granxr.simulation.restart:resume_run",
    "open_run": "granxr.simulation.restart:open_run",
    "work_precision": "granxr.simulation.timestep_benchmark:work_precision",
    "plot_work_precision": "granxr.simulation.timestep_benchmark:plot_work_precision",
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
