"""Effective contact quantities and closed forms shared by the models and the time-step advice.

Formulas follow LIGGGHTS 3.8 (``global_properties.cpp``, ``normal_model_*.h``) so that the
numbers agree with the solver; all functions take floats or numpy arrays.
"""

from __future__ import annotations

import math

import numpy as np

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
