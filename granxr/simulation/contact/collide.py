"""One collision, or a batch of them broadcast over xarray dims, integrated step by step."""

from __future__ import annotations

import dataclasses
import warnings
from typing import Any

import numpy as np
import xarray as xr

from granxr.errors import ContactModelError
from granxr.simulation.contact import integrators as integ
from granxr.simulation.contact.collide_steps import _adaptive, _run
from granxr.simulation.contact.models import ContactModel, MaterialValues

__all__ = ["collide"]

_RECORD_LIMIT = 64  # record time series by default for batches up to this size


def collide(
    model: ContactModel,
    v0: Any,
    *,
    dt: Any = None,
    steps_per_contact: Any = None,
    integrator: str = "liggghts",
    phase: Any = 0.0,
    wall: bool = False,
    angle: Any = 0.0,
    spin: Any = 0.0,
    gap: Any = None,
    max_contact_times: float = 30.0,
    record: bool | None = None,
    progress: bool | None = None,
    backend: str = "numpy",
) -> xr.Dataset:
    """Integrate a two-body collision and return its time series and outcomes.

    Particle i approaches particle j (or a wall) with relative speed ``v0`` at ``angle`` to
    the contact normal, spinning at ``spin`` about the axis normal to the impact plane. Any
    argument, and any number in the model (``Hertz(restitution=xr.DataArray(...))``), may be
    an :class:`xarray.DataArray`: all are broadcast and the whole batch runs in one vectorised
    integration, with outcomes on the broadcast dims.

    Parameters
    ----------
    model : ContactModel
        :class:`Hooke`, :class:`Hertz`, :class:`ThorntonNing` or :class:`JKR`.
    v0 : float or DataArray
        Relative approach speed [m/s].
    dt : float or DataArray, optional
        Time step [s]. Give either ``dt`` or ``steps_per_contact`` (default 50 steps).
    steps_per_contact : float or DataArray, optional
        N = t_c / dt, with t_c the model's reference contact time at the normal speed.
    integrator : {"liggghts", "predicted", "euler", "rk4", "adaptive"}
        ``"adaptive"`` is the event-located reference (head-on collisions, no time series).
    phase : float or DataArray, default 0
        Contact-onset phase in [0, 1): the first overlap is (1 - phase) v_n dt.
    wall : bool, default False
        Particle-wall instead of particle-particle.
    angle : float or DataArray, default 0
        Impact angle from the normal [rad].
    spin : float or DataArray, default 0
        Initial angular velocity of particle i [rad/s].
    gap : float or DataArray, optional
        Initial surface gap [m]; overrides ``phase`` (used to replay LIGGGHTS decks).
    max_contact_times : float, default 30
        Give up (and flag ``stuck``) after this many reference contact times. A batch that
        would need more than 10 million steps for that is refused (``ContactModelError``).
    record : bool, optional
        Keep per-step time series (default: for batches of at most 64 collisions).
    progress : bool, optional
        Progress bar over the time steps of large batches.
    backend : {"numpy", "numba"}, default "numpy"
        "numba" evaluates Hooke/Hertz + limitForce + tangential history contacts with one
        fused compiled loop (other combinations, and head-on batches, use numpy).

    Returns
    -------
    xarray.Dataset
        Outcomes on the broadcast dims: ``restitution`` (normal; 0 when ``stuck``, NaN on
        ``pass_through``), ``restitution_exact`` (the force law's dt -> 0 value for Hooke and
        Hertz without cohesion, NaN otherwise), ``tangential_restitution`` (contact-point
        slip ratio, NaN without initial slip), ``contact_time`` [s] (overlap duration: exact
        onset, interpolated end), ``force_time`` [s] (non-zero force; shorter with
        limitForce), ``contact_steps``, ``max_overlap`` [m], ``max_force`` [N],
        ``energy_ratio`` (kinetic energy after/before), ``dt`` [s], ``steps_per_contact``,
        ``force_evaluations`` (per contact), and the flags ``energy_gain`` (e > 1),
        ``stuck`` (no separation), ``large_overlap`` (delta/R > 0.1), ``pass_through``
        (centres crossed: ``restitution``, ``tangential_restitution``, ``energy_ratio`` and
        ``contact_time`` are NaN), ``few_steps`` (fewer than 5 steps per contact, dt > t_c/5:
        the restitution then scatters by tens of percent over the onset phase) and
        ``undershoot`` (restitution below 0.9 of ``restitution_exact``). With
        ``record``: per-step ``time``, ``overlap``, ``normal_force``, ``tangential_force``,
        ``position`` (x_i - x_j), ``v_i``, ``v_j`` (centre-of-mass frame, on dim
        ``spatial``), ``omega_i``, ``omega_j`` and ``kinetic_energy`` on dim ``step``.

    Warns
    -----
    UserWarning
        When any collision is flagged (the warning counts each flag).

    Raises
    ------
    ContactModelError
        For NaN, infinite, zero or negative numbers (E, R, density, dt, steps per contact,
        v0) and out-of-range ones (phase outside [0, 1), a negative gap, an angle of pi/2 or
        more, Poisson's ratio outside [0, 0.5] and restitution outside (0.05, 1], LIGGGHTS'
        own limits), naming the parameter; and when the step bound exceeds the cap.

    Examples
    --------
    >>> import xarray as xr
    >>> from granxr.simulation.contact import Hertz
    >>> m = Hertz(radius=1e-3, youngs_modulus=1e8, restitution=0.5, tangential=None)
    >>> out = collide(m, 1.0, steps_per_contact=xr.DataArray([20, 2000], dims="N"))
    >>> out.restitution.round(3).values.tolist()
    [0.505, 0.5]
    """
    if integrator not in integ.INTEGRATORS:
        raise ContactModelError(
            f"unknown integrator {integrator!r}; valid: {list(integ.INTEGRATORS)}"
        )
    if dt is not None and steps_per_contact is not None:
        raise ContactModelError("give dt or steps_per_contact, not both")
    if not (np.isfinite(max_contact_times) and max_contact_times > 0):  # bounds the step loop
        raise ContactModelError(
            f"max_contact_times must be a finite number > 0, got {max_contact_times!r}"
        )
    if dt is None and steps_per_contact is None:
        steps_per_contact = 50.0
    args = {
        "v0": v0,
        "dt": dt,
        "steps_per_contact": steps_per_contact,
        "phase": phase,
        "angle": angle,
        "spin": spin,
        "gap": gap,
    }
    flat, model, template = _broadcast(model, args)
    batch = 1 if template is None else int(np.prod(template.shape))
    if integrator == "adaptive":
        out = _adaptive(model, flat, wall, batch)
        features = model.replace(tangential=None, rolling=None).kernel(wall=wall).features
        return _to_dataset(out, None, template, model, integrator, wall, features)
    record = batch <= _RECORD_LIMIT if record is None else bool(record)
    out, series, features = _run(
        model, flat, wall, integrator, batch, max_contact_times, record, progress, backend
    )
    _warn_flags(out)
    return _to_dataset(out, series, template, model, integrator, wall, features)


# ---------------------------------------------------------------------------- inputs
def _broadcast(model: ContactModel, args: dict[str, Any]):
    """Broadcast every DataArray among the arguments and the model's numbers; flatten."""
    slots: dict[tuple, Any] = {}
    for key, value in args.items():
        slots[("arg", key)] = value
    for which in ("material", "other"):
        mat = getattr(model, which)
        for f in dataclasses.fields(MaterialValues):
            slots[(which, f.name)] = getattr(mat, f.name)
    slots[("model", "radius")] = model.radius
    slots[("model", "other_radius")] = model.other_radius
    for key, value in model.extra.items():
        slots[("extra", key)] = value
    arrays = {k: v for k, v in slots.items() if isinstance(v, xr.DataArray)}
    template = None
    if arrays:
        names = list(arrays)
        bcast = xr.broadcast(*arrays.values())
        template = xr.zeros_like(bcast[0], dtype=float)
        for name, b in zip(names, bcast, strict=True):
            slots[name] = np.asarray(b.values, dtype=float).ravel()
    flat = {key: slots[("arg", key)] for key in args}
    same = model.other is model.material
    mat = {f.name: slots[("material", f.name)] for f in dataclasses.fields(MaterialValues)}
    oth = {f.name: slots[("other", f.name)] for f in dataclasses.fields(MaterialValues)}
    new = model.replace(
        radius=slots[("model", "radius")],
        other_radius=slots[("model", "other_radius")],
        **{k: slots[("extra", k)] for k in model.extra},
    )
    new.material = MaterialValues(**mat)
    new.other = new.material if same else MaterialValues(**oth)
    return flat, new, template


# ---------------------------------------------------------------------------- output
_ATTRS = {
    "restitution": ("normal coefficient of restitution", "1"),
    "tangential_restitution": ("tangential coefficient of restitution (contact-point slip)", "1"),
    "contact_time": ("contact duration", "s"),
    "force_time": ("duration of a non-zero normal force", "s"),
    "contact_steps": ("time steps in contact", "1"),
    "max_overlap": ("maximum overlap", "m"),
    "max_force": ("maximum normal force", "N"),
    "energy_ratio": ("kinetic energy after / before", "1"),
    "dt": ("time step", "s"),
    "steps_per_contact": ("reference contact time / dt", "1"),
    "force_evaluations": ("force evaluations during the contact", "1"),
    "energy_gain": ("flag: restitution > 1", "1"),
    "stuck": ("flag: no separation within max_contact_times", "1"),
    "large_overlap": ("flag: max overlap > 0.1 radius", "1"),
    "pass_through": ("flag: the centres crossed (outcomes NaN)", "1"),
    "few_steps": ("flag: fewer than 5 steps per contact (dt > t_c / 5)", "1"),
    "undershoot": ("flag: restitution below 0.9 of the force law's exact value", "1"),
    "restitution_exact": ("exact restitution of the force law (dt -> 0; NaN if unknown)", "1"),
    "time": ("time", "s"),
    "overlap": ("overlap", "m"),
    "normal_force": ("normal force", "N"),
    "tangential_force": ("tangential force on i along the impact plane", "N"),
    "v_i": ("velocity of body i (centre-of-mass frame)", "m s-1"),
    "v_j": ("velocity of body j (centre-of-mass frame)", "m s-1"),
    "position": ("position of body i relative to body j (or to the wall)", "m"),
    "omega_i": ("angular velocity of body i about z", "rad s-1"),
    "omega_j": ("angular velocity of body j about z", "rad s-1"),
    "kinetic_energy": ("kinetic energy of the relative motion and spins", "J"),
}


def _to_dataset(out, series, template, model, integrator, wall, features):
    dims = () if template is None else template.dims
    shape = () if template is None else template.shape
    data = {}
    for key, value in out.items():  # (dims, values) tuples: no alignment of 17 DataArrays
        data[key] = (dims, np.asarray(value).reshape(shape))
    if series:
        n_steps = len(series)
        for key in series[0]:
            stacked = np.stack([np.broadcast_to(s[key], series[0][key].shape) for s in series])
            if stacked.ndim == 3:  # (step, batch, spatial)
                arr = stacked.reshape((n_steps, *shape, 3))
                data[key] = (("step", *dims, "spatial"), arr)
            else:
                data[key] = (("step", *dims), stacked.reshape((n_steps, *shape)))
    ds = xr.Dataset(data, coords=None if template is None else template.coords)
    if series:
        ds = ds.assign_coords(step=np.arange(len(series)), spatial=["x", "y", "z"])
        ds = ds.set_coords("time")  # so that series plot against time: .plot(x="time")
    for key, (long_name, units) in _ATTRS.items():
        if key in ds:
            ds[key].attrs.update(long_name=long_name, units=units)
    ds.attrs.update(
        model=repr(model),
        integrator=integrator,
        wall=int(wall),
        features="+".join(features),
    )
    return ds


def _warn_flags(out):
    msgs = []
    for key, text in (
        ("energy_gain", "gained energy (e > 1)"),
        ("stuck", "did not separate (sticking)"),
        ("large_overlap", "overlapped by more than 10% of the radius"),
        ("pass_through", "passed through (centres crossed; outcomes NaN)"),
        ("few_steps", "had fewer than 5 steps per contact (dt > t_c / 5)"),
        ("undershoot", "rebounded below 0.9 of the exact restitution"),
    ):
        n = int(np.count_nonzero(out[key]))
        if n:
            msgs.append(f"{n} {text}")
    if msgs:
        total = np.size(out["restitution"])
        warnings.warn(
            f"collide: of {total} collisions, " + "; ".join(msgs) + " - use more steps per contact",
            UserWarning,
            stacklevel=3,
        )
