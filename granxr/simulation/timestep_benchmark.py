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

from granxr.errors import DeckValueError, SweepError
from granxr.simulation.scene import Scene

__all__ = ["work_precision", "plot_work_precision", "rescaled_parameters", "observed_order"]

#: LIGGGHTS' ``check/timestep/gran`` warns above ``fraction_r * T_Rayleigh``; common practice
#: is 0.1-0.3 (EDEM: 20-40 %), see docs/contact-models.md
RAYLEIGH_FRACTION = 0.2
_ADVICE_ACCURACY = 1e-3  # what dt="auto" (recommend_timestep's default) aims at
_WHOLE = 1e-6  # relative tolerance of "a whole number of steps"
_ORDER_RANGE = (0.25, 8.0)  # an observed order outside this is not taken as established
_ORDER_AGREEMENT = 1.5  # orders from two triples of time steps agree within this factor
_NOISE = 2.0  # differences must exceed this many standard errors of the seed mean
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


def _check_dts(dts: Any) -> list[float]:
    if isinstance(dts, (str, bytes)) or not isinstance(dts, (Sequence, np.ndarray)):
        raise SweepError(f"dts must be a list of time steps (s), got {dts!r}")
    values = []
    for dt in list(np.asarray(dts, dtype=object).ravel()):
        if isinstance(dt, bool) or not isinstance(dt, (int, float, np.integer, np.floating)):
            raise SweepError(f"dts must be positive numbers (s), got {dt!r}")
        if not (math.isfinite(float(dt)) and float(dt) > 0):
            raise SweepError(f"every time step must be finite and > 0, got {float(dt)!r}")
        values.append(float(dt))
    if len(values) < 2:
        raise SweepError(f"work_precision needs at least two time steps, got {values}")
    if len(set(values)) != len(values):
        raise SweepError(f"dts repeat a value: {values}")
    return sorted(values)


def _base_dt(scene: Scene) -> float:
    if scene.dt != "auto":
        return float(scene.dt)
    from granxr.simulation.deck import resolve_timestep

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return float(resolve_timestep(scene)[0])


def _step_fields(scene: Scene, base_dt: float) -> list[tuple[str, int, bool]]:
    """``(path, steps at the scene's dt, physics)`` of every field counted in steps; a field
    without ``physics`` (thermo, restart intervals) may be rounded."""
    fields: list[tuple[str, int, bool]] = [("thermo_every", scene.thermo_every, False)]
    if scene.restart_every is not None:
        fields.append(("restart_every", scene.restart_every, False))

    def insertion(prefix: str, ins) -> None:
        if ins.insert_every is not None:
            fields.append((f"{prefix}.insert_every", ins.insert_every, True))
        elif ins.kind == "rate":  # the deck's default: one batch per 5 ms of simulated time
            fields.append((f"{prefix}.insert_every", max(1, round(0.005 / base_dt)), True))

    insertion("insertion", scene.insertion)
    for i, stage in enumerate(scene.stages):
        label = stage.name or f"stage{i}"
        if stage.dt is not None:
            raise SweepError(
                f"stage {label!r} sets its own dt ({stage.dt:g} s): work_precision varies "
                "Scene.dt, so it cannot honour a stage dt; remove it"
            )
        if stage.extra_commands:
            raise SweepError(
                f"stage {label!r} has extra_commands, whose step counts work_precision "
                "cannot rescale with the time step; remove them"
            )
        fields.append((f"stages[{i}].steps", stage.steps, True))
        for j, out in enumerate(stage.outputs):
            fields.append((f"stages[{i}].outputs[{j}].every", out.every, True))
        if stage.insertion is not None:
            insertion(f"stages[{i}].insertion", stage.insertion)
    return fields


def rescaled_parameters(scene: Scene, dts: Sequence[float]) -> dict[str, list]:
    """Sweep parameters running ``scene`` at each of ``dts`` for the same simulated time.

    Every field counted in steps (stage steps, output intervals, ``insert_every``, thermo
    and restart intervals) is multiplied by ``Scene.dt / dt``. Stage lengths, output and
    insertion intervals must come out whole; thermo and restart intervals are rounded
    (they do not change the physics).

    Raises
    ------
    SweepError
        A time step for which a stage, an output or an insertion interval is not a whole
        number of steps; a stage with its own ``dt`` or with ``extra_commands``.

    Examples
    --------
    >>> from granxr.simulation.scene import example_scene
    >>> p = rescaled_parameters(example_scene(), [1e-5, 5e-6])
    >>> p["dt"], p["stages[0].steps"], p["stages[0].outputs[0].every"], p["thermo_every"]
    ([1e-05, 5e-06], [3000, 6000], [500, 1000], [100, 200])
    >>> rescaled_parameters(example_scene(), [3e-5])
    Traceback (most recent call last):
    ...
    granxr.errors.SweepError: dt=3e-05 s: stages[0].steps = 3000 steps of 1e-05 s (0.03 s) \
is 1000 steps of 3e-05 s, but stages[0].outputs[0].every = 500 steps is 166.667: not a whole \
number; choose time steps for which every stage and interval is a whole number of steps
    """
    base = _base_dt(scene)
    fields = _step_fields(scene, base)
    params: dict[str, list] = {"dt": [float(dt) for dt in dts]}
    for path, steps, physics in fields:
        params[path] = []
        for dt in dts:
            exact = steps * base / dt
            whole = round(exact)
            if physics and (whole < 1 or abs(exact - whole) > _WHOLE * max(1.0, exact)):
                first = fields[[f[0] for f in fields].index("stages[0].steps")]
                raise SweepError(
                    f"dt={dt:g} s: stages[0].steps = {first[1]} steps of {base:g} s "
                    f"({first[1] * base:g} s) is {first[1] * base / dt:.6g} steps of {dt:g} s, "
                    f"but {path} = {steps} steps is {exact:.6g}: not a whole number; choose "
                    "time steps for which every stage and interval is a whole number of steps"
                )
            params[path].append(max(1, int(whole)))
    return params


def _advice(scene: Scene, rayleigh_fraction: float) -> dict[str, Any]:
    """The scene's ``recommend_timestep`` advice and LIGGGHTS' Rayleigh-fraction rule."""
    from granxr.simulation.deck import resolve_timestep

    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            dt_auto, info = resolve_timestep(scene.replace(dt="auto"))
    except DeckValueError as exc:  # stiffness-given models: no contact-time rule
        return {"recommend_timestep_dt": math.nan, "recommend_timestep_criterion": str(exc),
                "rayleigh_time": math.nan, "rayleigh_dt": math.nan,
                "contact_time": math.nan}  # fmt: skip
    return {
        "recommend_timestep_dt": float(dt_auto),
        "recommend_timestep_accuracy": _ADVICE_ACCURACY,
        "recommend_timestep_criterion": str(info["criterion"]),
        "recommend_timestep_limit": str(info["limit"]),
        "contact_time": float(info["contact_time"]),
        "rayleigh_time": float(info["rayleigh_time"]),
        "rayleigh_dt": float(rayleigh_fraction * info["rayleigh_time"]),
    }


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


def observed_order(h: Sequence[float], f: Sequence[float]) -> float:
    """The order p of ``f(h) = f0 + C h**p`` through three points ``h[0] < h[1] < h[2]``.

    NaN when the differences change sign or vanish, or no p in [1e-3, 30] fits.

    Examples
    --------
    >>> round(observed_order([1.0, 2.0, 4.0], [1 + 1.0, 1 + 4.0, 1 + 16.0]), 6)
    2.0
    >>> round(observed_order([1.0, 2.0, 3.0], [5 + 0.5, 5 + 1.0, 5 + 1.5]), 6)
    1.0
    >>> observed_order([1.0, 2.0, 4.0], [1.0, 2.0, 1.5])
    nan
    """
    h1, h2, h3 = (float(x) for x in h)
    d1, d2 = float(f[1]) - float(f[0]), float(f[2]) - float(f[1])
    if not (h1 < h2 < h3) or not (d1 * d2 > 0) or not math.isfinite(d2 / d1):
        return math.nan
    target = math.log(d2 / d1)

    def g(p: float) -> float:
        return math.log((h3**p - h2**p) / (h2**p - h1**p)) - target

    lo, hi = 1e-3, 30.0
    if g(lo) > 0 or g(hi) < 0:
        return math.nan
    for _ in range(200):  # bisection: the bracket halves every pass
        mid = 0.5 * (lo + hi)
        if g(mid) > 0:
            hi = mid
        else:
            lo = mid
        if hi - lo < 1e-12:
            break
    return 0.5 * (lo + hi)


def _order_of(dts, values, seeds_given) -> dict[str, Any]:
    """Observed order, Richardson estimate of the finest run's error, and why (not)."""
    n_dt = values.shape[0]
    usable = [i for i in range(n_dt) if np.isfinite(values[i]).any()]
    out = {"order": math.nan, "finest_error": math.nan, "extrapolated": math.nan,
           "established": 0, "note": ""}  # fmt: skip
    if len(usable) < 3 or usable[0] != 0:
        out["note"] = (f"order not established: {len(usable)} time steps with usable runs "
                       "(three are needed, the finest among them)")  # fmt: skip
        return out
    triple = usable[:3]
    common = np.isfinite(values[triple]).all(axis=0)
    if not common.any():
        out["note"] = "order not established: no seed has usable runs at the three finest dts"
        return out
    sub = values[:, common]
    h = [dts[i] for i in triple]
    mean = sub[triple].mean(axis=1)
    n = int(common.sum())
    if mean[1] == mean[0] and mean[2] == mean[1]:
        out["note"] = (
            "order not established: the observable is the same at the three finest time "
            "steps (it does not depend on dt at its precision)"
        )
        return out
    p = observed_order(h, mean)
    out["order"] = p
    if not math.isfinite(p):
        out["note"] = (
            "order not established: the differences between the three finest time steps "
            "do not shrink monotonically (noisy or chaotic observable)"
        )
        return out
    reasons = []
    if not _ORDER_RANGE[0] <= p <= _ORDER_RANGE[1]:
        reasons.append(f"the observed order {p:.3g} is outside {_ORDER_RANGE}")
    if n >= 2:
        se = sub[triple].std(axis=1, ddof=1) / math.sqrt(n)
        for a, b in ((0, 1), (1, 2)):
            noise = _NOISE * math.hypot(se[a], se[b])
            if abs(mean[b] - mean[a]) <= noise:
                reasons.append(f"the change from dt={h[a]:g} to {h[b]:g} s "
                               f"({abs(mean[b] - mean[a]):.3g}) is within {_NOISE:g} standard "
                               f"errors of the seed mean ({noise:.3g})")  # fmt: skip
    if len(usable) >= 4:
        nxt = usable[1:4]
        both = np.isfinite(values[nxt]).all(axis=0) & common
        if both.any():
            p2 = observed_order([dts[i] for i in nxt], values[nxt][:, both].mean(axis=1))
            if not (math.isfinite(p2) and 1 / _ORDER_AGREEMENT <= p2 / p <= _ORDER_AGREEMENT):
                reasons.append(f"the next three time steps give order {p2:.3g}, not {p:.3g}")
    if reasons:
        out["note"] = "order not established: " + "; ".join(reasons)
        return out
    ratio = (h[1] / h[0]) ** p
    finest = (mean[1] - mean[0]) / (ratio - 1.0)  # f(h1) - f0
    out.update(established=1, finest_error=abs(finest), extrapolated=float(mean[0] - finest))
    out["note"] = f"observed order {p:.3g} from dt = {h[0]:g}, {h[1]:g}, {h[2]:g} s" + (
        f" ({n} seeds)" if seeds_given else
        " (one seed: the scatter between seeds, DEM being chaotic, is not measured)"
    )  # fmt: skip
    return out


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


def _marks(ds):
    """(label, dt) of the advice and the Rayleigh rule."""
    return [
        ("recommend_timestep", ds.attrs.get("recommend_timestep_dt", math.nan)),
        (f"{ds.attrs.get('rayleigh_fraction', RAYLEIGH_FRACTION):g} T_Rayleigh",
         ds.attrs.get("rayleigh_dt", math.nan)),
    ]  # fmt: skip


def _on_curve(dt_mark, dts, x, y):
    """The point of the (log-log) curve x(dt), y(dt) at dt_mark; None outside it."""
    keep = np.isfinite(x) & np.isfinite(y) & (x > 0) & (y > 0)
    if keep.sum() < 2 or not math.isfinite(dt_mark):
        return None
    ld, lx, ly = np.log(dts[keep]), np.log(x[keep]), np.log(y[keep])
    t = math.log(dt_mark)
    if not ld.min() <= t <= ld.max():
        return None
    return float(np.exp(np.interp(t, ld, lx))), float(np.exp(np.interp(t, ld, ly)))


def plot_work_precision(ds, observables: Sequence[str] | None = None, *, axes: Any = None) -> list:
    """Error against CPU time, one panel per observable, with the time-step rules marked.

    Each run is a faint point; the line joins the medians over seeds (cpu time, error) in
    order of dt, each labelled with its dt. The finest run (error 0 by definition) is drawn
    at its Richardson error estimate when the order is established, and left out otherwise.
    The ``recommend_timestep`` advice and the Rayleigh-fraction rule are marked where they
    fall on the curve (interpolated in log dt), or named in the legend as outside the
    measured range. With seeds, a dotted line is the median spread over seeds: errors
    below it are within the scatter of a chaotic system.

    Parameters
    ----------
    ds : xarray.Dataset
        A :func:`work_precision` result.
    observables : sequence of str, optional
        Which (default: all).
    axes : sequence of matplotlib Axes, optional
        One per observable; new ones by default.

    Returns
    -------
    list of matplotlib Axes

    Examples
    --------
    >>> import tempfile, warnings, matplotlib
    >>> matplotlib.use("Agg")
    >>> from granxr.simulation.scene import example_scene
    >>> with warnings.catch_warnings():
    ...     warnings.simplefilter("ignore")
    ...     wp = work_precision(example_scene(), [1e-5, 2e-5, 4e-5], ["final_kinetic_energy"],
    ...                         root=tempfile.mkdtemp(), progress=False)
    >>> ax, = plot_work_precision(wp)
    >>> ax.get_xlabel(), ax.get_xscale(), ax.get_yscale()
    ('LIGGGHTS CPU time per run (s)', 'log', 'log')
    """
    import matplotlib.pyplot as plt
    from matplotlib.ticker import FuncFormatter, LogLocator

    names = list(observables) if observables is not None else json.loads(ds.attrs["observables"])
    for name in names:
        if f"{name}_error" not in ds:
            raise KeyError(f"{name!r} is not an observable of this result "
                           f"(it has {json.loads(ds.attrs['observables'])})")  # fmt: skip
    if axes is None:
        _, axes = plt.subplots(1, len(names), figsize=(4.6 * len(names), 5.4), squeeze=False,
                               layout="constrained")  # fmt: skip
        axes = axes[0]
    axes = list(np.atleast_1d(axes))
    if len(axes) != len(names):
        raise ValueError(f"need {len(names)} axes (one per observable), got {len(axes)}")
    dts = ds.dt.values
    for ax, name in zip(axes, names, strict=True):
        err, cpu = ds[f"{name}_error"], ds.cpu_time.where(ds.counted == 1)
        if "seed" in err.dims:
            ax.plot(cpu.values.ravel(), err.values.ravel(), ".", color="0.6", ms=4,
                    label="each run")  # fmt: skip
            err_m = err.median("seed", skipna=True).values
            cpu_m = cpu.median("seed", skipna=True).values
        else:
            err_m, cpu_m = err.values.astype(float), cpu.values.astype(float)
        y = err_m.copy()
        order = ds[f"{name}_order"]
        finest = float(ds[f"{name}_finest_error"])
        if order.attrs.get("established") and finest > 0:
            y[0] = finest
            ax.plot(cpu_m[:1], y[:1], "o", mfc="none", color="C0",
                    label="finest dt: Richardson estimate")  # fmt: skip
        else:
            y[0] = np.nan
        keep = np.isfinite(y) & np.isfinite(cpu_m) & (y > 0) & (cpu_m > 0)
        ax.plot(cpu_m[keep], y[keep], "o-", color="C0",
                label="median over seeds" if "seed" in err.dims else "error")  # fmt: skip
        for dt, xv, yv in zip(dts[keep], cpu_m[keep], y[keep], strict=True):
            ax.annotate(f"{dt:.2g}", (xv, yv), textcoords="offset points", xytext=(4, 4),
                        fontsize=7)  # fmt: skip
        if f"{name}_spread" in ds:
            spread = float(np.nanmedian(ds[f"{name}_spread"].values))
            if math.isfinite(spread) and spread > 0:
                ax.axhline(spread, color="0.4", ls=":", lw=1, label="spread over seeds")
        for (label, dt_mark), style in zip(_marks(ds), (("C3", "*"), ("C2", "D")),
                                           strict=True):  # fmt: skip
            point = _on_curve(dt_mark, dts, cpu_m, y)
            text = f"{label}: dt={dt_mark:.3g} s"
            if point is None:
                ax.plot([], [], style[1], color=style[0], label=f"{text} (outside the curve)")
            else:
                ax.plot(*point, style[1], color=style[0], ms=11, label=text)
        positive = keep.any() or ("seed" in err.dims and bool((err > 0).any()))
        if not positive:
            ax.text(0.5, 0.5, "no nonzero error to draw", transform=ax.transAxes, ha="center")
        ax.set(xscale="log", yscale="log" if positive else "linear", title=name,
               xlabel="LIGGGHTS CPU time per run (s)", ylabel=f"|error| of {name}")  # fmt: skip
        # minor ticks at 2 and 5 only, labelled plainly: no overlapping labels
        ax.xaxis.set_minor_locator(LogLocator(subs=(2.0, 5.0)))
        ax.xaxis.set_minor_formatter(FuncFormatter(lambda v, _: f"{v:g}"))
        # below the panel: the legend, titled with what the order test found
        legend = ax.legend(fontsize=7, loc="upper center", bbox_to_anchor=(0.5, -0.2),
                           title=_wrap(order.attrs.get("note", "")) or None,
                           title_fontsize=6.5, frameon=False)  # fmt: skip
        legend.get_title().set_color("0.3")
    return axes


def _wrap(text: str, width: int = 60) -> str:
    import textwrap

    return "\n".join(textwrap.wrap(text, width))
