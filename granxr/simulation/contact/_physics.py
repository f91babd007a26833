"""Effective contact quantities and closed forms shared by the models and the time-step advice.

Formulas follow LIGGGHTS 3.8 (``global_properties.cpp``, ``normal_model_*.h``) so that the
numbers agree with the solver; all functions take floats or numpy arrays.
"""

from __future__ import annotations

import math

import numpy as np

from granxr.errors import ContactModelError

# t_c = HERTZ_TC_FACTOR * delta_max / v0, with I = (2/5) B(2/5, 1/2) (Hertz 1882)
_I_HERTZ = 0.4 * math.gamma(0.4) * math.gamma(0.5) / math.gamma(0.9)
HERTZ_TC_FACTOR = 2.0 * _I_HERTZ  # 2.9432752...


def effective_modulus(e_i, nu_i, e_j, nu_j):
    """LIGGGHTS ``Yeff``: 1/E* = (1-nu_i^2)/E_i + (1-nu_j^2)/E_j."""
    return 1.0 / ((1.0 - nu_i * nu_i) / e_i + (1.0 - nu_j * nu_j) / e_j)


def effective_shear_modulus(e_i, nu_i, e_j, nu_j):
    """LIGGGHTS ``Geff``: 1/G* = 2(2-nu_i)(1+nu_i)/E_i + 2(2-nu_j)(1+nu_j)/E_j."""
    return 1.0 / (2.0 * (2.0 - nu_i) * (1.0 + nu_i) / e_i + 2.0 * (2.0 - nu_j) * (1.0 + nu_j) / e_j)


def reduced(a, b):
    """a b / (a + b), the reduced mass or radius of a pair."""
    return a * b / (a + b)


def sphere_mass(density, radius):
    """Mass of a solid sphere, 4/3 pi R^3 rho (LIGGGHTS ``set density``)."""
    return 4.0 * math.pi / 3.0 * radius * radius * radius * density


def log_beta(restitution):
    """LIGGGHTS ``betaeff`` = ln e / sqrt(ln^2 e + pi^2) (negative; 0 for e = 1)."""
    lne = np.log(restitution)
    return lne / np.sqrt(lne * lne + math.pi * math.pi)


def hooke_stiffness(e_star, r_star, m_star, v_char):
    """LIGGGHTS ``model hooke`` k_n: elastic delta_max equals the Hertz one at v = V_c."""
    sqrt_r = np.sqrt(r_star)
    return (
        16.0
        / 15.0
        * sqrt_r
        * e_star
        * (15.0 * m_star * v_char * v_char / (16.0 * sqrt_r * e_star)) ** 0.2
    )


def hooke_damping(k_n, m_star, restitution):
    """LIGGGHTS ``model hooke`` gamma_n = sqrt(4 m* k_n ln^2 e / (ln^2 e + pi^2))."""
    lne = np.log(restitution)
    return np.sqrt(4.0 * m_star * k_n * lne * lne / (lne * lne + math.pi * math.pi))


def hertz_max_overlap(e_star, r_star, m_star, v0):
    """Elastic Hertz maximum overlap (15 m* v0^2 / (16 E* sqrt R*))^(2/5)."""
    return (15.0 * m_star * v0 * v0 / (16.0 * e_star * np.sqrt(r_star))) ** 0.4


def hertz_contact_time(e_star, r_star, m_star, v0):
    """Elastic Hertz contact time 2.8682657 (m*^2 / (R* E*^2 v0))^(1/5)."""
    return HERTZ_TC_FACTOR * hertz_max_overlap(e_star, r_star, m_star, v0) / v0


def hertz_max_force(e_star, r_star, delta_max):
    """Hertz force 4/3 E* sqrt(R*) delta^(3/2) at the maximum overlap."""
    return 4.0 / 3.0 * e_star * np.sqrt(r_star) * delta_max**1.5


def rayleigh_time(radius, density, youngs_modulus, poisson_ratio):
    """Rayleigh time pi R sqrt(rho/G) / (0.1631 nu + 0.8766) (LIGGGHTS ``check/timestep/gran``)."""
    shear = youngs_modulus / (2.0 * (1.0 + poisson_ratio))
    return math.pi * radius * np.sqrt(density / shear) / (0.1631 * poisson_ratio + 0.8766)


def lsd_outcomes(k, gamma, m_star, v0=1.0):
    """Closed forms of the linear spring-dashpot (under-damped).

    Returns a dict with ``contact_time`` (delta = 0 end), ``restitution``, ``max_overlap``,
    ``force_zero_time`` and ``force_zero_restitution`` (Schwager & Poeschel 2007).
    """
    w0sq = k / m_star
    bd = gamma / (2.0 * m_star)
    w = np.sqrt(w0sq - bd * bd)
    t_c = math.pi / w
    e = np.exp(-bd * t_c)
    t_max = np.arctan2(w, bd) / w
    d_max = v0 / w * np.exp(-bd * t_max) * np.sin(w * t_max)
    if np.all(w > bd):
        t_f = (math.pi - np.arctan(2.0 * bd * w / (w * w - bd * bd))) / w
    else:
        t_f = np.arctan(2.0 * bd * w / (bd * bd - w * w)) / w
    return {
        "contact_time": t_c,
        "restitution": e,
        "max_overlap": d_max,
        "force_zero_time": t_f,
        "force_zero_restitution": np.exp(-bd * t_f),
    }


def thornton_restitution(v_ratio):
    """Thornton (1997) COR of an elastic-perfectly-plastic sphere for v_i/v_y > 1."""
    q = 1.0 / np.asarray(v_ratio, dtype=float)
    return (
        np.sqrt(6.0 * math.sqrt(3.0) / 5.0)
        * np.sqrt(1.0 - q * q / 6.0)
        * (q / (q + 2.0 * np.sqrt(1.2 - 0.2 * q * q))) ** 0.25
    )


def thornton_yield_velocity(yield_stress, e_star, r_star, m_star):
    """General Thornton yield velocity v_y^2 = pi^5 p_y^5 R*^3 / (30 E*^4 m*)."""
    return np.sqrt(math.pi**5 * yield_stress**5 * r_star**3 / (30.0 * e_star**4 * m_star))


# ------------------------------------------------------------------ damped Hertz contact time
# The LIGGGHTS/Tsuji-damped Hertz contact, in units where the elastic law is x'' = -x^1.5
# (x = delta / (m* v0^2 / k_H)^(2/5), time in the matching unit, x(0) = 0, x'(0) = 1), is
#     x'' = -x^1.5 - alpha x^0.25 x',   alpha = sqrt(5) |beta|,
# so t_c(damped) / t_c(elastic) is a function of alpha alone. It is tabulated once as a
# Chebyshev series in alpha on [0, HERTZ_TIME_ALPHA_MAX] (which covers LIGGGHTS' restitution
# range 0.05 < e <= 1): coefficients from _hertz_time_table_build() (degree 29, least squares
# through 60 Chebyshev nodes of hertz_damped_time_ode; the coefficients fall geometrically,
# 3.4x per degree, to the ODE's noise of ~3e-15 by degree 27).
HERTZ_TIME_ALPHA_MAX = 1.55  # alpha at e = 0.0496


def hertz_damped_time_ode(beta: float, *, rtol: float = 3e-14) -> tuple[float, float]:
    """Solve one damped Hertz contact: (t_c(damped) / t_c(elastic), restitution).

    The overlap's fourth root s = x^(1/4) is the independent variable near x = 0 (where the
    law is not smooth in time: dt/ds = 4 s^3 / v, dv/ds = -4 s^9 / v - 4 alpha s^4 are
    analytic), time in between. DOP853 at rtol 3e-14 leaves a global error of at most ~5e-13
    in the time ratio and ~3e-12 in the restitution (largest near e = 1). The restitution
    equals e(beta) (LIGGGHTS' damping is the exact calibration), a check of the solve.

    Examples
    --------
    >>> f, e = hertz_damped_time_ode(float(log_beta(0.5)))
    >>> round(f, 12), round(e, 12)
    (1.093368543578, 0.5)
    """
    from scipy.integrate import solve_ivp

    alpha = math.sqrt(5.0) * abs(float(beta))
    if not math.isfinite(alpha):
        raise ContactModelError(f"Hertz damped contact time: beta must be finite, got {beta!r}")
    x_switch = 0.5  # below the smallest peak overlap (0.49 at e = 0.05) is never reached
    s_switch = x_switch**0.25

    def near_zero(s, y):
        return [4.0 * s**3 / y[1], -4.0 * s**9 / y[1] - 4.0 * alpha * s**4]

    def middle(_t, y):
        return [y[1], -(y[0] ** 1.5) - alpha * y[0] ** 0.25 * y[1]]

    def back(_t, y):
        return y[0] - x_switch

    back.terminal, back.direction = True, -1
    opts = {"method": "DOP853", "rtol": rtol, "atol": 1e-30}
    a = solve_ivp(near_zero, (0.0, s_switch), [0.0, 1.0], **opts)
    t1, v1 = a.y[:, -1]
    if not (a.success and v1 > 0):
        raise ContactModelError(
            f"Hertz damped contact time: the overlap does not reach {x_switch} (beta={beta!r})"
        )
    b = solve_ivp(middle, (t1, t1 + 50.0), [x_switch, v1], events=back, **opts)
    if not len(b.t_events[0]):  # bounded: the contact must come back within 50 time units
        raise ContactModelError(
            "Hertz damped contact time: the overlap does not return to 0 within 50 elastic "
            f"time units (beta={beta!r}: the restitution is too small)"
        )
    c = solve_ivp(near_zero, (s_switch, 0.0), [b.t_events[0][0], b.y_events[0][0][1]], **opts)
    t_end, v_end = c.y[:, -1]
    return float(t_end / (HERTZ_TC_FACTOR * 1.25**0.4)), float(-v_end)


def _hertz_time_table_build(nodes: int = 60, degree: int = 29) -> np.ndarray:
    """Chebyshev coefficients of t_c(damped)/t_c(elastic) in alpha (how the table was made)."""
    u = np.cos(math.pi * (np.arange(nodes) + 0.5) / nodes)
    alpha = (u + 1.0) / 2.0 * HERTZ_TIME_ALPHA_MAX
    f = [hertz_damped_time_ode(a / math.sqrt(5.0))[0] for a in alpha]
    return np.polynomial.chebyshev.chebfit(u, f, degree)


def hertz_damped_time_factor(beta):
    """t_c(damped) / t_c(elastic) of the LIGGGHTS/Tsuji-damped Hertz contact, vectorised.

    Evaluates the Chebyshev table in alpha = sqrt(5)|beta| (within 5e-13 relative of
    :func:`hertz_damped_time_ode` over 0.05 < e <= 1, and exactly 1 at e = 1); memory and
    time do not grow with the number of distinct values.

    Examples
    --------
    >>> round(float(hertz_damped_time_factor(log_beta(0.5))), 12)
    1.093368543578
    >>> hertz_damped_time_factor(log_beta(np.array([1.0, 0.9]))).round(6).tolist()
    [1.0, 1.011068]
    """
    beta = np.asarray(beta, dtype=float)
    alpha = math.sqrt(5.0) * np.abs(beta)
    if np.any(~(alpha <= HERTZ_TIME_ALPHA_MAX)):
        bad = beta[~(alpha <= HERTZ_TIME_ALPHA_MAX)] if beta.ndim else beta
        raise ContactModelError(
            "Hertz damped contact time: beta must be finite with |beta| <= "
            f"{HERTZ_TIME_ALPHA_MAX / math.sqrt(5.0):.4f} (restitution >= 0.0496), got {bad!r}"
        )
    u = 2.0 * alpha / HERTZ_TIME_ALPHA_MAX - 1.0
    out = np.where(alpha == 0.0, 1.0, np.polynomial.chebyshev.chebval(u, _HERTZ_TIME_CHEB))
    return float(out) if out.ndim == 0 else out


# built by _hertz_time_table_build() (tests/test_contact_physics.py checks it against the ODE)
_HERTZ_TIME_CHEB = np.array(
    [
        1.2820995428234012,
        0.36493468632364834,
        0.10409023299767126,
        0.027301058557567127,
        0.00775254712890765,
        0.0021975673269494247,
        0.000632680577445801,
        0.00018280441388014262,
        5.3071465054949676e-05,
        1.54443492134977e-05,
        4.503587915438662e-06,
        1.3149849341096076e-06,
        3.8434350429970346e-07,
        1.1241548069600811e-07,
        3.289712658855559e-08,
        9.630500884895943e-09,
        2.820006405017114e-09,
        8.258970859524163e-10,
        2.419027285944512e-10,
        7.086091749947443e-11,
        2.074957253124068e-11,
        6.080536548358484e-12,
        1.7787109909241177e-12,
        5.284363887018279e-13,
        1.5461808384185118e-13,
        4.9331641524659856e-14,
        9.658562788495298e-15,
        3.0404709722440593e-15,
        -3.993151876880531e-15,
        3.0658082303460957e-15,
    ]
)
