"""Time integrators for two-body contacts, vectorised over a batch of collisions.

* ``"liggghts"``: LIGGGHTS/LAMMPS ``fix nve/sphere`` velocity Verlet, forces (and the dashpot)
  evaluated with x(n+1) and the half-step velocity v(n+1/2), reproduced step for step;
* ``"predicted"``: the same single force evaluation, with the dashpot fed the predicted
  velocity v(n+1/2) + dt/2 a(n) (second order for Hooke);
* ``"euler"``: symplectic (semi-implicit) Euler, v += dt a(x, v); x += dt v;
* ``"rk4"``: classical Runge-Kutta, four force evaluations per step (history as state); the
  forces and overlap a step reports are those at the state it ends in (evaluated once, and
  reused as the next step's first stage), as for velocity Verlet;
* ``"adaptive"``: event-located ``scipy.integrate.solve_ivp`` (DOP853, rtol 1e-12), the
  ground truth for head-on collisions (see :func:`adaptive_normal_collision`).

The relative coordinate is ``x = x_i - x_j`` (or the particle position above a wall at
x = 0 with normal +x); the relative acceleration is F_i / m*.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from granxr.errors import ContactModelError

__all__ = [
    "INTEGRATORS",
    "TwoBody",
    "State",
    "prime",
    "step",
    "integrate",
    "adaptive_normal_collision",
]

# name -> force evaluations per step
INTEGRATORS = {"liggghts": 1, "predicted": 1, "euler": 1, "rk4": 4, "adaptive": None}


@dataclass
class State:
    """Batch state: relative position/velocity (B, 3), spins (B, 3), contact history."""

    x: np.ndarray
    v: np.ndarray
    w_i: np.ndarray
    w_j: np.ndarray
    hist: dict[str, np.ndarray] = field(default_factory=dict)
    a: np.ndarray | None = None  # last relative acceleration (velocity Verlet)
    al_i: np.ndarray | None = None
    al_j: np.ndarray | None = None
    out: Any = None  # last KernelOutput
    delta: np.ndarray | None = None

    def subset(self, idx) -> State:
        def take(v):
            return v[idx] if isinstance(v, np.ndarray) else v

        return State(
            self.x[idx],
            self.v[idx],
            self.w_i[idx],
            self.w_j[idx],
            {k: v[idx] for k, v in self.hist.items()},
            take(self.a),
            take(self.al_i),
            take(self.al_j),
            None,
            take(self.delta),
        )


class TwoBody:
    """Two bodies joined by one contact kernel (particle-particle or particle-wall).

    Parameters
    ----------
    kernel : ContactKernel
    constants : dict
        The kernel's effective constants (``m_eff``, ``I_i``, ``I_j``, ``R_i``, ``R_j``).
    """

    def __init__(self, kernel):
        c = kernel.constants
        self.kernel = kernel
        self.wall = kernel.wall
        self.m_eff = c["m_eff"]
        self.I_i, self.I_j = c["I_i"], c["I_j"]
        self.reach = c["R_i"] if self.wall else c["R_i"] + c["R_j"]
        self.rotates = bool(kernel.tangential or kernel.rolling)

    def subset(self, idx) -> TwoBody:
        return TwoBody(self.kernel.subset(idx))

    def geometry(self, x):
        if self.wall:
            n = np.zeros_like(x)
            n[:, 0] = 1.0
            return self.reach - x[:, 0], n
        if x.shape[1] == 1:  # head-on: one spatial component
            dist = np.abs(x[:, 0])
            return self.reach - dist, np.sign(x)
        dist = np.sqrt(np.einsum("ij,ij->i", x, x))
        return self.reach - dist, x / dist[:, None]

    def evaluate(self, x, v, w_i, w_j, hist, dt):
        """Accelerations (relative, spin i, spin j), kernel output, overlap."""
        delta, n = self.geometry(x)
        out = self.kernel(delta, n, v, w_i, w_j, hist, dt)
        a = out.force / _col(self.m_eff)
        if self.rotates and out.torque_i is not None:
            al_i = out.torque_i / _col(self.I_i)
            al_j = np.zeros_like(al_i) if self.wall else out.torque_j / _col(self.I_j)
        else:
            al_i = al_j = 0.0  # no torques
        return a, al_i, al_j, out, delta


def prime(system: TwoBody, state: State) -> State:
    """Evaluate forces at the initial state (LIGGGHTS ``setup``), before velocity Verlet steps.

    Examples
    --------
    >>> import numpy as np
    >>> from granxr.simulation.contact import Hooke
    >>> body = TwoBody(Hooke(k_n=1e4, gamma_n=0.0, tangential=None).kernel())
    >>> s = prime(body, State(np.array([[1.9e-3]]), np.array([[-1.0]]), np.zeros((1, 3)),
    ...                       np.zeros((1, 3))))
    >>> round(float(s.a[0, 0] * float(body.m_eff)), 12)  # k_n * overlap
    1.0
    """
    a, al_i, al_j, out, delta = system.evaluate(
        state.x, state.v, state.w_i, state.w_j, state.hist, 0.0
    )
    return replace(
        state, a=a, al_i=al_i, al_j=al_j, out=out, delta=delta, hist={**state.hist, **out.history}
    )


def _vv(system, s, dt, predicted):
    h = 0.5 * dt
    v_half = s.v + h * s.a
    x = s.x + dt * v_half
    v_eval = v_half + h * s.a if predicted else v_half  # predicted: v(n+1/2) + dt/2 a(n)
    if system.rotates:
        wi_half, wj_half = s.w_i + h * s.al_i, s.w_j + h * s.al_j
        wi_eval = wi_half + h * s.al_i if predicted else wi_half
        wj_eval = wj_half + h * s.al_j if predicted else wj_half
    else:  # no torques: spins stay as they are
        wi_half = wi_eval = s.w_i
        wj_half = wj_eval = s.w_j
    a, al_i, al_j, out, delta = system.evaluate(x, v_eval, wi_eval, wj_eval, s.hist, dt)
    if system.rotates:
        wi_new, wj_new = wi_half + h * al_i, wj_half + h * al_j
    else:
        wi_new, wj_new = s.w_i, s.w_j
    hist = {**s.hist, **out.history} if out.history else s.hist
    return State(x, v_half + h * a, wi_new, wj_new, hist, a, al_i, al_j, out, delta)


def _euler(system, s, dt):
    # the forces at (x, v) of the step start; evaluated at the end of the previous step (or
    # by prime), so that what a step reports (forces, contact flag, overlap) is at the state
    # it ends in, as for velocity Verlet. The history increment of those forces is the
    # evaluation's own (dt), which prime's evaluation before any contact does not need.
    if s.a is None:  # not primed
        a, al_i, al_j, out, _ = system.evaluate(s.x, s.v, s.w_i, s.w_j, s.hist, dt)
        hist = {**s.hist, **out.history}
    else:
        a, al_i, al_j, hist = s.a, s.al_i, s.al_j, s.hist
    v = s.v + dt * a
    x, w_i, w_j = s.x + dt * v, s.w_i + dt * al_i, s.w_j + dt * al_j
    a, al_i, al_j, out, delta = system.evaluate(x, v, w_i, w_j, hist, dt)
    return State(x, v, w_i, w_j, {**hist, **out.history}, a, al_i, al_j, out, delta)


_RATE_KEYS = ("xi", "m_roll")


def _rk4(system, s, dt):
    # history that has a rate (tangential spring, rolling spring) is integrated as state;
    # max-type history (Thornton-Ning delta_max, JKR formed) is updated at the step ends.
    def f(x, v, wi, wj, hist):
        a, al_i, al_j, out, _ = system.evaluate(x, v, wi, wj, hist, 0.0)
        return v, a, al_i, al_j, out

    hist0 = dict(s.hist)
    if s.out is not None and s.a is not None:  # the previous step's end: this first stage
        k1x, k1v, k1i, k1j, out1 = s.v, s.a, s.al_i, s.al_j, s.out
    else:
        k1x, k1v, k1i, k1j, out1 = f(s.x, s.v, s.w_i, s.w_j, hist0)
    hist0.update(out1.history)  # capped springs and updated maxima at the step start
    keys = [k for k in _RATE_KEYS if k in out1.rates]

    def stage(kx, kv, ki, kj, rates, c):
        hist = dict(hist0)
        for k in keys:
            hist[k] = hist0[k] + c * dt * rates[k]
        return (
            s.x + c * dt * kx,
            s.v + c * dt * kv,
            s.w_i + c * dt * ki,
            s.w_j + c * dt * kj,
            hist,
        )

    k2 = f(*stage(k1x, k1v, k1i, k1j, out1.rates, 0.5))
    k3 = f(*stage(*k2[:4], k2[4].rates, 0.5))
    k4 = f(*stage(*k3[:4], k3[4].rates, 1.0))
    w = dt / 6.0
    x = s.x + w * (k1x + 2 * k2[0] + 2 * k3[0] + k4[0])
    v = s.v + w * (k1v + 2 * k2[1] + 2 * k3[1] + k4[1])
    wi = s.w_i + w * (k1i + 2 * k2[2] + 2 * k3[2] + k4[2])
    wj = s.w_j + w * (k1j + 2 * k2[3] + 2 * k3[3] + k4[3])
    hist = dict(hist0)
    for k in keys:
        hist[k] = hist0[k] + w * (
            out1.rates[k] + 2 * k2[4].rates[k] + 2 * k3[4].rates[k] + k4[4].rates[k]
        )
    # forces, contact flag and overlap at the state the step ends in (not stage 4's, at
    # x + dt k3, where a contact may still hold after the overlap at the step end is gone):
    # the next step's first stage, evaluated here once
    a, al_i, al_j, out, delta = system.evaluate(x, v, wi, wj, hist, 0.0)
    return State(x, v, wi, wj, hist, a, al_i, al_j, out, delta)


def step(system: TwoBody, state: State, dt, integrator: str = "liggghts") -> State:
    """Advance a batch by one step of ``dt`` (scalar or per-collision array).

    Examples
    --------
    >>> import numpy as np
    >>> from granxr.simulation.contact import Hooke
    >>> body = TwoBody(Hooke(k_n=1e4, gamma_n=0.0, tangential=None).kernel())
    >>> s = prime(body, State(np.array([[2e-3, 0, 0]]), np.array([[-1.0, 0, 0]]),
    ...                       np.zeros((1, 3)), np.zeros((1, 3))))
    >>> s = step(body, s, 1e-6)
    >>> float(s.x[0, 0])
    0.001999
    """
    dt = _col(np.asarray(dt, dtype=float)) if np.ndim(dt) else float(dt)
    if integrator == "liggghts":
        return _vv(system, state, dt, predicted=False)
    if integrator == "predicted":
        return _vv(system, state, dt, predicted=True)
    if integrator == "euler":
        return _euler(system, state, dt)
    if integrator == "rk4":
        return _rk4(system, state, dt)
    raise ContactModelError(
        f"unknown integrator {integrator!r}; valid: {[k for k in INTEGRATORS if k != 'adaptive']}"
    )


def integrate(system: TwoBody, state: State, dt, n_steps: int, integrator: str = "liggghts"):
    """Run ``n_steps`` steps; return the final state and per-step relative velocity (n+1, B, 3).

    Examples
    --------
    >>> import numpy as np
    >>> from granxr.simulation.contact import Hooke
    >>> body = TwoBody(Hooke(k_n=1e4, gamma_n=0.0, tangential=None).kernel())
    >>> s0 = State(np.array([[2e-3, 0, 0]]), np.array([[-1.0, 0, 0]]), np.zeros((1, 3)),
    ...            np.zeros((1, 3)))
    >>> s, v = integrate(body, s0, 1e-6, 3)
    >>> v.shape
    (4, 1, 3)
    """
    if integrator != "rk4":
        state = prime(system, state)
    vs = [state.v]
    for _ in range(n_steps):
        state = step(system, state, dt, integrator)
        vs.append(state.v)
    return state, np.stack(vs)


# The phases of one head-on collision, in the only order in which they can follow each other.
# A phase arms its own events only; each terminal event either ends the solve or moves to a
# later phase, so a collision has at most len(_PHASES) segments and no event is re-armed.
_PHASES = ("contact", "elastic_loading", "plastic_loading", "unloading")
_MAX_EVALUATIONS = 100_000


def adaptive_normal_collision(
    kernel,
    v0: float,
    *,
    rtol: float = 1e-12,
    atol_scale: float = 1e-14,
    max_time: float | None = None,
    max_evaluations: int = _MAX_EVALUATIONS,
) -> dict[str, float]:
    """Event-located adaptive solve of one head-on collision (the ground truth).

    Solves m* d2(delta)/dt2 = -F_n(delta, d(delta)/dt) with DOP853 from first touch
    (delta = 0, approach speed ``v0``) and stops at separation: delta = 0 (or the JKR
    detachment overlap), or the force zero when limitForce holds the force at 0 from then on.

    The solve is a one-way sequence of phases, each a ``solve_ivp`` segment with its own
    events: Hooke, Hertz, Kuwabara-Kono and JKR contacts are one segment; Thornton-Ning goes
    elastic loading -> (yield) plastic loading -> (load reversal) unloading -> separation, so
    no step straddles a kink and no event is armed again once it has fired (at most three
    segments). A rebound turning point (d(delta)/dt crossing zero upwards) while the contact
    holds is an adhesive capture: the unloading curve is conservative or dissipative, so the
    bodies can never reach the detachment overlap; the solve ends there with
    ``restitution = NaN`` and ``captured = True``.

    Parameters
    ----------
    kernel : ContactKernel
        A head-on kernel (``tangential=None``, ``rolling=None``) with scalar constants.
    v0 : float
        Approach speed [m/s].
    rtol : float, default 1e-12
        Relative tolerance of DOP853.
    atol_scale : float, default 1e-14
        Absolute tolerances as fractions of the overlap and speed scales.
    max_time : float, optional
        End of the solve [s] (default 200 Hertz/Hooke time scales); a collision that has
        neither separated nor been captured by then gets ``restitution = NaN``.
    max_evaluations : int, default 100000
        Bound on the right-hand-side (force) evaluations of the whole solve.

    Returns
    -------
    dict
        ``restitution`` (NaN without separation), ``contact_time`` (overlap duration),
        ``force_time`` (until the force vanished: earlier with limitForce or plastic
        unloading), ``max_overlap``, ``max_force``, ``nfev``, ``captured`` (bool) and
        ``segments`` (solver segments used).

    Raises
    ------
    ContactModelError
        For a non head-on kernel or bad settings, and when the solve does not progress:
        more than ``max_evaluations`` force evaluations, a segment that does not advance in
        time, a solver failure or more segments than phases. The message names the normal
        law, the yield stress and yield overlap, the surface energy, ``v0`` and ``rtol``.

    Examples
    --------
    >>> from granxr.simulation.contact import Hooke
    >>> k = Hooke(radius=1e-3, youngs_modulus=1e8, restitution=0.5, tangential=None).kernel()
    >>> round(float(adaptive_normal_collision(k, 1.0)["restitution"]), 10)
    0.5
    >>> adaptive_normal_collision(k, 1.0, max_evaluations=50)  # doctest: +ELLIPSIS
    Traceback (most recent call last):
    ...
    granxr.errors.ContactModelError: adaptive reference did not finish: more than 50 force ...
    """
    from scipy.integrate import solve_ivp
    from scipy.optimize import minimize_scalar

    if kernel.tangential or kernel.rolling:
        raise ContactModelError(
            "the adaptive reference solves head-on collisions: build the model with "
            "tangential=None and rolling=None"
        )
    c = kernel.constants
    if any(isinstance(v, np.ndarray) and v.ndim for v in c.values()):
        raise ContactModelError("adaptive_normal_collision takes one collision (scalar constants)")
    if not (math.isfinite(v0) and v0 > 0):
        raise ContactModelError(f"v0 must be a positive speed, got {v0!r}")
    if isinstance(max_evaluations, bool) or not isinstance(max_evaluations, int | np.integer):
        raise ContactModelError(f"max_evaluations must be an integer, got {max_evaluations!r}")
    if max_evaluations < 1:
        raise ContactModelError(f"max_evaluations must be >= 1, got {max_evaluations!r}")
    if max_time is not None and not (max_time > 0):
        raise ContactModelError(f"max_time must be > 0, got {max_time!r}")
    m_eff = float(c["m_eff"])
    if kernel.normal == "hooke":
        scale_d = v0 * math.sqrt(m_eff / float(c["k_n"]))
    else:
        k_h = 4.0 / 3.0 * float(c["E_eff"]) * math.sqrt(float(c["R_eff"]))
        scale_d = (m_eff * v0 * v0 / k_h) ** 0.4
    t_scale = scale_d / v0
    t_end = max_time if max_time is not None else 200.0 * t_scale
    tn = kernel.normal == "thornton_ning"
    d_floor = float(c["delta_detach"]) if kernel.normal == "jkr" else 0.0
    if getattr(kernel, "adhesive", False):
        # adhesive Thornton-Ning lets go below delta = 0: its own detachment event ends the solve
        d_floor = -math.inf
    hist = kernel.new_history(1)
    if "formed" in hist:
        hist["formed"][:] = True  # formed at first touch; the solve stops at detachment
    st = {"unloading": False, "d_max": 0.0, "nfev": 0}

    def stalled(what):
        return ContactModelError(
            f"adaptive reference did not finish: {what} ({_describe(kernel, v0, rtol)})"
        )

    def law(d, ddot, raw):
        h = dict(hist)
        if tn:
            h["delta_max"] = np.array([st["d_max"] if st["unloading"] else max(d, 0.0)])
        f, _, ctx = kernel.normal_force(np.array([d]), np.array([ddot]), h)
        if raw:  # before limitForce: its zero crossing is where the limited force starts
            return float(ctx["fn_raw"][0]), ctx
        return float(f[0]), ctx

    def force(d, ddot):
        return law(d, ddot, False)[0]

    def rhs(_t, y):
        st["nfev"] += 1
        if st["nfev"] > max_evaluations:
            raise stalled(f"more than {max_evaluations} force evaluations, at t = {_t:.6g} s")
        return [y[1], -force(y[0], y[1]) / m_eff]

    def event(fun, direction, terminal=True):
        fun.direction, fun.terminal = direction, terminal
        return fun

    sep = event(lambda _t, y: y[0] - d_floor, -1)
    peak = event(lambda _t, y: y[1], -1, terminal=tn)
    capture = event(lambda _t, y: y[1], 1)  # turning point on the rebound: held by adhesion
    fzero = event(lambda _t, y: law(y[0], y[1], True)[0], -1)

    def arm(phase):
        """The events of a phase and what each terminal one leads to."""
        if phase == "contact":
            events = [sep, peak, capture] + ([fzero] if kernel.limit_force else [])
            return events, ["separated", None, "captured", "separated"]
        if phase == "elastic_loading":
            d_y = float(c["delta_y"])
            yield_pt = event(lambda _t, y: y[0] - d_y, 1)
            return [sep, peak, yield_pt], ["separated", "unloading", "plastic_loading"]
        if phase == "plastic_loading":
            return [sep, peak], ["separated", "unloading"]
        d_p = float(law(st["d_max"], 0.0, False)[1]["hist"]["delta_plastic"][0])
        end = event(lambda _t, y: y[0] - d_p, -1)
        return [sep, end, capture], ["separated", "separated", "captured"]

    phase = "elastic_loading" if tn else "contact"
    y0, t0, d_max, f_max, outcome, segments = [0.0, v0], 0.0, 0.0, 0.0, "timeout", 0
    for _ in _PHASES:
        segments += 1
        events, leads_to = arm(phase)
        sol = solve_ivp(
            rhs,
            (t0, t_end),
            y0,
            method="DOP853",
            rtol=rtol,
            atol=[atol_scale * scale_d, atol_scale * v0],
            events=events,
            dense_output=True,
            first_step=1e-6 * t_scale,
        )
        if sol.status == -1:
            raise stalled(
                f"the solver failed in phase {phase!r} at t = {sol.t[-1]:.6g} s: {sol.message}"
            )
        if not sol.t[-1] > t0:  # strict time progress: an event at the start is no segment
            raise stalled(f"no time progress in phase {phase!r} from t = {t0:.6g} s")
        f_max = max(f_max, _max_force(sol, force, minimize_scalar))
        d_max = max(d_max, float(np.max(sol.y[0])))
        if len(sol.t_events[1]) and events[1] is peak:
            d_max = max(d_max, float(sol.y_events[1][0][0]))
        fired = [i for i, te in enumerate(sol.t_events) if len(te) and events[i].terminal]
        if not fired:
            break  # t_end reached: neither separated nor captured
        i = min(fired, key=lambda k: sol.t_events[k][0])
        t0, y0 = float(sol.t_events[i][0]), list(sol.y_events[i][0])
        nxt = leads_to[i]
        if nxt in ("separated", "captured"):
            outcome = nxt
            break
        if _PHASES.index(nxt) <= _PHASES.index(phase):  # one way only (never re-armed)
            raise stalled(f"phase {nxt!r} after {phase!r}")
        if nxt == "unloading":  # Thornton-Ning: unload from here with the plastic history
            st["unloading"], st["d_max"] = True, y0[0]
            d_max = max(d_max, y0[0])
        phase = nxt
    else:
        raise stalled(f"more than {len(_PHASES)} segments")
    if outcome != "separated":
        return {
            "restitution": float("nan"),
            "contact_time": float("nan"),
            "force_time": float("nan"),
            "max_overlap": d_max,
            "max_force": f_max,
            "nfev": st["nfev"],
            "captured": outcome == "captured",
            "segments": segments,
        }
    t_sep, v_sep = t0, y0[1]  # separation, limited-force zero or end of unloading
    # after the force has vanished the bodies fly apart freely: the overlap ends later
    d_sep = max(y0[0], 0.0)
    t_overlap = t_sep + (d_sep / -v_sep if d_sep > 0 and v_sep < 0 else 0.0)
    return {
        "restitution": -v_sep / v0,
        "contact_time": t_overlap,
        "force_time": t_sep,
        "max_overlap": d_max,
        "max_force": f_max,
        "nfev": st["nfev"],
        "captured": False,
        "segments": segments,
    }


def _describe(kernel, v0, rtol):
    """The settings of an adaptive solve that decide whether it progresses (for errors)."""
    c = kernel.constants
    parts = [f"normal law {kernel.normal!r}", f"features {'+'.join(kernel.features)}"]
    for key, name, unit in (
        ("yield_stress", "yield_stress", "Pa"),
        ("delta_y", "delta_y", "m"),
        ("w", "surface_energy", "J m-2"),
        ("k_n", "k_n", "N m-1"),
        ("restitution", "restitution", ""),
    ):
        if key == "yield_stress" and kernel.normal != "thornton_ning":
            continue
        if key in c:
            parts.append(f"{name}={float(c[key]):.6g}" + (f" {unit}" if unit else ""))
    if kernel.normal == "thornton_ning" and "w" not in c:
        parts.append("surface_energy=0 J m-2")
    parts += [f"v0={v0:.6g} m s-1", f"rtol={rtol:g}"]
    return ", ".join(parts)


def _max_force(sol, force, minimize_scalar):
    """Largest normal force along one solved segment (dense samples, then refined)."""
    ts = np.linspace(sol.t[0], sol.t[-1], 256)
    ys = sol.sol(ts)
    fs = np.array([force(d, dd) for d, dd in zip(ys[0], ys[1], strict=True)])
    k = int(np.argmax(fs))
    lo, hi = ts[max(k - 1, 0)], ts[min(k + 1, len(ts) - 1)]
    if hi <= lo:
        return float(fs[k])
    res = minimize_scalar(
        lambda t: -force(*sol.sol(t)),
        bounds=(lo, hi),
        method="bounded",
        options={"xatol": 1e-14 * max(abs(hi), 1e-300)},
    )
    return float(max(fs[k], -res.fun))


def _col(x):
    return x[:, None] if isinstance(x, np.ndarray) and x.ndim == 1 else x
