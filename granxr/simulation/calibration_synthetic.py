"""A cheap closed-form forward model for calibration: tests, benchmarks and notebooks.

:func:`repose_angle` and :func:`packing` are smooth stand-ins for what a heap or a poured
bed gives in LIGGGHTS (saturating in friction, as real heaps are); :func:`synthetic_sweep`
wraps them in a function with the signature and the result of
:func:`granxr.simulation.sweep`, with seeded noise per run, so that
:func:`granxr.simulation.calibrate` can be exercised and benchmarked in milliseconds
(``calibrate(..., run_sweep=synthetic_sweep())``). No LIGGGHTS, no files.

Examples
--------
>>> round(float(repose_angle(0.4)), 2)
30.33
>>> from granxr.simulation.scene import example_scene
>>> tree = synthetic_sweep()(example_scene(), {"species[0].material.friction": [0.2, 0.4],
...                                             "seed": [1, 1]}, mode="zip", root="unused")
>>> [str(s) for s in tree.ds.status.values], tree["final"].angle.shape
(['ok', 'ok'], (2,))
"""

from __future__ import annotations

import zlib
from collections.abc import Callable, Mapping, Sequence
from typing import Any

import numpy as np

__all__ = ["repose_angle", "packing", "synthetic_model", "synthetic_sweep", "example_calibration"]


def repose_angle(friction, rolling_friction=0.0, *, theta_max=38.0, mu0=0.25, roll=20.0):
    """Angle of repose (degrees): ``theta_max (1 - exp(-mu / mu0)) + roll * mu_r``.

    Examples
    --------
    >>> float(repose_angle(0.0))
    0.0
    >>> bool(repose_angle(0.8) > repose_angle(0.4))
    True
    """
    friction = np.asarray(friction, dtype=float)
    return theta_max * (1.0 - np.exp(-friction / mu0)) + roll * np.asarray(rolling_friction)


def packing(friction, rolling_friction=0.0):
    """Packing fraction of a poured bed: ``0.64 - 0.08 mu/(mu+0.3) - 0.05 mu_r/(mu_r+0.1)``.

    Examples
    --------
    >>> round(float(packing(0.0)), 2)
    0.64
    """
    mu = np.asarray(friction, dtype=float)
    mur = np.asarray(rolling_friction, dtype=float)
    return 0.64 - 0.08 * mu / (mu + 0.3) - 0.05 * mur / (mur + 0.1)


def _value_of(values: Mapping[str, Any], last: str, default: float) -> float:
    for path, value in values.items():
        if path.rsplit(".", 1)[-1] == last:
            return float(value)
    return default


def synthetic_model(angle_noise: float = 0.8, packing_noise: float = 0.004) -> Callable:
    """``model(values, seed) -> {"angle": ..., "packing": ...}``: the closed forms at the
    run's ``...friction`` and ``...rolling_friction`` values plus seeded Gaussian noise
    (the same run always gives the same numbers).

    Examples
    --------
    >>> model = synthetic_model()
    >>> a = model({"species[0].material.friction": 0.4}, 1)
    >>> a == model({"species[0].material.friction": 0.4}, 1), sorted(a)
    (True, ['angle', 'packing'])
    """

    def model(values: Mapping[str, Any], seed: Any) -> dict[str, float]:
        mu = _value_of(values, "friction", 0.5)
        mur = _value_of(values, "rolling_friction", 0.0)
        key = repr((sorted((k, float(v)) for k, v in values.items()), seed)).encode()
        rng = np.random.default_rng(zlib.crc32(key))
        return {
            "angle": float(repose_angle(mu, mur) + angle_noise * rng.standard_normal()),
            "packing": float(packing(mu, mur) + packing_noise * rng.standard_normal()),
        }

    return model


def synthetic_sweep(model: Callable | None = None, *, seed_path: str = "seed") -> Callable:
    """A stand-in for :func:`granxr.simulation.sweep` that evaluates ``model`` per run.

    ``model(values, seed) -> {name: number}`` gets the run's parameter values (by path)
    and its seed; an exception in it makes that run ``failed`` with the message in
    ``error``, as a LIGGGHTS failure would. The result has the sweep's shape: ``status``,
    ``name``, ``error``, ``workdir`` on ``run``, and the numbers in the ``final`` group.

    Examples
    --------
    >>> from granxr.simulation.scene import example_scene
    >>> def broken(values, seed):
    ...     raise RuntimeError("ERROR: Lost atoms")
    >>> tree = synthetic_sweep(broken)(example_scene(), {"dt": [1e-5]}, root="unused")
    >>> str(tree.ds.status.values[0]), str(tree.ds.error.values[0])
    ('failed', 'ERROR: Lost atoms')
    """
    model = model or synthetic_model()

    def run_sweep(scene, params: Mapping[str, Sequence[Any]], *, mode: str = "zip",
                  root: Any = "runs/", **_: Any):  # fmt: skip
        import xarray as xr

        from granxr.simulation.sweeps import expand_parameters, run_name

        combos = expand_parameters(scene, params, mode)
        status, error, rows = [], [], []
        for combo in combos:
            seed = combo.get(seed_path)
            values = {k: v for k, v in combo.items() if k != seed_path}
            try:
                rows.append(dict(model(values, seed)))
                status.append("ok")
                error.append("")
            except Exception as exc:  # the model's failure is the run's failure
                rows.append({})
                status.append("failed")
                error.append(str(exc))
        names = [run_name(c) for c in combos]
        ds = xr.Dataset(
            {"status": ("run", np.asarray(status)), "error": ("run", np.asarray(error)),
             "workdir": ("run", np.asarray([f"{root}/{n}" for n in names]))},
            coords={"name": ("run", np.asarray(names))},
        )  # fmt: skip
        tree = xr.DataTree(ds)
        keys = sorted({k for r in rows for k in r})
        if keys:
            final = {k: ("run", np.asarray([r.get(k, np.nan) for r in rows], dtype=float))
                     for k in keys}  # fmt: skip
            tree["final"] = xr.DataTree(xr.Dataset(final))
        return tree

    return run_sweep


def example_calibration(friction: float = 0.4, *, budget: int = 18, root: Any = None,
                        **kwargs: Any):  # fmt: skip
    """A calibration of friction on the synthetic model, in about a second: for examples.

    Calibrates ``species[0].material.friction`` of ``example_scene()`` from (0.05, 1.0) to
    the angle :func:`repose_angle` gives at ``friction`` (sigma 0.5 degree), 3 seeds, with
    :func:`synthetic_sweep`.

    Parameters
    ----------
    friction : float
        The friction the target angle is made with.
    budget : int
        Runs of the calibration.
    root : path, optional
        Where :func:`~granxr.simulation.calibrate` writes its result; by default a temporary
        directory, removed once the result is in memory.
    **kwargs
        More arguments of :func:`~granxr.simulation.calibrate` (``method``, ``batch``...).

    Returns
    -------
    xarray.Dataset
        The :func:`~granxr.simulation.calibrate` result.

    Examples
    --------
    >>> fit = example_calibration(0.3)
    >>> int(fit.runs[-1]), fit.attrs["status"]
    (18, 'budget')
    """
    import tempfile

    from granxr.simulation.calibration import calibrate
    from granxr.simulation.scene import example_scene

    kwargs.setdefault("progress", False)
    target = {"angle": (float(repose_angle(friction)), 0.5)}

    def fit(folder):
        return calibrate(example_scene(), {"species[0].material.friction": (0.05, 1.0)}, target,
                         None, budget=budget, root=folder, run_sweep=synthetic_sweep(),
                         **kwargs)  # fmt: skip

    if root is not None:
        return fit(root)
    with tempfile.TemporaryDirectory(prefix="granxr-calibration-") as folder:
        return fit(folder)
