"""Observables of a run: numbers from its system, for calibration and sweeps.

Each function here returns an *observable*: a callable ``f(system) -> float`` of a run's
system (the DataTree of :meth:`RunResult.open <granxr.simulation.runner.RunResult.open>`,
or a particles Dataset), built on the ``.gran`` analysis. Any function of the system is an
observable too. :func:`analyzer` turns a mapping ``{name: observable}`` into the sweep's
``analyze(result) -> {name: number}``; :func:`granxr.simulation.calibrate` takes the
mapping directly.

Examples
--------
>>> from granxr.testing import make_trajectory
>>> ds = make_trajectory(n_particles=50, n_frames=2, seed=0)
>>> observe = {"ke": final_kinetic_energy(), "z": mean_coordination()}
>>> sorted({name: f(ds) for name, f in observe.items()})
['ke', 'z']
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from typing import Any

import xarray as xr

__all__ = [
    "angle_of_repose",
    "packing_fraction",
    "discharge_rate",
    "mean_coordination",
    "final_kinetic_energy",
    "particles_of",
    "analyzer",
]


def particles_of(system: Any) -> xr.Dataset:
    """The particles Dataset of a run's system (a DataTree with ``/particles``, or a Dataset).

    Examples
    --------
    >>> import xarray as xr
    >>> from granxr.testing import make_trajectory
    >>> ds = make_trajectory(n_particles=3, n_frames=1, seed=0)
    >>> particles_of(xr.DataTree.from_dict({"particles": ds})).sizes["particle"]
    3
    """
    if isinstance(system, xr.Dataset):
        return system
    if isinstance(system, xr.DataTree):
        if "particles" not in system.children:
            raise KeyError(f"the run's system has no /particles group (it has "
                           f"{sorted(system.children)})")  # fmt: skip
        return system["particles"].to_dataset()
    raise TypeError(f"an observable needs a DataTree or a Dataset, got {type(system).__name__}")


class _Observable:
    def __init__(self, label: str, fn: Callable[[xr.Dataset], float]) -> None:
        self.label, self.fn = label, fn

    def __call__(self, system: Any) -> float:
        return float(self.fn(particles_of(system)))

    def __repr__(self) -> str:
        return f"<observable {self.label}>"


def _last(ds: xr.Dataset, frame: int) -> xr.Dataset:
    return ds.isel(frame=[frame])


def angle_of_repose(*, frame: int = -1, **kwargs: Any) -> Callable:
    """The heap's angle of repose (degrees) in one frame (the last by default).

    ``kwargs`` go to ``ds.gran.angle_of_repose`` (``center``, ``kind``, ``bins``, ``fit``).

    Examples
    --------
    >>> import numpy as np, xarray as xr
    >>> rng = np.random.default_rng(0)
    >>> p = rng.uniform(-1, 1, (20000, 3)) * [1, 1, 0.58]
    >>> cone = p[p[:, 2] >= 0]
    >>> cone = cone[cone[:, 2] <= (1 - np.hypot(cone[:, 0], cone[:, 1])) * np.tan(np.pi / 6)]
    >>> ds = xr.Dataset({k: (("frame", "particle"), cone[None, :, i]) for i, k in enumerate("xyz")})
    >>> ds["radius"] = xr.zeros_like(ds.x)
    >>> round(angle_of_repose()(ds))
    30
    """
    return _Observable(
        f"angle_of_repose({kwargs})",
        lambda ds: _last(ds, frame).gran.angle_of_repose(**kwargs).values[-1],
    )


def packing_fraction(region: Any = None, *, frame: int = -1) -> Callable:
    """Bulk packing fraction (solid volume fraction) of ``region`` in one frame.

    Multiply by the particle density for the bulk density. ``region`` as in
    ``ds.gran.packing_fraction`` (default: the simulation box).

    Examples
    --------
    >>> from granxr.testing import cubic_lattice
    >>> round(packing_fraction()(cubic_lattice("sc", cells=3)), 4)
    0.5236
    """
    return _Observable(
        f"packing_fraction({region!r})",
        lambda ds: _last(ds, frame).gran.packing_fraction(region).values[-1],
    )


def discharge_rate(plane: Any, *, quantity: str = "mass", start: int = 0,
                   density: float | None = None) -> Callable:  # fmt: skip
    """Mean discharge (flow) rate through ``plane`` from frame ``start`` to the last.

    The net crossings towards the plane's normal (``ds.gran.flow_rate``) summed over the
    frames after ``start``, divided by the time between frame ``start`` and the last
    (kg/s for ``quantity="mass"``, particles/s for ``"number"``; per timestep when the
    trajectory has no ``time``).

    Examples
    --------
    >>> import xarray as xr
    >>> z = xr.DataArray([[2.0, 2.0], [1.5, 2.5], [0.5, 2.5]], dims=("frame", "particle"))
    >>> ds = xr.Dataset({"x": z * 0, "y": z * 0, "z": z, "mass": z * 0 + 2.0},
    ...                 coords={"time": ("frame", [0.0, 0.1, 0.2])})
    >>> discharge_rate(([0, 0, 1.0], (0, 0, -1)))(ds)  # one grain of 2 kg down in 0.2 s
    10.0
    """
    if quantity not in ("mass", "number"):
        raise ValueError(f"quantity must be 'mass' or 'number', got {quantity!r}")

    def rate(ds: xr.Dataset) -> float:
        flow = ds.isel(frame=slice(start, None)).gran.flow_rate(plane, density=density)
        clock = flow["time"] if "time" in flow.coords else flow["timestep"].astype(float)
        elapsed = float(clock[-1] - clock[0])
        if not elapsed > 0:
            raise ValueError("discharge_rate needs at least two frames after start, "
                             f"got {flow.sizes['frame']}")  # fmt: skip
        return float(flow[quantity].sum(skipna=True)) / elapsed

    return _Observable(f"discharge_rate({plane!r}, {quantity})", rate)


def mean_coordination(*, frame: int = -1, **kwargs: Any) -> Callable:
    """Mean coordination number (contacts per particle) in one frame.

    ``kwargs`` go to ``ds.gran.coordination`` (``cutoff``, ``skin``).

    Examples
    --------
    >>> from granxr.testing import cubic_lattice
    >>> mean_coordination(skin=1e-9)(cubic_lattice("sc", cells=3))  # periodic: 6 each
    6.0
    """
    return _Observable(f"mean_coordination({kwargs})",
                       lambda ds: _last(ds, frame).gran.coordination(**kwargs)
                       .mean("particle").values[-1])  # fmt: skip


def final_kinetic_energy(*, density: float | None = None, rotational: bool | None = None
                         ) -> Callable:  # fmt: skip
    """Total kinetic energy (J) in the last frame (how far the system is from rest).

    Examples
    --------
    >>> import numpy as np
    >>> from granxr.testing import make_trajectory
    >>> ds = make_trajectory(n_particles=4, n_frames=2, seed=0)
    >>> ke = final_kinetic_energy()(ds)
    >>> bool(np.isclose(ke, float(ds.gran.kinetic_energy().total[-1])))
    True
    """
    return _Observable("final_kinetic_energy",
                       lambda ds: _last(ds, -1).gran.kinetic_energy(
                           density=density, rotational=rotational).total.values[-1])  # fmt: skip


def analyzer(observables: Mapping[str, Callable]) -> Callable:
    """The sweep's ``analyze(result) -> {name: number}`` from ``{name: observable}``.

    The run's system is opened once (:meth:`RunResult.open`) and every observable is
    called on it.

    Examples
    --------
    >>> import tempfile
    >>> from granxr.simulation import sweep
    >>> from granxr.simulation.scene import example_scene
    >>> tree = sweep(example_scene(), {"seed": [1]}, root=tempfile.mkdtemp(), progress=False,
    ...              analyze=analyzer({"ke": final_kinetic_energy()}))
    >>> bool(tree["final"].ke.values[0] >= 0)
    True
    """
    if not isinstance(observables, Mapping) or not observables:
        raise TypeError("analyzer needs a non-empty mapping {name: observable}")
    for name, fn in observables.items():
        if not callable(fn):
            raise TypeError(f"observable {name!r} is not callable: {fn!r}")
    names: Sequence[str] = list(observables)

    def analyze(result: Any) -> dict[str, float]:
        system = result.open()
        return {name: float(observables[name](system)) for name in names}

    return analyze
