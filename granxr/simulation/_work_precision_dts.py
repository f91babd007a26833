"""The time steps of :func:`~granxr.simulation.work_precision`: their checks, the scene's
step counts rescaled to each (:func:`rescaled_parameters`: the same simulated time), and the
time-step rules it marks (``recommend_timestep``'s advice, LIGGGHTS' Rayleigh fraction).

Re-exported by :mod:`granxr.simulation.timestep_benchmark`, its public home.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Sequence
from typing import Any

import numpy as np

from granxr.errors import DeckValueError, SweepError
from granxr.simulation.scene import Scene

#: LIGGGHTS' ``check/timestep/gran`` warns above ``fraction_r * T_Rayleigh``; common practice
#: is 0.1-0.3 (EDEM: 20-40 %), see docs/contact-models.md
RAYLEIGH_FRACTION = 0.2
_ADVICE_ACCURACY = 1e-3  # what dt="auto" (recommend_timestep's default) aims at
_WHOLE = 1e-6  # relative tolerance of "a whole number of steps"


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
