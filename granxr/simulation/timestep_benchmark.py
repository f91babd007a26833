"""Work against precision of a whole scene: LIGGGHTS at several time steps, as one sweep.

:func:`work_precision` runs a scene in LIGGGHTS at each time step of ``dts`` (and each seed
of ``seeds``) through :func:`granxr.simulation.sweep`, measures observables of every run
(:mod:`granxr.simulation.observables`, or any function of the run's system), and returns
their values, their error against the run at the finest time step, an observed order of
convergence with a Richardson estimate of the finest run's own error where three or more
time steps allow it, and the CPU time LIGGGHTS spent on each run. :func:`plot_work_precision`
draws error against CPU time with the time step of
:func:`~granxr.simulation.timestep.recommend_timestep` and LIGGGHTS' Rayleigh-fraction rule
marked on each curve.

Every run covers the same simulated time: a stage of ``steps`` steps at the scene's time
step lasts ``steps * Scene.dt`` seconds, and at a time step ``dt`` it gets
``steps * Scene.dt / dt`` steps (likewise output intervals and ``insert_every``), which must
be whole numbers.

The module is not named ``work_precision`` so that the function
``granxr.simulation.work_precision`` is never shadowed by its own submodule.

Examples
--------
>>> from granxr.simulation.scene import example_scene
>>> runs = rescaled_parameters(example_scene(), [1e-5, 2e-5, 4e-5])  # 0.03 s at each dt
>>> runs["dt"], runs["stages[0].steps"]
([1e-05, 2e-05, 4e-05], [3000, 1500, 750])
"""

from __future__ import annotations

import json
import math
import os
import warnings
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from granxr.errors import SweepError
from granxr.simulation._work_precision_dts import (
    _ADVICE_ACCURACY,
    RAYLEIGH_FRACTION,
    _advice,
    _base_dt,
    _check_dts,
    rescaled_parameters,
)
from granxr.simulation._work_precision_order import _order_of, observed_order
from granxr.simulation._work_precision_plot import plot_work_precision
from granxr.simulation.scene import Scene

__all__ = ["work_precision", "plot_work_precision", "rescaled_parameters", "observed_order"]

_OK = ("ok", "cached")


def _builtin_observables() -> dict[str, Callable[[], Callable]]:
    from granxr.simulation import observables as obs

    return {
        "packing_fraction": obs.packing_fraction,
        "final_kinetic_energy": obs.final_kinetic_energy,
        "mean_coordination": obs.mean_coordination,
        "angle_of_repose": obs.angle_of_repose,
        "discharge_rate": obs.discharge_rate,
    }


def _observables(observables: Any) -> dict[str, Callable]:
    """``{name: f(system)}`` from names of built-in observables or a mapping."""
    builtin = _builtin_observables()
    if isinstance(observables, str) or callable(observables):
        observables = [observables]
    if isinstance(observables, Mapping):
        items = list(observables.items())
    elif isinstance(observables, Sequence):
        items = []
        for o in observables:
            if not isinstance(o, str):
                raise SweepError(f"observables: give a mapping {{name: observable}} for "
                                 f"callables, got {o!r} in a list")  # fmt: skip
            items.append((o, o))
    else:
        raise SweepError(f"observables must be names or a mapping {{name: observable}}, "
                         f"got {type(observables).__name__}")  # fmt: skip
    if not items:
        raise SweepError("work_precision needs at least one observable")
    out = {}
    for name, spec in items:
        if not isinstance(name, str) or not name.isidentifier():
            raise SweepError(f"observable name {name!r} must be a Python identifier "
                             "(it names the result's variables)")  # fmt: skip
        if isinstance(spec, str):
            if spec not in builtin:
                raise SweepError(f"unknown observable {spec!r}; the built-in ones are "
                                 f"{sorted(builtin)}, or give {{name: f(system)}}")  # fmt: skip
            if spec == "discharge_rate":
                raise SweepError(
                    "'discharge_rate' needs a plane: give "
                    "{'discharge_rate': granxr.simulation.observables.discharge_rate(plane)}"
                )
            spec = builtin[spec]()
        if not callable(spec):
            raise SweepError(f"observable {name!r} is not callable: {spec!r}")
        out[name] = spec
    return out


def _cpu_time(workdir: str, nprocs: int) -> float:
    """LIGGGHTS' ``Loop time`` summed over the run's ``run`` commands, times its processes."""
    from granxr.errors import LogFormatError
    from granxr.io.log import read_log
    from granxr.simulation.runner import LOG

    try:
        log = read_log(os.path.join(workdir, LOG))
    except (OSError, LogFormatError):
        return math.nan
    loop = log["loop_time"].values
    procs = np.where(log["nprocs"].values > 0, log["nprocs"].values, nprocs)
    if loop.size == 0 or not np.isfinite(loop).all():
        return math.nan
    return float(np.sum(loop * procs))


def work_precision(
    scene: Scene,
    dts: Sequence[float],
    observables: Any,
    *,
    seeds: Sequence[int] | None = None,
    seed_path: str = "seed",
    rayleigh_fraction: float = RAYLEIGH_FRACTION,
    root: str | os.PathLike = "work-precision/",
    workers: int = 2,
    nprocs_per_run: int = 1,
    client: Any = None,
    backend: str | None = None,
    timeout: float | None = None,
    resume: bool = True,
    progress: bool | None = None,
):
    """Run ``scene`` at several time steps and measure error against CPU time.

    The runs are one :func:`~granxr.simulation.sweep` (``mode="zip"``) under ``root``: one
    run per time step (and seed), each over the same simulated time (see
    :func:`rescaled_parameters`). Every observable is measured on every run; its error is
    the absolute difference from the run at the finest time step (of the same seed). A
    failed run (LIGGGHTS error, timeout, lost particles, short insertion, an observable that
    raised or is not finite) is recorded in ``status``/``message``, excluded and warned
    about: it never counts.

    Parameters
    ----------
    scene : Scene
        The scene; its stages, output and insertion intervals are counted in steps of
        ``Scene.dt`` (``"auto"``: the recommended step). A stage with its own ``dt`` or with
        ``extra_commands`` is refused.
    dts : sequence of float
        At least two distinct time steps [s]; the smallest is the reference.
    observables : str, sequence of str, or mapping
        Built-in observables by name (``"packing_fraction"``, ``"final_kinetic_energy"``,
        ``"mean_coordination"``, ``"angle_of_repose"``, with their defaults), or
        ``{name: f(system) -> float}`` (:mod:`granxr.simulation.observables`, e.g.
        ``{"rate": discharge_rate(plane)}``, or any function of the run's system).
    seeds : sequence of int, optional
        Run every time step once per seed (set at ``seed_path``): a ``seed`` dimension,
        the spread over seeds (DEM packings are chaotic), and a test of the differences
        between time steps against it. Default: the scene's seed only.
    seed_path : str
        The scene path of the seed.
    rayleigh_fraction : float
        LIGGGHTS' Rayleigh rule marked on the result: dt = ``rayleigh_fraction`` times the
        Rayleigh time (``check/timestep/gran``'s ``fraction_r``; 0.2 by default).
    root, workers, nprocs_per_run, client, backend, timeout, resume, progress
        As for :func:`granxr.simulation.sweep`.

    Returns
    -------
    xarray.Dataset
        Dims ``dt`` (ascending) and, with ``seeds``, ``seed``. Per observable ``name``:
        ``name`` (value), ``name_error`` (absolute error against the finest dt, NaN where
        excluded), with seeds ``name_mean`` and ``name_spread`` (standard deviation over
        the usable seeds, ``dt``); 0-d ``name_order`` (observed order from the three finest
        time steps, NaN when the differences do not shrink monotonically),
        ``name_finest_error`` (Richardson estimate of the finest run's own error) and
        ``name_extrapolated``, the last two NaN unless the order is established
        (``name_order.attrs["established"]``; ``attrs["note"]`` says why or why not).
        Per run: ``cpu_time`` (LIGGGHTS' ``Loop time`` summed over its ``run`` commands,
        times its processes: the solver's own time, start-up and output excluded),
        ``elapsed`` (wall time of the process), ``status``, ``message``, ``counted`` (1 if
        the run counts), ``run_name``, ``workdir``. Per time step: ``steps``,
        ``steps_per_contact`` (the scene's limiting contact time / dt) and
        ``fraction_rayleigh`` (dt / Rayleigh time). ``attrs``: ``recommend_timestep_dt``
        (the scene's ``dt="auto"``, an RMS restitution error of 1e-3),
        ``recommend_timestep_criterion``, ``rayleigh_time``, ``rayleigh_fraction``,
        ``rayleigh_dt``, ``reference_dt``, ``simulated_time``, ``failed_runs`` and
        ``failed`` (a line per excluded run).

    Raises
    ------
    SweepError
        Bad arguments (before any run): fewer than two or repeated time steps, one not
        finite and > 0, one that does not give whole numbers of steps, an unknown or
        uncallable observable, repeated seeds; or no usable run at the finest time step
        (the partial result is in the exception's ``result``).

    Warns
    -----
    RuntimeWarning
        Runs were excluded (which, and why).

    Examples
    --------
    >>> import tempfile, warnings
    >>> from granxr.simulation.scene import example_scene
    >>> with warnings.catch_warnings():
    ...     warnings.simplefilter("ignore")
    ...     wp = work_precision(example_scene(), [1e-5, 2e-5, 4e-5], ["final_kinetic_energy"],
    ...                         root=tempfile.mkdtemp(), progress=False)
    >>> wp.sizes["dt"], [str(s) for s in wp.status.values]
    (3, ['ok', 'ok', 'ok'])
    >>> bool((wp.final_kinetic_energy_error >= 0).all()), bool((wp.cpu_time > 0).all())
    (True, True)
    >>> round(wp.attrs["rayleigh_dt"] / wp.attrs["rayleigh_time"], 3)
    0.2
    """
    if not isinstance(scene, Scene):
        raise SweepError(f"work_precision needs a Scene, got {type(scene).__name__}")
    dts = _check_dts(dts)
    obs = _observables(observables)
    if not (isinstance(rayleigh_fraction, (int, float)) and 0 < rayleigh_fraction <= 1):
        raise SweepError(f"rayleigh_fraction must be in (0, 1], got {rayleigh_fraction!r}")
    seeds_given = seeds is not None
    seed_list = list(seeds) if seeds_given else [scene.get_path(seed_path)]
    if not seed_list or len(set(seed_list)) != len(seed_list):
        raise SweepError(f"seeds must be a non-empty list of distinct values, got {seeds!r}")
    params = rescaled_parameters(scene, dts)
    for s in seed_list:
        scene.replace_path(seed_path, s)  # a bad seed is refused before any run
    zipped: dict[str, list] = {k: [v for v in vals for _ in seed_list]
                               for k, vals in params.items()}  # fmt: skip
    if seeds_given:
        zipped[seed_path] = seed_list * len(dts)

    from granxr.simulation.observables import analyzer
    from granxr.simulation.sweeps import sweep

    with warnings.catch_warnings():
        # the coarse time steps are unsafe by design: measured here, not warned per deck
        warnings.filterwarnings("ignore", message=r"dt=.* is unsafe", category=UserWarning)
        tree = sweep(scene, zipped, mode="zip", workers=workers, nprocs_per_run=nprocs_per_run,
                     client=client, backend=backend, resume=resume, root=root, timeout=timeout,
                     errors="report", analyze=analyzer(obs), progress=progress)  # fmt: skip
    result = _result(scene, tree, dts, seed_list, seeds_given, obs, params, nprocs_per_run,
                     rayleigh_fraction, root)  # fmt: skip
    if result.attrs["failed_runs"]:
        warnings.warn(f"work_precision: {result.attrs['failed_runs']} of {tree.ds.sizes['run']} "
                      f"runs excluded:\n{result.attrs['failed']}", RuntimeWarning,
                      stacklevel=2)  # fmt: skip
    if not int(result.counted.isel(dt=0).sum()):
        exc = SweepError(f"work_precision: no usable run at the finest time step "
                         f"dt={dts[0]:g} s, so no error can be measured:\n"
                         f"{result.attrs['failed']}")  # fmt: skip
        exc.result = result
        raise exc
    return result


def _result(scene, tree, dts, seeds, seeds_given, obs, params, nprocs, fraction, root):
    import xarray as xr

    ds = tree.ds
    final = tree["final"].to_dataset() if "final" in tree.children else xr.Dataset()
    shape = (len(dts), len(seeds))

    def grid(values, dtype=None):
        return np.asarray(values, dtype=dtype).reshape(shape)

    status = grid([str(s) for s in ds.status.values])
    analysis = (grid([str(a) for a in ds.analysis_error.values]) if "analysis_error" in ds
                else np.full(shape, ""))  # fmt: skip
    message = grid([str(e) for e in ds.error.values]).astype(object)
    workdir = grid([str(w) for w in ds.workdir.values])
    ran_ok = np.isin(status, _OK) & (analysis == "")
    values, counted = {}, ran_ok.copy()
    for name in obs:
        v = grid(final[name].values, float) if name in final else np.full(shape, np.nan)
        v = np.where(ran_ok, v, np.nan)
        bad = ran_ok & ~np.isfinite(v)
        for i, j in zip(*np.nonzero(bad), strict=True):
            message[i, j] = (message[i, j] + "; " if message[i, j] else "") + (
                f"observable {name} is not a finite number")  # fmt: skip
        counted &= ~bad
        values[name] = v
    for i, j in zip(*np.nonzero(analysis != ""), strict=True):
        message[i, j] = f"analyze: {analysis[i, j]}"
    cpu = np.vectorize(lambda w: _cpu_time(w, nprocs), otypes=[float])(workdir)
    advice = _advice(scene, fraction)
    dims = ("dt", "seed")
    data = {
        "cpu_time": (dims, cpu, {"units": "s", "long_name": "LIGGGHTS loop time x processes"}),
        "elapsed": (
            dims,
            grid(ds.elapsed.values, float),
            {"units": "s", "long_name": "wall time of the run"},
        ),
        "status": (dims, status),
        "message": (dims, message.astype(str)),
        "counted": (dims, counted.astype(np.int8), {"long_name": "1 if the run counts"}),
        "run_name": (dims, grid([str(n) for n in ds.name.values])),
        "workdir": (dims, workdir),
        "steps": (
            "dt",
            np.asarray(
                [
                    sum(params[f"stages[{i}].steps"][k] for i in range(len(scene.stages)))
                    for k in range(len(dts))
                ],
                dtype=np.int64,
            ),
        ),  # fmt: skip
        "steps_per_contact": (
            "dt",
            advice["contact_time"] / np.asarray(dts),
            {"long_name": "limiting contact time / dt"},
        ),  # fmt: skip
        "fraction_rayleigh": (
            "dt",
            np.asarray(dts) / advice["rayleigh_time"],
            {"long_name": "dt / Rayleigh time"},
        ),  # fmt: skip
    }
    for name, v in values.items():
        v = np.where(counted, v, np.nan)
        err = np.abs(v - v[0][None, :])
        data[name] = (dims, v, {"long_name": f"observable {name}"})
        data[f"{name}_error"] = (dims, err, {"long_name": f"|{name} - {name} at dt={dts[0]:g}|"})
        if seeds_given:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", RuntimeWarning)  # all-NaN or one seed
                data[f"{name}_mean"] = ("dt", np.nanmean(v, axis=1))
                n = np.isfinite(v).sum(axis=1)
                spread = np.where(n >= 2, np.nanstd(v, axis=1, ddof=1), np.nan)
            data[f"{name}_spread"] = ("dt", spread, {"long_name": "standard deviation over seeds"})
        order = _order_of(dts, v, seeds_given)
        data[f"{name}_order"] = ((), order["order"], {"established": order["established"],
                                                      "note": order["note"]})  # fmt: skip
        data[f"{name}_finest_error"] = (
            (),
            order["finest_error"],
            {"long_name": f"Richardson estimate of |{name}(dt={dts[0]:g}) - its dt->0 limit|"},
        )
        data[f"{name}_extrapolated"] = ((), order["extrapolated"])
    who = "seed " if seeds_given else "the scene's seed "
    failed = [
        f"dt={dts[i]:g} s, {who}{seeds[j]}: {status[i, j]}: {message[i, j] or 'no usable value'}"
        for i, j in zip(*np.nonzero(~counted), strict=True)
    ]
    base = _base_dt(scene)
    attrs = {
        **advice,
        "recommend_timestep_accuracy": _ADVICE_ACCURACY,
        "rayleigh_fraction": float(fraction),
        "reference_dt": dts[0],
        "scene_dt": base,
        "simulated_time": float(scene.total_steps * base),
        "observables": json.dumps(list(obs)),
        "failed_runs": len(failed),
        "failed": "\n".join(failed),
        "root": str(Path(root).absolute()),
    }
    out = xr.Dataset(data, coords={"dt": ("dt", np.asarray(dts), {"units": "s"}),
                                   "seed": ("seed", np.asarray(seeds))}, attrs=attrs)  # fmt: skip
    if not seeds_given:
        out = out.squeeze("seed", drop=True)
    return out
