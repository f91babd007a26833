"""Vectorised contact force kernels, composed once per combination of sub-models.

A :class:`ContactKernel` is a fixed list of stages (normal law, then only the cohesion,
limitForce, tangential and rolling stages the model uses), each a numpy function over arrays of
contacts. Nothing is decided per contact: a scene without rolling friction never evaluates it.

Conventions (LIGGGHTS ``pair gran``): ``normal`` is the unit vector from body j to body i,
``v_rel = v_i - v_j``, the returned force acts on i (j gets its opposite), overlap
``delta > 0`` means touching, and ``delta_dot = -v_rel . normal`` is the approach rate.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from granxr.errors import ContactModelError

__all__ = ["ContactKernel", "KernelOutput"]

_SQRT_5_6 = 0.91287092917527685576161630466800355658790782499663875  # LIGGGHTS constant


@dataclass
class KernelOutput:
    """Forces on body i, torques on i and j, normal force, new history and history rates."""

    force: np.ndarray  # (n, 3)
    torque_i: np.ndarray | None  # (n, 3) or None without tangential/rolling
    torque_j: np.ndarray | None
    normal_force: np.ndarray  # (n,) signed, > 0 repulsive (including cohesion)
    touching: np.ndarray  # (n,) bool
    history: dict[str, np.ndarray]
    rates: dict[str, np.ndarray]  # d(history)/dt, for integrators that carry history as state


class ContactKernel:
    """One specialised force kernel; built by :meth:`ContactModel.kernel`.

    Parameters
    ----------
    normal : {"hooke", "hertz", "kuwabara_kono", "thornton_ning", "jkr"}
    constants : dict
        Effective constants (floats, or arrays of one value per contact).
    wall : bool
        Particle-wall contact (body j does not move or rotate).
    limit_force, tangential, rolling, cohesion, tangential_damping
        The sub-models, as in :class:`~granxr.simulation.contact.models.ContactModel`.
    backend : {"numpy", "numba"}
        "numba" runs one fused compiled loop (Hooke/Hertz, limitForce, tangential history
        only); numpy stays the reference.

    Examples
    --------
    >>> import numpy as np
    >>> from granxr.simulation.contact import Hooke
    >>> k = Hooke(k_n=1000.0, gamma_n=0.0, tangential=None).kernel()
    >>> out = k.normal_force(np.array([1e-4, -1e-4]), np.zeros(2), {})
    >>> out[0].tolist()
    [0.1, 0.0]
    """

    def __init__(
        self,
        *,
        normal,
        constants,
        wall=False,
        limit_force=False,
        tangential=None,
        rolling=None,
        cohesion=None,
        tangential_damping=True,
        backend="numpy",
    ):
        self.constants = dict(constants)
        self.wall = bool(wall)
        self.normal = normal
        self.limit_force = limit_force
        self.tangential = tangential
        self.rolling = rolling
        self.cohesion = cohesion
        self.tangential_damping = tangential_damping
        self._normal_stage = _NORMAL[normal]
        self.adhesive = normal == "thornton_ning" and bool(self.constants.get("adhesive"))
        if self.adhesive:  # Thornton & Ning 1998, chosen here once for the whole scene
            self._normal_stage = _thornton_ning_adhesive
        stages = []
        if cohesion:
            stages.append(
                _sjkr_pair
                if cohesion == "sjkr" and not wall
                else _sjkr_wall
                if cohesion == "sjkr"
                else _sjkr2_pair
                if not wall
                else _sjkr2_wall
            )
        self._scalar_stages = ([_limit_force] if limit_force else []) + stages
        self._vector_stages = []
        if tangential:
            self._vector_stages.append(
                _tangential_history if tangential == "history" else _tangential_capped
            )
        if rolling:
            self._vector_stages.append(_ROLLING[rolling])
        self.features = tuple(
            [normal]
            + (["adhesion"] if self.adhesive else [])
            + (["limit_force"] if limit_force else [])
            + ([cohesion] if cohesion else [])
            + ([tangential] if tangential else [])
            + ([rolling] if rolling else [])
        )
        if backend not in ("numpy", "numba"):
            raise ContactModelError(f"unknown backend {backend!r}; valid: 'numpy', 'numba'")
        if backend == "numba" and not (
            normal in ("hooke", "hertz")
            and tangential == "history"
            and not rolling
            and not cohesion
        ):
            raise ContactModelError(
                "the numba backend covers hooke/hertz + limitForce + tangential history; "
                f"use backend='numpy' for {'+'.join(self.features)}"
            )
        self.backend = backend

    def __repr__(self):
        return f"ContactKernel({'+'.join(self.features)}, wall={self.wall})"

    def subset(self, index) -> ContactKernel:
        """The same kernel for a subset of the contacts (per-contact constants are indexed)."""
        new = object.__new__(ContactKernel)
        new.__dict__.update(self.__dict__)
        new.constants = {
            k: (v[index] if isinstance(v, np.ndarray) and v.ndim else v)
            for k, v in self.constants.items()
        }
        return new

    def history_keys(self) -> tuple[str, ...]:
        keys = list(_NORMAL_HISTORY.get(self.normal, ()))
        if self.adhesive:
            keys.append("formed")
        if self.tangential:
            keys.append("xi")
        if self.rolling in ("epsd", "epsd2"):
            keys.append("m_roll")
        return tuple(keys)

    def new_history(self, n: int) -> dict[str, np.ndarray]:
        """Zeroed history arrays for ``n`` contacts."""
        hist = {}
        for key in self.history_keys():
            if key in ("xi", "m_roll"):
                hist[key] = np.zeros((n, 3))
            elif key == "formed":
                hist[key] = np.zeros(n, dtype=bool)
            else:
                hist[key] = np.zeros(n)
        return hist

    # ------------------------------------------------------------------ evaluation
    def normal_force(self, delta, delta_dot, history):
        """Normal force only (normal law, limitForce, cohesion): (F_n, touching, ctx)."""
        ctx = {"delta": delta, "delta_dot": delta_dot, "hist_in": history, "hist": {}}
        self._normal_stage(ctx, self.constants)
        ctx["fn_raw"] = ctx["fn"]
        for stage in self._scalar_stages:
            stage(ctx, self.constants)
        touch = ctx["touch"]
        return np.where(touch, ctx["fn"] + ctx.get("f_coh", 0.0), 0.0), touch, ctx

    def __call__(self, delta, normal, v_rel, omega_i, omega_j, history, dt) -> KernelOutput:
        """Evaluate the kernel for ``n`` contacts.

        ``delta`` (n,), ``normal`` (n, 3), ``v_rel`` (n, 3), ``omega_i``/``omega_j`` (n, 3) (or
        None without tangential or rolling), ``history`` from :meth:`new_history` or a
        previous call, ``dt`` the history increment time (0 for rate-based integrators).
        """
        if self.backend == "numba":
            from granxr.simulation.contact import _numba_kernels

            return _numba_kernels.run(self, delta, normal, v_rel, omega_i, omega_j, history, dt)
        vn = np.einsum("ij,ij->i", v_rel, normal)
        fn, touch, ctx = self.normal_force(delta, -vn, history)
        ctx.update(
            normal=normal,
            v_rel=v_rel,
            vn=vn,
            omega_i=omega_i,
            omega_j=omega_j,
            dt=dt,
            fn_total=fn,
            rates={},
        )
        ctx["force"] = fn[:, None] * normal
        ctx["torque_i"] = ctx["torque_j"] = None
        for stage in self._vector_stages:
            stage(ctx, self.constants, self.wall)
        return KernelOutput(
            ctx["force"], ctx["torque_i"], ctx["torque_j"], fn, touch, ctx["hist"], ctx["rates"]
        )


# ------------------------------------------------------------------------ normal laws
def _hooke(ctx, c):
    d = ctx["delta"]
    ctx["touch"] = d > 0.0
    ctx["fn"] = c["k_n"] * d + c["gamma_n"] * ctx["delta_dot"]
    ctx["f_el"] = c["k_n"] * d
    ctx["k_n"], ctx["k_t"], ctx["gamma_t"] = c["k_n"], c["k_t"], c["gamma_t"]


def _hertz(ctx, c):
    d = ctx["delta"]
    touch = d > 0.0
    sqrtval = np.sqrt(c["R_eff"] * np.where(touch, d, 0.0))
    s_n = 2.0 * c["E_eff"] * sqrtval
    s_t = 8.0 * c["G_eff"] * sqrtval
    k_n = 4.0 / 3.0 * c["E_eff"] * sqrtval
    gamma_n = -2.0 * _SQRT_5_6 * c["beta"] * np.sqrt(s_n * c["m_eff"])
    ctx["touch"] = touch
    ctx["f_el"] = k_n * d
    ctx["fn"] = -gamma_n * -ctx["delta_dot"] + ctx["f_el"]  # LIGGGHTS: Fn_damping + Fn_contact
    ctx["k_n"], ctx["k_t"] = k_n, s_t
    ctx["gamma_t"] = -2.0 * _SQRT_5_6 * c["beta"] * np.sqrt(s_t * c["m_eff"])


def _kuwabara_kono(ctx, c):
    d = ctx["delta"]
    touch = d > 0.0
    dpos = np.where(touch, d, 0.0)
    sqrt_d = np.sqrt(dpos)
    k_h = c["k_hertz"]
    ctx["touch"] = touch
    ctx["f_el"] = k_h * dpos * sqrt_d
    ctx["fn"] = ctx["f_el"] + 1.5 * c["A"] * k_h * sqrt_d * ctx["delta_dot"]
    a = np.sqrt(c["R_eff"] * dpos)
    ctx["k_n"] = 4.0 / 3.0 * c["E_eff"] * a
    ctx["k_t"] = 8.0 * c["G_eff"] * a
    ctx["gamma_t"] = -2.0 * _SQRT_5_6 * c["beta"] * np.sqrt(ctx["k_t"] * c["m_eff"])


def _thornton_ning(ctx, c):
    d = ctx["delta"]
    touch = d > 0.0
    dpos = np.where(touch, d, 0.0)
    d_max_old = ctx["hist_in"].get("delta_max", np.zeros_like(d))
    d_max = np.maximum(d_max_old, dpos)
    r, e, p_y, d_y, f_y = c["R_eff"], c["E_eff"], c["yield_stress"], c["delta_y"], c["F_y"]
    k_h = c["k_hertz"]

    def loading(x):
        return np.where(x <= d_y, k_h * x**1.5, f_y + math.pi * p_y * r * (x - d_y))

    f_max = loading(d_max)
    plastic = d_max > d_y
    a_max = np.sqrt(r * d_max)
    r_p = np.where(plastic, 4.0 * e * a_max**3 / (3.0 * np.where(f_max > 0, f_max, 1.0)), r)
    d_p = np.where(plastic, d_max - (3.0 * f_max / (4.0 * e * np.sqrt(r_p))) ** (2.0 / 3.0), 0.0)
    unload = 4.0 / 3.0 * e * np.sqrt(r_p) * np.maximum(dpos - d_p, 0.0) ** 1.5
    fn = np.where(dpos >= d_max_old, loading(dpos), unload)
    ctx["touch"] = touch
    ctx["fn"] = ctx["f_el"] = fn
    ctx["hist"]["delta_max"] = np.where(touch, d_max, 0.0)
    ctx["hist"]["delta_plastic"] = d_p
    ctx["k_n"] = np.where(dpos > 0, fn / np.where(dpos > 0, dpos, 1.0), 0.0)
    sqrtval = np.sqrt(r * dpos)
    ctx["k_t"] = 8.0 * c["G_eff"] * sqrtval
    ctx["gamma_t"] = -2.0 * _SQRT_5_6 * c["beta"] * np.sqrt(ctx["k_t"] * c["m_eff"])


def jkr_contact_radius(delta, c, iterations=30):
    """Contact radius a(delta) on the stable JKR branch (Newton from above; monotone).

    Parameters
    ----------
    delta : array_like
        Overlap (negative in the adhesive neck).
    c : mapping
        Constants of the pair: ``R_eff``, ``E_eff``, ``w`` (work of adhesion), ``a_scale``
        (the radius at zero overlap, ``(2 pi w R*^2 / E*)^(1/3)``) and ``a_detach``.
    iterations : int
        Newton iterations at most.

    Returns
    -------
    numpy.ndarray
        ``a`` solving ``delta = a^2/R* - sqrt(2 pi w a / E*)``.

    Examples
    --------
    >>> import math
    >>> r, e, w = 5e-4, 1e8, 0.1
    >>> c = dict(R_eff=r, E_eff=e, w=w, a_scale=(2 * math.pi * w * r**2 / e) ** (1 / 3),
    ...          a_detach=(math.pi * w * r**2 / (8 * e)) ** (1 / 3))
    >>> a0 = float(jkr_contact_radius(0.0, c))
    >>> bool(abs(a0 - c["a_scale"]) < 1e-12 * a0)
    True
    """
    r, e, w = c["R_eff"], c["E_eff"], c["w"]
    s = np.sqrt(r * np.maximum(delta, 0.0))
    a = 2.0 * (s + c["a_scale"])
    coef = 2.0 * math.pi * w / e
    for _ in range(iterations):
        g = a * a / r - np.sqrt(coef * a) - delta
        dg = 2.0 * a / r - 0.5 * np.sqrt(coef / a)
        a_new = np.maximum(a - g / dg, c["a_detach"])
        if np.all(np.abs(a_new - a) <= 1e-15 * a):
            return a_new
        a = a_new
    # the step test can stall at rounding level (slow, linear convergence near detachment):
    # accept a residual at rounding level, refuse anything else
    g = a * a / r - np.sqrt(coef * a) - delta
    scale = a * a / r + np.sqrt(coef * a) + np.abs(delta)
    bad = np.isfinite(delta) & (a > c["a_detach"]) & ~(np.abs(g) <= 1e-9 * scale)
    if np.any(bad):
        *values, bad = np.broadcast_arrays(delta, r, e, w, bad)
        k = int(np.flatnonzero(bad.ravel())[0])
        d_k, r_k, e_k, w_k = (float(v.ravel()[k]) for v in values)
        raise ContactModelError(
            f"JKR contact radius did not converge in {iterations} Newton iterations "
            f"(delta={d_k:.6g} m, R*={r_k:.6g} m, E*={e_k:.6g} Pa, w={w_k:.6g} J m-2)"
        )
    return a


def jkr_force(a, c):
    """JKR force ``4E* a^3/(3R*) - sqrt(8 pi w E* a^3)`` (> 0 repulsive).

    Parameters
    ----------
    a : array_like
        Contact radius.
    c : mapping
        Constants of the pair: ``R_eff``, ``E_eff`` and ``w`` (work of adhesion).

    Returns
    -------
    numpy.ndarray
        The normal force.

    Examples
    --------
    The force minimum is the pull-off force ``-(3/2) pi w R*``:

    >>> import math
    >>> c = dict(R_eff=5e-4, E_eff=1e8, w=0.1)
    >>> a_c = (9 * math.pi * c["w"] * c["R_eff"] ** 2 / (8 * c["E_eff"])) ** (1 / 3)
    >>> f_c = 1.5 * math.pi * c["w"] * c["R_eff"]
    >>> bool(abs(float(jkr_force(a_c, c)) + f_c) < 1e-12)
    True
    """
    return 4.0 * c["E_eff"] * a**3 / (3.0 * c["R_eff"]) - np.sqrt(
        8.0 * math.pi * c["w"] * c["E_eff"] * a**3
    )


def _jkr(ctx, c):
    d = ctx["delta"]
    formed_old = ctx["hist_in"].get("formed", np.zeros(d.shape, dtype=bool))
    formed = (formed_old | (d > 0.0)) & (d > c["delta_detach"])
    a = _jkr_radius(np.where(formed, d, 0.0), c["R_eff"], c["E_eff"], c["w"])  # w = 0: Hertz
    s_n = 2.0 * c["E_eff"] * a
    gamma_n = -2.0 * _SQRT_5_6 * c["beta"] * np.sqrt(s_n * c["m_eff"])
    f_el = jkr_force(a, c)
    ctx["touch"] = formed
    ctx["fn"] = f_el + gamma_n * ctx["delta_dot"]
    ctx["f_el"] = f_el
    ctx["hist"]["formed"] = formed
    ctx["k_n"] = 4.0 / 3.0 * c["E_eff"] * a
    ctx["k_t"] = 8.0 * c["G_eff"] * a
    ctx["gamma_t"] = -2.0 * _SQRT_5_6 * c["beta"] * np.sqrt(ctx["k_t"] * c["m_eff"])


def _jkr_radius(delta, r, e, w):
    """Stable-branch JKR contact radius for per-contact R*, E*, w (w = 0: Hertz sqrt(R delta))."""
    adh = w > 0.0
    w_s = np.where(adh, w, 1.0)
    c = {
        "R_eff": r,
        "E_eff": e,
        "w": w_s,
        "a_scale": (2.0 * math.pi * w_s * r**2 / e) ** (1.0 / 3.0),
        "a_detach": (math.pi * w_s * r**2 / (8.0 * e)) ** (1.0 / 3.0),
    }
    return np.where(adh, jkr_contact_radius(delta, c), np.sqrt(r * np.maximum(delta, 0.0)))


def _jkr_delta(a, r, e, w):
    return a * a / r - np.sqrt(2.0 * math.pi * w * a / e)


def _tn_plastic_loading(delta, c):
    """Force on the plastic loading curve: LIGGGHTS' incremental tangent integrated exactly.

    With u = sqrt(F1) (F1 the Hertz-equivalent load, F = u^2 - 2 u sqrt(f_c)) the tangent
    dF/d(delta) = (A u - B) / (3u - sqrt(f_c)), A = 3 pi R* p_y, B = 2 a_y E* sqrt(f_c), gives
    d(delta)/du = (6u^2 - 8 s u + 2 s^2) / (A u - B): a rational function with a closed-form
    integral, inverted by Newton (exact start when f_c = 0: the linear Thornton law).
    """
    s = np.sqrt(1.5 * math.pi * c["w"] * c["R_eff"])
    big_a, big_b, u_y = c["plastic_a"], c["plastic_b"], c["u_y"]
    alpha = 6.0 / big_a
    beta = (6.0 * big_b / big_a - 8.0 * s) / big_a
    rem = 2.0 * s * s + big_b * beta
    target = delta - c["delta_y"]
    d_y0 = big_a * u_y - big_b

    def integral(u):
        return (
            0.5 * alpha * (u * u - u_y * u_y)
            + beta * (u - u_y)
            + rem / big_a * np.log((big_a * u - big_b) / d_y0)
        )

    u = np.sqrt(u_y * u_y + big_a * target / 3.0)
    for _ in range(50):
        g = integral(u) - target
        dg = (6.0 * u * u - 8.0 * s * u + 2.0 * s * s) / (big_a * u - big_b)
        u_new = np.maximum(u - g / dg, u_y)
        if np.all(np.abs(u_new - u) <= 1e-15 * u):
            u = u_new
            break
        u = u_new
    else:  # 50 passes without a rounding-level step: accept a small residual only
        g = integral(u) - target
        bad = np.isfinite(target) & ~(np.abs(g) <= 1e-9 * (np.abs(target) + np.abs(c["delta_y"])))
        if np.any(bad):
            k = int(np.flatnonzero(bad)[0])
            raise ContactModelError(
                "Thornton-Ning plastic loading curve did not converge in 50 Newton iterations "
                f"(delta={float(np.ravel(delta)[k]):.6g} m, "
                f"delta_y={float(np.ravel(np.broadcast_to(c['delta_y'], bad.shape))[k]):.6g} m)"
            )
    return u * u - 2.0 * s * u


def _tn_loading(x, c):
    """Virgin loading curve: JKR up to delta_y, then plastic; (force, contact radius)."""
    r, e, w = c["R_eff"], c["E_eff"], c["w"]
    a = _jkr_radius(x, r, e, w)
    f = jkr_force(a, {"R_eff": r, "E_eff": e, "w": w})
    plastic = x > c["delta_y"]
    if np.any(plastic):
        idx = np.flatnonzero(plastic)
        sub = {k: (v[idx] if isinstance(v, np.ndarray) and v.ndim else v) for k, v in c.items()}
        f = f.copy()
        f[idx] = _tn_plastic_loading(x[idx], sub)
    return f, a, plastic


def _thornton_ning_adhesive(ctx, c):
    # Thornton & Ning 1998 as a function of (delta, delta_max): the dt -> 0 limit of LIGGGHTS'
    # incremental law, so that fixed steps and the event-located reference share one curve.
    d = ctx["delta"]
    r, e, w = c["R_eff"], c["E_eff"], c["w"]
    w = w + np.zeros_like(d)
    formed_old = ctx["hist_in"].get("formed", np.zeros(d.shape, dtype=bool))
    d_max_old = ctx["hist_in"].get("delta_max", np.zeros_like(d))  # kept while overlapping
    loading = d >= d_max_old
    d_max = np.where(loading, d, d_max_old)
    f_load, a_load, _ = _tn_loading(np.maximum(d, 0.0), c)
    # unloading / reloading curve through (delta_max, F_max): JKR with the radius R_p
    f_max, a_max, yielded = _tn_loading(np.maximum(d_max, 0.0), c)
    # R_p: the JKR curve of radius R_p passes through (a_max, F_max); its adhesive term
    # sqrt(8 pi w E* a^3) does not depend on R_p, so R_p is explicit
    f1_max = f_max + np.sqrt(8.0 * math.pi * w * e * a_max**3)
    r_p = np.where(yielded, 4.0 * e * a_max**3 / (3.0 * np.where(yielded, f1_max, 1.0)), r)
    shift = np.where(yielded, d_max - _jkr_delta(a_max, r_p, e, w), 0.0)
    a_f = (math.pi * w * r_p**2 / (8.0 * e)) ** (1.0 / 3.0)
    d_detach = shift + _jkr_delta(a_f, r_p, e, w)  # displacement-controlled end
    a_un = _jkr_radius(np.maximum(d - shift, _jkr_delta(a_f, r_p, e, w)), r_p, e, w)
    f_un = jkr_force(a_un, {"R_eff": r_p, "E_eff": e, "w": w})
    formed = (formed_old | (d > 0.0)) & (d > d_detach)
    fn = np.where(formed, np.where(loading, f_load, f_un), 0.0)
    a = np.where(formed, np.where(loading, a_load, a_un), 0.0)
    ctx["touch"] = formed
    ctx["fn"] = ctx["f_el"] = fn
    ctx["hist"]["formed"] = formed
    # a plastic contact that let go at delta > 0 reloads on its own curve (LIGGGHTS'
    # detaching flag); the history is forgotten once the surfaces are apart
    ctx["hist"]["delta_max"] = np.where(formed | (d > 0.0), d_max, 0.0)
    ctx["hist"]["delta_plastic"] = d_detach
    ctx["k_n"] = 4.0 / 3.0 * e * a
    ctx["k_t"] = 8.0 * c["G_eff"] * a
    ctx["gamma_t"] = -2.0 * _SQRT_5_6 * c["beta"] * np.sqrt(ctx["k_t"] * c["m_eff"])


_NORMAL = {
    "hooke": _hooke,
    "hertz": _hertz,
    "kuwabara_kono": _kuwabara_kono,
    "thornton_ning": _thornton_ning,
    "jkr": _jkr,
}
_NORMAL_HISTORY = {"thornton_ning": ("delta_max",), "jkr": ("formed",)}


# ----------------------------------------------------------------- limitForce, cohesion
def _limit_force(ctx, c):
    ctx["fn"] = np.maximum(ctx["fn"], 0.0)


def _sjkr_pair(ctx, c):
    # exact lens-circle area of the two spheres' intersection (LIGGGHTS cohesion sjkr)
    ri, rj = c["R_i"], c["R_j"]
    r = ri + rj - ctx["delta"]
    area = math.pi / 4.0 * (ri + rj - r) * (r + ri - rj) * (r - ri + rj) * (r + ri + rj) / (r * r)
    ctx["f_coh"] = -c["cohesion"] * area * ctx["touch"]


def _sjkr_wall(ctx, c):
    r = c["R_i"] - ctx["delta"]
    ctx["f_coh"] = -c["cohesion"] * math.pi * (c["R_i"] ** 2 - r * r) * ctx["touch"]


def _sjkr2_pair(ctx, c):
    ctx["f_coh"] = -c["cohesion"] * 2.0 * math.pi * ctx["delta"] * 2.0 * c["R_eff"] * ctx["touch"]


def _sjkr2_wall(ctx, c):
    ctx["f_coh"] = -c["cohesion"] * 2.0 * math.pi * c["R_i"] * ctx["delta"] * ctx["touch"]


# ------------------------------------------------------------------------ tangential
def _cross(a, b):
    return np.stack(
        (
            a[:, 1] * b[:, 2] - a[:, 2] * b[:, 1],
            a[:, 2] * b[:, 0] - a[:, 0] * b[:, 2],
            a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0],
        ),
        axis=1,
    )


def _dot(a, b):
    return np.einsum("ij,ij->i", a, b)


def _lever_arms(ctx, c, wall):
    d = ctx["delta"]
    if wall:
        return c["R_i"] - 0.5 * d, None  # LIGGGHTS: radius - delta/2, walls too
    return c["R_i"] - 0.5 * d, c["R_j"] - 0.5 * d


def _slip_velocity(ctx, c, wall):
    """Tangential velocity of i's contact point relative to j's."""
    n, v = ctx["normal"], ctx["v_rel"]
    vt = v - ctx["vn"][:, None] * n
    cr_i, cr_j = _lever_arms(ctx, c, wall)
    wr = cr_i[:, None] * ctx["omega_i"] if np.ndim(cr_i) else cr_i * ctx["omega_i"]
    if not wall:
        wr = wr + (cr_j[:, None] if np.ndim(cr_j) else cr_j) * ctx["omega_j"]
    return vt - _cross(wr, n), cr_i, cr_j


def _history_spring(ctx, c, wall):
    n, touch = ctx["normal"], ctx["touch"]
    v_slip, cr_i, cr_j = _slip_velocity(ctx, c, wall)
    xi = ctx["hist_in"].get("xi")
    xi = np.zeros_like(n) if xi is None else xi
    xi = xi + v_slip * ctx["dt"]
    xi = xi - _dot(xi, n)[:, None] * n  # projection only, as LIGGGHTS (no rotation)
    xi = xi * touch[:, None]
    k_t = _col(ctx["k_t"])
    f_spring = -k_t * xi
    f_cap = c["friction"] * np.abs(ctx["fn"])  # mu |F_n| of the normal model (with limitForce)
    return v_slip, xi, f_spring, f_cap, k_t, cr_i, cr_j


def _finish_tangential(ctx, c, wall, f_t, xi, v_slip, cr_i, cr_j):
    touch = ctx["touch"][:, None]
    f_t = f_t * touch
    ctx["hist"]["xi"] = xi
    ctx["rates"]["xi"] = v_slip * touch
    ctx["force"] = ctx["force"] + f_t
    n = ctx["normal"]
    nxf = _cross(n, f_t)
    ctx["torque_i"] = -_col(cr_i) * nxf
    ctx["torque_j"] = np.zeros_like(nxf) if wall else -_col(cr_j) * nxf


def _tangential_history(ctx, c, wall):
    """LIGGGHTS tangential history: cap on the spring only, dashpot added uncapped."""
    v_slip, xi, f_spring, f_cap, k_t, cr_i, cr_j = _history_spring(ctx, c, wall)
    mag = np.sqrt(_dot(f_spring, f_spring))
    slide = mag > f_cap
    scale = np.where(slide, f_cap / np.where(slide, mag, 1.0), 1.0)[:, None]
    gamma_t = _col(ctx["gamma_t"])
    f_t = np.where(slide[:, None], f_spring * scale, f_spring - gamma_t * v_slip)
    xi = np.where(slide[:, None], -f_t / np.where(k_t > 0, k_t, 1.0), xi)
    _finish_tangential(ctx, c, wall, f_t, xi, v_slip, cr_i, cr_j)


def _tangential_capped(ctx, c, wall):
    """History spring with the total (spring + dashpot) force capped at mu |F_n|."""
    v_slip, xi, f_spring, f_cap, k_t, cr_i, cr_j = _history_spring(ctx, c, wall)
    mag_s = np.sqrt(_dot(f_spring, f_spring))
    slide = mag_s > f_cap
    gamma_t = _col(ctx["gamma_t"])
    f_t = np.where(
        slide[:, None],
        f_spring * (f_cap / np.where(slide, mag_s, 1.0))[:, None],
        f_spring - gamma_t * v_slip,
    )
    mag = np.sqrt(_dot(f_t, f_t))
    over = mag > f_cap
    f_t = f_t * np.where(over, f_cap / np.where(over, mag, 1.0), 1.0)[:, None]
    xi = np.where(slide[:, None], -f_t / np.where(k_t > 0, k_t, 1.0), xi)
    _finish_tangential(ctx, c, wall, f_t, xi, v_slip, cr_i, cr_j)


# -------------------------------------------------------------------------- rolling
def _rolling_omega(ctx, c, wall):
    n = ctx["normal"]
    if wall:  # LIGGGHTS hands walls cr/r * omega_i (cr = R - delta/2, r = R - delta)
        d = ctx["delta"]
        w = ctx["omega_i"] * _col((c["R_i"] - 0.5 * d) / (c["R_i"] - d))
    else:
        w = ctx["omega_i"] - ctx["omega_j"]
    return w - _dot(w, n)[:, None] * n  # torsional part removed


def _add_rolling_torque(ctx, wall, m_r):
    ti = ctx["torque_i"]
    ctx["torque_i"] = m_r if ti is None else ti + m_r
    if ctx["torque_j"] is None:
        ctx["torque_j"] = np.zeros_like(m_r) if wall else -m_r
    elif not wall:
        ctx["torque_j"] = ctx["torque_j"] - m_r


def _rolling_cdt(ctx, c, wall):
    w = _rolling_omega(ctx, c, wall)
    mag = np.sqrt(_dot(w, w))
    unit = w / np.where(mag > 0, mag, 1.0)[:, None]
    m_r = -_col(c["rolling_friction"] * c["R_eff"] * ctx["f_el"] * ctx["touch"]) * unit
    _add_rolling_torque(ctx, wall, m_r)


def _rolling_epsd_common(ctx, c, wall, k_r, damped):
    n, touch = ctx["normal"], ctx["touch"]
    w = _rolling_omega(ctx, c, wall)
    m_s = ctx["hist_in"].get("m_roll")
    m_s = np.zeros_like(n) if m_s is None else m_s
    k_r = _col(k_r)
    m_s = (m_s - k_r * w * ctx["dt"]) * touch[:, None]  # not projected, as LIGGGHTS
    m_cap = c["rolling_friction"] * c["R_eff"] * np.abs(ctx["fn"])
    mag = np.sqrt(_dot(m_s, m_s))
    capped = mag > m_cap
    m_s = m_s * np.where(capped, m_cap / np.where(capped, mag, 1.0), 1.0)[:, None]
    m_r = m_s
    if damped:
        if wall:
            i_r = 1.4 * c["m_i"] * c["R_i"] ** 2
        else:
            a, b = c["m_i"] * c["R_i"] ** 2, c["m_j"] * c["R_j"] ** 2
            i_r = 1.4 * a * b / (a + b)
        m_damp = -_col(c["rolling_damping"] * 2.0 * np.sqrt(i_r * k_r[:, 0])) * w
        m_r = np.where(capped[:, None], m_s, m_s + m_damp)
    m_r = m_r * touch[:, None]
    ctx["hist"]["m_roll"] = m_s
    ctx["rates"]["m_roll"] = -k_r * w * touch[:, None]
    _add_rolling_torque(ctx, wall, m_r)


def _rolling_epsd(ctx, c, wall):
    k_r = 2.25 * ctx["k_n"] * c["rolling_friction"] ** 2 * c["R_eff"] ** 2
    _rolling_epsd_common(ctx, c, wall, k_r * np.ones_like(ctx["delta"]), damped=True)


def _rolling_epsd2(ctx, c, wall):
    k_r = ctx["k_t"] * c["R_eff"] ** 2
    _rolling_epsd_common(ctx, c, wall, k_r * np.ones_like(ctx["delta"]), damped=False)


_ROLLING = {"cdt": _rolling_cdt, "epsd": _rolling_epsd, "epsd2": _rolling_epsd2}


def _col(x: Any) -> Any:
    """Per-contact values as a column for (n, 3) arithmetic; scalars pass through."""
    return x[:, None] if isinstance(x, np.ndarray) and x.ndim == 1 else x
