"""Normal contact laws of the force kernels: one numpy stage per law, and JKR's contact radius
and force.

Each stage takes the kernel's context ``ctx`` (``delta``, ``delta_dot``, history in and out) and
the effective constants ``c``, and sets the normal force ``ctx["fn"]`` (and what the later
stages need: ``f_el``, ``k_t``, ``gamma_t``). :data:`_NORMAL` maps a law's name to its stage and
:data:`_NORMAL_HISTORY` to the history it carries; the LIGGGHTS-variant modules register theirs
there. :class:`~granxr.simulation.contact.kernels.ContactKernel` composes them.

Examples
--------
>>> import numpy as np
>>> ctx = {"delta": np.array([1e-3]), "delta_dot": np.array([0.0]), "hist_in": {}, "hist": {}}
>>> _NORMAL["hooke"](ctx, {"k_n": 1000.0, "gamma_n": 0.0, "k_t": 0.0, "gamma_t": 0.0})
>>> ctx["fn"].tolist()
[1.0]
"""

from __future__ import annotations

import math

import numpy as np

from granxr.errors import ContactModelError

__all__ = ["jkr_contact_radius", "jkr_force"]

_SQRT_5_6 = 0.91287092917527685576161630466800355658790782499663875  # LIGGGHTS constant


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
