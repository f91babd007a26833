"""Stepping collisions for :func:`~granxr.simulation.contact.collide.collide`: initial states,
the fixed-step loop (or the adaptive normal-only path), the exact restitution and the flags.

Examples
--------
>>> _as_batch(0.5, 3).tolist()
[0.5, 0.5, 0.5]
"""

from __future__ import annotations

import dataclasses

import numpy as np

from granxr.errors import ContactModelError
from granxr.options import progress_enabled
from granxr.simulation.contact import _physics as phys
from granxr.simulation.contact import integrators as integ
from granxr.simulation.contact.model_base import MaterialValues

_STEP_CAP = 10_000_000  # most steps one collision may need (refused above, never cut short)
_FEW_STEPS = 5.0  # flag collisions with fewer steps per contact (dt > t_c / 5)
_UNDERSHOOT = 0.9  # flag restitutions below this fraction of the force law's exact value


def _as_batch(value, batch):
    a = np.asarray(value, dtype=float)
    return np.broadcast_to(a, (batch,)).copy() if a.ndim == 0 else a


# ---------------------------------------------------------------------------- stepping
def _require(name, value, ok, what):
    """Raise ContactModelError naming the argument when any entry fails ``ok`` (NaN fails)."""
    bad = ~ok
    if np.any(bad):
        shown = np.asarray(value, dtype=float)
        shown = shown.tolist() if shown.ndim == 0 else shown[bad][:5].tolist()
        raise ContactModelError(f"{name} must be {what}, got {shown!r}")


def _initial(model, flat, wall, batch, backend="numpy"):
    v0 = _as_batch(flat["v0"], batch)
    _require("v0", v0, np.isfinite(v0) & (v0 > 0), "a finite speed > 0")
    angle = _as_batch(flat["angle"], batch)
    _require(
        "angle",
        angle,
        np.isfinite(angle) & (np.abs(angle) < np.pi / 2),
        "finite and below pi/2 in size (the bodies must approach)",
    )
    spin = _as_batch(flat["spin"], batch)
    _require("spin", spin, np.isfinite(spin), "finite")
    v_n, v_t = v0 * np.cos(angle), v0 * np.sin(angle)
    t_ref = _as_batch(model.contact_time(v_n, wall=wall), batch)
    if flat["dt"] is not None:
        dt = _as_batch(flat["dt"], batch)
        _require("dt", dt, np.isfinite(dt) & (dt > 0), "a finite time step > 0")
    else:
        n = _as_batch(flat["steps_per_contact"], batch)
        _require("steps_per_contact", n, np.isfinite(n) & (n > 0), "a finite number > 0")
        dt = t_ref / n
        _require(
            "dt (reference contact time / steps_per_contact)",
            dt,
            np.isfinite(dt) & (dt > 0),
            "a finite time step > 0",
        )
    if flat["gap"] is not None:
        gap = _as_batch(flat["gap"], batch)
        _require("gap", gap, np.isfinite(gap) & (gap >= 0), "a finite surface gap >= 0")
    else:
        phase = _as_batch(flat["phase"], batch)
        _require("phase", phase, (phase >= 0) & (phase < 1), "in [0, 1)")
        gap = phase * v_n * dt
    head_on = not (np.any(v_t != 0) or np.any(spin != 0))
    if head_on:  # no slip and no spin: tangential and rolling forces vanish, skip them
        model = model.replace(tangential=None, rolling=None)
    if backend not in ("numpy", "numba"):
        raise ContactModelError(f"unknown backend {backend!r}; valid: 'numpy', 'numba'")
    fused = model.tangential == "history" and not model.rolling and not model.cohesion
    fused = fused and model.name in ("hooke", "hertz")
    kernel = model.kernel(wall=wall, backend="numba" if backend == "numba" and fused else "numpy")
    c = kernel.constants
    reach = _as_batch(c["R_i"] if wall else c["R_i"] + c["R_j"], batch)
    ndim = 1 if head_on else 3  # head-on collisions move along the normal only
    x = np.zeros((batch, ndim))
    x[:, 0] = reach + gap
    v = np.zeros((batch, ndim))
    v[:, 0] = -v_n
    if not head_on:
        v[:, 1] = v_t
    w_i = np.zeros((batch, 3))
    w_i[:, 2] = spin
    w_j = np.zeros((batch, 3))
    return (
        kernel,
        integ.State(x, v, w_i, w_j, kernel.new_history(batch)),
        {"v0": v0, "v_n": v_n, "v_t": v_t, "dt": dt, "t_ref": t_ref, "gap": gap, "reach": reach},
    )


def _slip(state, c, wall, batch):
    """Contact-point tangential slip along y (full radii), for the tangential restitution."""
    if state.v.shape[1] == 1:
        return np.zeros(batch)
    r_i = _as_batch(c["R_i"], batch)
    slip = state.v[:, 1] - r_i * state.w_i[:, 2]
    if not wall:
        slip = slip - _as_batch(c["R_j"], batch) * state.w_j[:, 2]
    return slip


def _kinetic(state, c, wall, batch):
    ke = 0.5 * _as_batch(c["m_eff"], batch) * np.einsum("ij,ij->i", state.v, state.v)
    ke = ke + 0.5 * _as_batch(c["I_i"], batch) * np.einsum("ij,ij->i", state.w_i, state.w_i)
    if not wall:
        ke = ke + 0.5 * _as_batch(c["I_j"], batch) * np.einsum("ij,ij->i", state.w_j, state.w_j)
    return ke


def _run(model, flat, wall, integrator, batch, max_contact_times, record, progress, backend):
    kernel, state, p = _initial(model, flat, wall, batch, backend)
    c = kernel.constants
    system = integ.TwoBody(kernel)
    slip0 = _slip(state, c, wall, batch)
    ke0 = _kinetic(state, c, wall, batch)
    if integrator != "rk4":
        state = integ.prime(system, state)
    n_max = np.ceil((p["gap"] / p["v_n"] + max_contact_times * p["t_ref"]) / p["dt"]) + 2
    if np.any(n_max > _STEP_CAP):  # the bound cannot be honoured: refuse before stepping
        k = int(np.argmax(n_max))
        raise ContactModelError(
            f"collide would need {n_max[k]:.3g} steps (dt = {p['dt'][k]:.3g} s, gap = "
            f"{p['gap'][k]:.3g} m, max_contact_times = {max_contact_times:g} reference contact "
            f"times of {p['t_ref'][k]:.3g} s), more than the {_STEP_CAP:,} step cap: use a "
            "larger dt, fewer steps_per_contact, a smaller gap or a smaller max_contact_times"
        )
    n_max = n_max.astype(np.int64)

    res = {
        k: np.zeros(batch)
        for k in (
            "restitution",
            "slip_after",
            "ke_after",
            "max_overlap",
            "max_force",
            "t_end",
        )
    }
    steps_in = np.zeros(batch, dtype=np.int64)
    force_steps = np.zeros(batch, dtype=np.int64)
    done = np.zeros(batch, dtype=bool)
    stuck = np.zeros(batch, dtype=bool)
    passed = np.zeros(batch, dtype=bool)
    touched = np.zeros(batch, dtype=bool)
    prev_delta = np.full(batch, -np.inf)
    active = np.arange(batch)
    series = [] if record else None
    sub_sys, sub_state, dt_a = system, state, p["dt"]
    masses = (_as_batch(c["m_i"], batch), _as_batch(c["m_j"], batch))

    if record:
        series.append(_snapshot(state, state.out, p, masses, wall, c, batch, 0))
    bar = None
    total = int(n_max.max())
    if progress_enabled(progress) and batch * total > 50_000_000:
        from granxr.options import progress_bar as tqdm

        bar = tqdm(total=total, desc="collide", unit="step")
    k = 0
    while active.size:
        k += 1
        sub_state = integ.step(sub_sys, sub_state, dt_a, integrator)
        out = sub_state.out
        delta = sub_state.delta
        touch = out.touching
        idx = active
        live = ~done[idx]  # in recorded runs, finished collisions keep stepping
        touched[idx] |= touch
        steps_in[idx] += touch & live
        force_steps[idx] += (out.normal_force != 0.0) & live
        res["max_overlap"][idx] = np.where(
            live,
            np.maximum(res["max_overlap"][idx], np.where(touch, delta, 0)),
            res["max_overlap"][idx],
        )
        res["max_force"][idx] = np.where(
            live, np.maximum(res["max_force"][idx], out.normal_force), res["max_force"][idx]
        )
        through = sub_state.x[:, 0] <= 0.0  # centres crossed (x is along the initial normal)
        ended = touched[idx] & ~touch & (delta <= 0)
        first_free = ended & (prev_delta[idx] > 0)
        # interpolate the delta = 0 crossing between the last two steps
        t_k = k * dt_a
        d_prev = prev_delta[idx]
        frac = np.where(first_free, d_prev / np.where(first_free, d_prev - delta, 1.0), 0.0)
        res["t_end"][idx] = np.where(first_free & live, t_k - dt_a + frac * dt_a, res["t_end"][idx])
        # an end below zero overlap (JKR detachment): half a step before it was seen
        res["t_end"][idx] = np.where(
            ended & live & ~first_free, t_k - 0.5 * dt_a, res["t_end"][idx]
        )
        prev_delta[idx] = delta
        timeout = k >= n_max[idx]
        finish = (ended | through | timeout) & live
        if record:
            series.append(_snapshot(sub_state, out, p, masses, wall, c, batch, k))
        if finish.any():
            f_idx = idx[finish]
            sf = sub_state.subset(np.flatnonzero(finish))
            res["restitution"][f_idx] = _normal_speed(sf, wall) / p["v_n"][f_idx]
            res["slip_after"][f_idx] = _slip(sf, _sub_consts(c, f_idx), wall, f_idx.size)
            res["ke_after"][f_idx] = _kinetic(sf, _sub_consts(c, f_idx), wall, f_idx.size)
            stuck[f_idx] = timeout[finish] & ~ended[finish] & ~through[finish]
            # no separation, no rebound: report e = 0 rather than a velocity mid-contact
            res["restitution"][f_idx] = np.where(stuck[f_idx], 0.0, res["restitution"][f_idx])
            passed[f_idx] = through[finish]
            done[f_idx] = True
            if not record and not finish.all():  # drop finished collisions from the batch
                sel = np.flatnonzero(~finish)
                sub_state, sub_sys, dt_a = sub_state.subset(sel), sub_sys.subset(sel), dt_a[sel]
            if not record:
                active = idx[~finish]
        if bar is not None:
            bar.update(1)
        if record and done.all():
            break
    if bar is not None:
        bar.close()
    t_on = p["gap"] / p["v_n"]
    with np.errstate(divide="ignore", invalid="ignore"):
        beta_t = np.where(slip0 != 0, -res["slip_after"] / np.where(slip0 != 0, slip0, 1.0), np.nan)
    contact_time = np.where(done & ~stuck & ~passed, res["t_end"] - t_on, np.nan)
    contact_time = np.where(np.isnan(contact_time) & ~passed, steps_in * p["dt"], contact_time)
    evals = integ.INTEGRATORS[integrator]
    # the centres crossed: the bodies went through each other, there is no rebound to report
    restitution = np.where(passed, np.nan, res["restitution"])
    exact = _as_batch(_exact_restitution(kernel), batch)
    steps_per_contact = p["t_ref"] / p["dt"]
    outcome = {
        "restitution": restitution,
        "restitution_exact": exact,
        "tangential_restitution": np.where(passed, np.nan, beta_t),
        "contact_time": contact_time,
        "force_time": force_steps * p["dt"],
        "contact_steps": steps_in,
        "max_overlap": res["max_overlap"],
        "max_force": res["max_force"],
        "energy_ratio": np.where(passed, np.nan, res["ke_after"] / ke0),
        "dt": p["dt"],
        "steps_per_contact": steps_per_contact,
        "force_evaluations": steps_in * evals,
        **_flags(restitution, exact, steps_per_contact, stuck, passed, res["max_overlap"], c),
    }
    return outcome, series, kernel.features


def _flags(restitution, exact, steps_per_contact, stuck, passed, max_overlap, c):
    """The per-collision flags (bool arrays), in the order ``_warn_flags`` reports them."""
    batch = restitution.shape[0]
    with np.errstate(invalid="ignore"):
        return {
            "energy_gain": restitution > 1.0,
            "stuck": stuck,
            "large_overlap": max_overlap / _as_batch(c["R_i"], batch) > 0.1,
            "pass_through": passed,
            "few_steps": steps_per_contact < _FEW_STEPS,
            "undershoot": ~stuck & ~passed & (restitution < _UNDERSHOOT * exact),
        }


def _exact_restitution(kernel):
    """The force law's exact restitution (dt -> 0, head-on), NaN where none is known.

    Hooke: the linear spring-dashpot closed form (the force-zero one with limitForce); Hertz
    with LIGGGHTS' damping: the input e (with limitForce the same force-zero value as the
    linear spring-dashpot of that e). Cohesion, and the other laws, have no closed form here.
    """
    c = kernel.constants
    if kernel.cohesion or kernel.normal not in ("hooke", "hertz"):
        return np.nan
    with np.errstate(invalid="ignore", divide="ignore"):
        if kernel.normal == "hooke":
            lsd = phys.lsd_outcomes(c["k_n"], c["gamma_n"], c["m_eff"])
        else:  # an oscillator with the same e: w = 1, damping rate -ln(e)/pi
            rate = -np.log(c["restitution"]) / np.pi
            lsd = phys.lsd_outcomes(1.0 + rate * rate, 2.0 * rate, 1.0)
            if not kernel.limit_force:
                return c["restitution"]
        key = "force_zero_restitution" if kernel.limit_force else "restitution"
        return np.where(np.isfinite(lsd[key]), lsd[key], np.nan)


def _normal_speed(state, wall):
    """Separation speed along the current normal (> 0 when separating)."""
    if wall:
        return state.v[:, 0]
    dist = np.sqrt(np.einsum("ij,ij->i", state.x, state.x))
    return np.einsum("ij,ij->i", state.v, state.x) / dist


def _sub_consts(c, idx):
    return {k: (v[idx] if isinstance(v, np.ndarray) and v.ndim else v) for k, v in c.items()}


def _snapshot(state, out, p, masses, wall, c, batch, k):
    m_i, m_j = masses
    if wall:
        v_i, v_j = state.v, np.zeros_like(state.v)
    else:  # centre-of-mass frame
        v_i = (m_j / (m_i + m_j))[:, None] * state.v
        v_j = -(m_i / (m_i + m_j))[:, None] * state.v
    x = state.x
    if v_i.shape[1] == 1:  # head-on batch: pad to three components
        v_i = np.pad(v_i, ((0, 0), (0, 2)))
        v_j = np.pad(v_j, ((0, 0), (0, 2)))
        x = np.pad(x, ((0, 0), (0, 2)))
    delta = state.delta if state.delta is not None else np.zeros(batch)
    fn = out.normal_force if out is not None else np.zeros(batch)
    ft = out.force[:, 1] if out is not None and out.force.shape[1] > 1 else np.zeros(batch)
    return {
        "time": k * p["dt"],
        "overlap": delta,
        "normal_force": fn,
        "tangential_force": ft,
        "position": x,
        "v_i": v_i,
        "v_j": v_j,
        "omega_i": state.w_i[:, 2].copy(),
        "omega_j": state.w_j[:, 2].copy(),
        "kinetic_energy": _kinetic(state, c, wall, batch),
    }


# ------------------------------------------------------------------------ adaptive path
def _adaptive(model, flat, wall, batch):
    if np.any(np.asarray(flat["angle"]) != 0) or np.any(np.asarray(flat["spin"]) != 0):
        raise ContactModelError("integrator='adaptive' solves head-on collisions (angle=spin=0)")
    v0 = _as_batch(flat["v0"], batch)
    base = model.replace(tangential=None, rolling=None)
    fields = {}
    for key in ("restitution", "contact_time", "force_time", "max_overlap", "max_force", "nfev"):
        fields[key] = np.zeros(batch)
    for b in range(batch):
        one = _pick(base, b)
        res = integ.adaptive_normal_collision(one.kernel(wall=wall), float(v0[b]))
        for key in fields:
            fields[key][b] = res[key]
    kernel = base.kernel(wall=wall)
    c = kernel.constants
    e = fields["restitution"]
    exact = _as_batch(_exact_restitution(kernel), batch)
    stuck = np.isnan(e)
    return {
        "restitution": e,
        "restitution_exact": exact,
        "tangential_restitution": np.full(batch, np.nan),
        "contact_time": fields["contact_time"],
        "force_time": fields["force_time"],
        "max_overlap": fields["max_overlap"],
        "max_force": fields["max_force"],
        "energy_ratio": e * e,
        "force_evaluations": fields["nfev"],
        # no time step: the step-count flag does not apply (NaN steps_per_contact is False)
        **_flags(
            e, exact, np.full(batch, np.nan), stuck, np.zeros(batch, bool), fields["max_overlap"], c
        ),
    }


def _pick(model, b):
    """The b-th collision of a flattened batch model, with scalar numbers."""

    def one(v):
        return float(v[b]) if isinstance(v, np.ndarray) and v.ndim else v

    mat = MaterialValues(
        **{f.name: one(getattr(model.material, f.name)) for f in dataclasses.fields(MaterialValues)}
    )
    same = model.other is model.material
    oth = (
        mat
        if same
        else MaterialValues(
            **{
                f.name: one(getattr(model.other, f.name))
                for f in dataclasses.fields(MaterialValues)
            }
        )
    )
    new = model.replace(
        radius=one(model.radius),
        other_radius=one(model.other_radius),
        **{k: one(v) for k, v in model.extra.items()},
    )
    new.material, new.other = mat, oth
    return new
