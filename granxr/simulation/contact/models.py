"""Contact models built from materials and radii: LIGGGHTS force laws as vectorised numpy.

A model holds the two bodies' material values, radii and the chosen sub-models (limitForce,
tangential history, rolling resistance, cohesion). :meth:`ContactModel.kernel` returns one
specialised :class:`~granxr.simulation.contact.kernels.ContactKernel` for a particle-particle
or particle-wall contact: the sub-models a scene does not use are simply not in it.
"""

from __future__ import annotations

import math

import numpy as np

from granxr.errors import ContactModelError
from granxr.simulation.contact import _physics as phys
from granxr.simulation.contact.model_base import ContactModel, MaterialValues, _numeric

__all__ = [
    "MaterialValues",
    "ContactModel",
    "Hooke",
    "SpringDashpot",
    "Hertz",
    "HertzMindlin",
    "ThorntonNing",
    "JKR",
]


class Hooke(ContactModel):
    """Linear spring-dashpot, LIGGGHTS ``model hooke`` (Cundall & Strack 1979).

    k_n is LIGGGHTS' mapping from the characteristic velocity (elastic overlap equal to the
    Hertz one at V_c) and gamma_n = sqrt(4 m* k_n ln^2 e / (ln^2 e + pi^2)); pass ``k_n=`` and
    ``gamma_n=`` for the direct form. ``kt_to_kn`` sets k_t / k_n (LIGGGHTS default 1;
    ``ktToKnUser`` gives 2/7).

    Examples
    --------
    >>> m = Hooke(radius=1e-3, youngs_modulus=1e8, density=2500.0, characteristic_velocity=1.0)
    >>> round(float(m.constants()["k_n"]), 2)
    6882.62
    >>> float(Hooke(k_n=1e4, gamma_n=0.0).constants()["gamma_n"])
    0.0
    """

    name = "hooke"

    def _extra_defaults(self):
        return {"k_n": None, "gamma_n": None, "kt_to_kn": 1.0}

    def constants(self, *, wall=False):
        c = self.effective(wall=wall)
        k_n = self.extra["k_n"]
        k_n = (
            phys.hooke_stiffness(c["E_eff"], c["R_eff"], c["m_eff"], c["v_char"])
            if k_n is None
            else _numeric(k_n)
        )
        g_n = self.extra["gamma_n"]
        g_n = (
            phys.hooke_damping(k_n, c["m_eff"], c["restitution"]) if g_n is None else _numeric(g_n)
        )
        c.update(
            k_n=k_n,
            gamma_n=g_n,
            k_t=_numeric(self.extra["kt_to_kn"]) * k_n,
            gamma_t=g_n if self.tangential_damping else 0.0 * g_n,
        )
        return c

    def contact_time(self, v0, *, wall=False):
        c = self.constants(wall=wall)
        return phys.lsd_outcomes(c["k_n"], c["gamma_n"], c["m_eff"])["contact_time"] + 0.0 * v0


class Hertz(ContactModel):
    """Hertz normal law with LIGGGHTS/Tsuji damping, Mindlin tangential stiffness 8 G* a.

    F_n = 4/3 E* a delta + gamma_n d(delta)/dt with a = sqrt(R* delta) and
    gamma_n = -2 sqrt(5/6) beta sqrt(2 E* a m*): the restitution is velocity-independent and
    equals the input one exactly (limitForce off).

    Examples
    --------
    >>> m = Hertz(radius=1e-3, youngs_modulus=1e8, restitution=1.0)
    >>> round(float(m.contact_time(1.0)) / 8.118081e-5, 6)
    1.0
    """

    name = "hertz"

    def contact_time(self, v0, *, wall=False):
        c = self.effective(wall=wall)
        v0 = _numeric(v0)
        t_el = phys.hertz_contact_time(c["E_eff"], c["R_eff"], c["m_eff"], v0)
        return t_el * phys.hertz_damped_time_factor(c["beta"])


class ThorntonNing(ContactModel):
    """Thornton (1997) elastic-perfectly-plastic normal law (no adhesion, no dashpot).

    Hertz loading up to the yield pressure p_y = ``yield_stress``, then linear plastic
    loading F = F_y + pi p_y R* (delta - delta_y), Hertzian unloading with the enlarged
    radius R_p down to the plastic overlap delta_p. History: the maximum overlap.

    With ``surface_energy`` w > 0 (the work of adhesion, LIGGGHTS ``gamma_surf``; pull-off
    force f_c = 3/2 pi w R*) this becomes Thornton & Ning (1998): JKR loading (contact at
    delta = 0 with F = -8/9 f_c) up to the yield contact radius a_y, where
    p_y = 2 E* a_y / (pi R*) - sqrt(2 w E* / (pi a_y)); then the plastic law of LIGGGHTS'
    ``normal_model_thornton_ning.h``, integrated exactly; unloading and reloading on the JKR
    curve of the enlarged radius R_p through (delta_max, F_max), detaching under
    displacement control at -5/9 of that curve's pull-off force. ``yield_ratio`` sets
    a_y = yield_ratio * R_i as LIGGGHTS does (instead of ``yield_stress``). History: the
    maximum overlap and the "formed" flag.

    Examples
    --------
    >>> m = ThorntonNing(radius=1e-3, youngs_modulus=1e8, yield_stress=2e6, tangential=None)
    >>> float(m.constants()["delta_y"]) > 0
    True
    >>> c = ThorntonNing(radius=1e-3, surface_energy=0.05, yield_stress=2e6).constants()
    >>> bool(c["adhesive"]), round(float(c["F_pulloff"] / (1.5 * math.pi * 0.05 * 5e-4)), 12)
    (True, 1.0)
    """

    name = "thornton_ning"

    def _extra_defaults(self):
        return {"surface_energy": 0.0, "yield_ratio": None}

    def constants(self, *, wall=False):
        w = _numeric(self.extra["surface_energy"])
        if np.any(w < 0):
            raise ContactModelError(f"surface_energy must be >= 0, got {w!r}")
        c = self.effective(wall=wall)
        if self.extra["yield_ratio"] is not None:  # LIGGGHTS: yield radius a_y = ratio * R_i
            a_y = _numeric(self.extra["yield_ratio"]) * c["R_i"]
            c["yield_stress"] = 2.0 * c["E_eff"] * a_y / (math.pi * c["R_eff"]) - np.sqrt(
                2.0 * w * c["E_eff"] / (math.pi * a_y)
            )
        if np.any(w > 0):
            return _thornton_ning_adhesive_constants(c, w)
        p_y = c["yield_stress"]
        delta_y = c["R_eff"] * (math.pi * p_y / (2.0 * c["E_eff"])) ** 2
        k_h = 4.0 / 3.0 * c["E_eff"] * np.sqrt(c["R_eff"])
        c.update(
            delta_y=delta_y,
            k_hertz=k_h,
            F_y=k_h * delta_y**1.5,
            v_yield=phys.thornton_yield_velocity(p_y, c["E_eff"], c["R_eff"], c["m_eff"]),
        )
        return c

    def contact_time(self, v0, *, wall=False):
        c = self.effective(wall=wall)
        return phys.hertz_contact_time(c["E_eff"], c["R_eff"], c["m_eff"], _numeric(v0))


def _thornton_ning_adhesive_constants(c, w):
    """Thornton & Ning (1998) constants: JKR ones plus the yield point on the JKR curve."""
    from granxr.simulation.contact.kernels import jkr_force

    e_eff, r_eff = c["E_eff"], c["R_eff"]
    w = w + 0.0 * r_eff
    p_y = np.asarray(c["yield_stress"] + 0.0 * w, dtype=float)
    if np.any(~(p_y > 0)):
        raise ContactModelError(
            f"ThorntonNing: yield pressure must be > 0 (check surface_energy and yield_ratio), "
            f"got {c['yield_stress']!r}"
        )
    # yield radius a_y from p_y = 2E*a/(pi R*) - sqrt(2wE*/(pi a)): increasing and concave in
    # a, so Newton from the adhesion-free radius (below the root) climbs to it monotonically
    finite = np.isfinite(p_y)
    p_f = np.where(finite, p_y, 1.0)
    a_y = math.pi * r_eff * p_f / (2.0 * e_eff)
    k = 2.0 * w * e_eff / math.pi
    for _ in range(60):
        h = 2.0 * e_eff * a_y / (math.pi * r_eff) - np.sqrt(k / a_y) - p_f
        dh = 2.0 * e_eff / (math.pi * r_eff) + 0.5 * np.sqrt(k / a_y) / a_y
        step = h / dh
        a_y = a_y - step
        if np.all(np.abs(step) <= 1e-15 * a_y):
            break
    else:  # 60 passes without a rounding-level step: accept a rounding-level residual only
        h = 2.0 * e_eff * a_y / (math.pi * r_eff) - np.sqrt(k / a_y) - p_f
        if np.any(~(np.abs(h) <= 1e-9 * (p_f + np.sqrt(k / a_y)))):
            raise ContactModelError(
                "ThorntonNing: the yield contact radius did not converge in 60 Newton "
                f"iterations (yield_stress={c['yield_stress']!r}, surface_energy={w!r})"
            )
    a_y = np.where(finite, a_y, np.inf)
    jkr = {"R_eff": r_eff, "E_eff": e_eff, "w": w}
    a_c = (9.0 * math.pi * w * r_eff**2 / (8.0 * e_eff)) ** (1.0 / 3.0)
    a_safe = np.where(finite, a_y, 1.0)
    d_y = a_safe**2 / r_eff - np.sqrt(2 * math.pi * w * a_safe / e_eff)
    delta_y = np.where(finite, d_y, np.inf)
    f_c = 1.5 * math.pi * w * r_eff
    u_y = np.where(finite, np.sqrt(4.0 * e_eff * a_safe**3 / (3.0 * r_eff)), np.inf)
    s = np.sqrt(f_c)
    big_a = 3.0 * math.pi * r_eff * p_f  # the plastic tangent's coefficients (LIGGGHTS)
    big_b = 2.0 * a_safe * e_eff * s
    if np.any(finite & ((a_safe <= a_c) | (big_a * u_y <= big_b))):
        raise ContactModelError(
            "ThorntonNing: the yield contact radius is below the JKR pull-off radius "
            "(plastic from the start is not supported); raise yield_stress or lower "
            "surface_energy"
        )
    c.update(
        adhesive=True,
        w=w,
        F_pulloff=f_c,
        a_pulloff=a_c,
        a_detach=(math.pi * w * r_eff**2 / (8.0 * e_eff)) ** (1.0 / 3.0),
        delta_detach=-0.75 * (math.pi**2 * w**2 * r_eff / e_eff**2) ** (1.0 / 3.0),
        a_scale=(2.0 * math.pi * w * r_eff**2 / e_eff) ** (1.0 / 3.0),
        a_y=a_y,
        delta_y=delta_y,
        F_y=np.where(finite, jkr_force(a_safe, jkr), np.inf),
        u_y=u_y,
        plastic_a=big_a,
        plastic_b=big_b,
        k_hertz=4.0 / 3.0 * e_eff * np.sqrt(r_eff),
        v_yield=phys.thornton_yield_velocity(p_y, e_eff, r_eff, c["m_eff"]),
    )
    for key in ("a_y", "delta_y", "F_y", "u_y", "plastic_a", "plastic_b"):
        c[key] = _numeric(c[key])
    return c


class JKR(ContactModel):
    """Johnson-Kendall-Roberts adhesive elastic contact with the LIGGGHTS-style dashpot.

    delta = a^2/R* - sqrt(2 pi w a / E*),  F = 4 E* a^3 / (3 R*) - sqrt(8 pi w E* a^3), with w
    = ``surface_energy`` the work of adhesion [J m-2]. The contact forms at delta = 0 on
    approach and breaks at the displacement-controlled detachment overlap delta_f < 0.

    Examples
    --------
    >>> m = JKR(radius=1e-3, surface_energy=0.05, tangential=None)
    >>> c = m.constants()
    >>> round(float(c["F_pulloff"] / (1.5 * 3.141592653589793 * 0.05 * 5e-4)), 12)
    1.0
    """

    name = "jkr"

    def _extra_defaults(self):
        return {"surface_energy": 0.0}

    def constants(self, *, wall=False):
        c = self.effective(wall=wall)
        w = _numeric(self.extra["surface_energy"])
        if np.any(w < 0):
            raise ContactModelError(f"surface_energy must be >= 0, got {w!r}")
        e_eff, r_eff = c["E_eff"], c["R_eff"]
        c.update(
            w=w,
            F_pulloff=1.5 * math.pi * w * r_eff,
            a_pulloff=(9.0 * math.pi * w * r_eff**2 / (8.0 * e_eff)) ** (1.0 / 3.0),
            a_detach=(math.pi * w * r_eff**2 / (8.0 * e_eff)) ** (1.0 / 3.0),
            delta_detach=-0.75 * (math.pi**2 * w**2 * r_eff / e_eff**2) ** (1.0 / 3.0),
            a_scale=(2.0 * math.pi * w * r_eff**2 / e_eff) ** (1.0 / 3.0),
        )
        c["delta_pulloff"] = -(c["a_pulloff"] ** 2) / (3.0 * r_eff)
        return c

    def contact_time(self, v0, *, wall=False):
        c = self.effective(wall=wall)
        return phys.hertz_contact_time(c["E_eff"], c["R_eff"], c["m_eff"], _numeric(v0))


class KuwabaraKono(Hertz):
    """Viscoelastic Hertz law (Kuwabara & Kono 1987; Brilliantov et al. 1996).

    F_n = 4/3 E* sqrt(R*) (delta^(3/2) + 3/2 A delta^(1/2) d(delta)/dt) with the dissipative
    constant A = ``dissipative_constant`` [s]; the restitution then falls with the impact
    speed as a function of q = 3/2 A (rho/m*)^(2/5) v^(1/5) only. The tangential stiffness is
    Mindlin's 8 G* a, without tangential damping unless the restitution asks for it.

    Examples
    --------
    >>> m = KuwabaraKono(radius=1e-3, dissipative_constant=1e-6, tangential=None)
    >>> float(m.constants()["A"])
    1e-06
    """

    name = "kuwabara_kono"

    def _extra_defaults(self):
        return {"dissipative_constant": 0.0}

    def constants(self, *, wall=False):
        c = self.effective(wall=wall)
        c["A"] = _numeric(self.extra["dissipative_constant"])
        c["k_hertz"] = 4.0 / 3.0 * c["E_eff"] * np.sqrt(c["R_eff"])
        return c

    def contact_time(self, v0, *, wall=False):
        c = self.effective(wall=wall)
        return phys.hertz_contact_time(c["E_eff"], c["R_eff"], c["m_eff"], _numeric(v0))

    def q(self, v0, *, wall=False):
        """The scaling variable q = 3/2 A (rho/m*)^(2/5) v^(1/5), rho = 4/3 E* sqrt(R*)."""
        c = self.constants(wall=wall)
        return 1.5 * c["A"] * (c["k_hertz"] / c["m_eff"]) ** 0.4 * _numeric(v0) ** 0.2


SpringDashpot = Hooke
HertzMindlin = Hertz
