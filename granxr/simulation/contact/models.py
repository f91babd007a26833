"""Contact models built from materials and radii: LIGGGHTS force laws as vectorised numpy.

A model holds the two bodies' material values, radii and the chosen sub-models (limitForce,
tangential history, rolling resistance, cohesion). :meth:`ContactModel.kernel` returns one
specialised :class:`~granxr.simulation.contact.kernels.ContactKernel` for a particle-particle
or particle-wall contact: the sub-models a scene does not use are simply not in it.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any, ClassVar

import numpy as np

from granxr.errors import ContactModelError
from granxr.simulation.contact import _physics as phys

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

_TANGENTIAL = (None, "history", "history_capped")
_ROLLING = (None, "cdt", "epsd", "epsd2")
_COHESION = (None, "sjkr", "sjkr2")


@dataclasses.dataclass(frozen=True)
class MaterialValues:
    """The material numbers a contact model reads (same names as ``granxr.params.Material``).

    Values may be floats, numpy arrays or xarray DataArrays (for batches of collisions).

    Examples
    --------
    >>> MaterialValues(youngs_modulus=5e6).youngs_modulus
    5000000.0
    """

    youngs_modulus: Any = 1e8  # Pa
    poisson_ratio: Any = 0.3
    restitution: Any = 0.5
    friction: Any = 0.5
    rolling_friction: Any = 0.0
    rolling_damping: Any = 0.0
    cohesion_energy_density: Any = 0.0  # J m-3 (SJKR)
    yield_stress: Any = math.inf  # Pa (Thornton-Ning)
    density: Any = 2500.0  # kg m-3
    characteristic_velocity: Any = 1.0  # m s-1 (Hooke stiffness mapping)

    @classmethod
    def from_any(cls, material: Any = None, **overrides: Any) -> MaterialValues:
        """Read the fields from any object with those attributes (or a mapping), then override.

        Examples
        --------
        >>> MaterialValues.from_any({"density": 7800.0}, restitution=0.9).restitution
        0.9
        """
        values = {}
        names = [f.name for f in dataclasses.fields(cls)]
        if material is not None:
            get = (
                material.get if isinstance(material, dict) else lambda n, d: getattr(material, n, d)
            )
            for name in names:
                v = get(name, None)
                if v is not None:
                    values[name] = v
        unknown = set(overrides) - set(names)
        if unknown:
            raise ContactModelError(f"unknown material values {sorted(unknown)}; valid: {names}")
        values.update(overrides)
        return cls(**values)

    def replace(self, **changes: Any) -> MaterialValues:
        """A copy with some values changed."""
        return dataclasses.replace(self, **changes)


class ContactModel:
    """Base class: two bodies (particle i and particle j, or particle i and a wall).

    Parameters
    ----------
    material : Material-like, optional
        Particle i (any object with the :class:`MaterialValues` attributes, e.g.
        ``granxr.params.glass``); defaults to :class:`MaterialValues` defaults.
    radius : float, default 1e-3
        Radius of particle i [m].
    other : Material-like, optional
        Particle j, or the wall material for wall contacts (default: same as ``material``).
    other_radius : float, optional
        Radius of particle j (default ``radius``).
    limit_force : bool, default False
        LIGGGHTS ``limitForce``: no attractive normal force from the dashpot.
    tangential : {"history", "history_capped", None}, default "history"
        LIGGGHTS ``tangential history`` (Coulomb cap on the spring only, dashpot uncapped), the
        same with the *total* tangential force capped at ``mu * abs(F_n)``, or no tangential force.
    rolling : {None, "cdt", "epsd", "epsd2"}
        Rolling resistance model.
    cohesion : {None, "sjkr", "sjkr2"}
        Simplified JKR cohesion with ``cohesion_energy_density`` [J m-3].
    tangential_damping : bool, default True
        Add the tangential dashpot (LIGGGHTS default).
    **values
        Material numbers overriding both bodies' values (``restitution=0.9``, ...). Pairwise
        coefficients (restitution, friction, rolling friction and damping, cohesion) are
        always taken from ``material``.
    """

    name: ClassVar[str] = "base"

    def __init__(
        self,
        material: Any = None,
        radius: Any = 1e-3,
        *,
        other: Any = None,
        other_radius: Any = None,
        limit_force: bool = False,
        tangential: str | None = "history",
        rolling: str | None = None,
        cohesion: str | None = None,
        tangential_damping: bool = True,
        **values: Any,
    ) -> None:
        extra = {k: values.pop(k) for k in list(values) if k in self._extra_names()}
        self.material = MaterialValues.from_any(material, **values)
        self.other = self.material if other is None else MaterialValues.from_any(other, **values)
        self.radius = radius
        self.other_radius = radius if other_radius is None else other_radius
        self.limit_force = bool(limit_force)
        for value, valid, what in (
            (tangential, _TANGENTIAL, "tangential"),
            (rolling, _ROLLING, "rolling"),
            (cohesion, _COHESION, "cohesion"),
        ):
            if value not in valid:
                raise ContactModelError(f"unknown {what} model {value!r}; valid: {valid}")
        self.tangential = tangential
        self.rolling = rolling
        self.cohesion = cohesion
        self.tangential_damping = bool(tangential_damping)
        self.extra = {**self._extra_defaults(), **extra}

    # subclasses add model-specific keywords here
    def _extra_names(self) -> tuple[str, ...]:
        return tuple(self._extra_defaults())

    def _extra_defaults(self) -> dict[str, Any]:
        return {}

    def replace(self, **changes: Any) -> ContactModel:
        """A copy with some settings changed (``radius=``, ``material=``, ``restitution=``...).

        Examples
        --------
        >>> Hertz(restitution=0.5).replace(restitution=0.9).material.restitution
        0.9
        """
        new = object.__new__(type(self))
        new.__dict__.update(self.__dict__)
        new.extra = dict(self.extra)
        mat_fields = {f.name for f in dataclasses.fields(MaterialValues)}
        mat_changes = {k: changes.pop(k) for k in list(changes) if k in mat_fields}
        if "material" in changes:
            same = new.other is new.material
            new.material = MaterialValues.from_any(changes.pop("material"))
            if same:
                new.other = new.material
        if "other" in changes:
            new.other = MaterialValues.from_any(changes.pop("other"))
        if mat_changes:
            same = new.other is new.material
            new.material = new.material.replace(**mat_changes)
            new.other = new.material if same else new.other.replace(**mat_changes)
        for key in list(changes):
            if key in new.extra:
                new.extra[key] = changes.pop(key)
        for key, value in changes.items():
            if key not in (
                "radius",
                "other_radius",
                "limit_force",
                "tangential",
                "rolling",
                "cohesion",
                "tangential_damping",
            ):
                raise ContactModelError(f"{type(self).__name__} has no setting {key!r}")
            setattr(new, key, value)
        return new

    def __repr__(self) -> str:
        parts = [
            f"radius={_short(self.radius)}",
            f"restitution={_short(self.material.restitution)}",
        ]
        for key in ("limit_force", "tangential", "rolling", "cohesion"):
            parts.append(f"{key}={getattr(self, key)!r}")
        return f"{type(self).__name__}({', '.join(parts)})"

    # ----------------------------------------------------------------- effective quantities
    def effective(self, *, wall: bool = False) -> dict[str, Any]:
        """Effective contact constants (LIGGGHTS ``global_properties``) as numpy values.

        Returns a dict with ``E_eff``, ``G_eff``, ``R_eff``, ``m_eff``, ``R_i``, ``R_j``,
        ``m_i``, ``m_j``, ``I_i``, ``I_j`` (``inf`` for a wall), ``beta`` and the pairwise
        coefficients.

        Examples
        --------
        >>> c = Hertz(radius=1e-3, youngs_modulus=1e8, poisson_ratio=0.3).effective()
        >>> round(float(c["E_eff"]) * 1.82 / 1e8, 12), float(c["R_eff"])
        (1.0, 0.0005)
        """
        mi, mj = self.material, self.other
        arr = _numeric
        _check_inputs(self, wall)
        r_i = arr(self.radius)
        m_i = phys.sphere_mass(arr(mi.density), r_i)
        e_eff = phys.effective_modulus(
            arr(mi.youngs_modulus),
            arr(mi.poisson_ratio),
            arr(mj.youngs_modulus),
            arr(mj.poisson_ratio),
        )
        g_eff = phys.effective_shear_modulus(
            arr(mi.youngs_modulus),
            arr(mi.poisson_ratio),
            arr(mj.youngs_modulus),
            arr(mj.poisson_ratio),
        )
        if wall:
            r_j, m_j = np.inf, np.inf
            r_eff, m_eff = r_i, m_i
        else:
            r_j = arr(self.other_radius)
            m_j = phys.sphere_mass(arr(mj.density), r_j)
            r_eff, m_eff = phys.reduced(r_i, r_j), phys.reduced(m_i, m_j)
        e = arr(mi.restitution)
        return {
            "E_eff": e_eff,
            "G_eff": g_eff,
            "R_eff": r_eff,
            "m_eff": m_eff,
            "R_i": r_i,
            "R_j": r_j,
            "m_i": m_i,
            "m_j": m_j,
            "I_i": 0.4 * m_i * r_i * r_i,
            "I_j": np.inf if wall else 0.4 * m_j * r_j * r_j,
            "restitution": e,
            "beta": phys.log_beta(e),
            "friction": arr(mi.friction),
            "rolling_friction": arr(mi.rolling_friction),
            "rolling_damping": arr(mi.rolling_damping),
            "cohesion": arr(mi.cohesion_energy_density),
            "yield_stress": arr(mi.yield_stress),
            "v_char": arr(mi.characteristic_velocity),
        }

    def constants(self, *, wall: bool = False) -> dict[str, Any]:
        """Effective constants plus the model's own (k_n, gamma_n, yield overlap, ...).

        Examples
        --------
        >>> c = Hooke(radius=1e-3, restitution=1.0).constants(wall=True)
        >>> float(c["gamma_n"]), float(c["m_eff"]) == float(c["m_i"])
        (0.0, True)
        """
        return self.effective(wall=wall)

    def kernel(self, *, wall: bool = False, backend: str = "numpy"):
        """The specialised vectorised force kernel for this combination of sub-models.

        Examples
        --------
        >>> Hertz(tangential=None).kernel().features
        ('hertz',)
        >>> Hooke(limit_force=True, rolling="epsd").kernel(wall=True).features
        ('hooke', 'limit_force', 'history', 'epsd')
        """
        from granxr.simulation.contact.kernels import ContactKernel

        return ContactKernel(
            normal=self.name,
            constants=self.constants(wall=wall),
            wall=wall,
            limit_force=self.limit_force,
            tangential=self.tangential,
            rolling=self.rolling,
            cohesion=self.cohesion,
            tangential_damping=self.tangential_damping,
            backend=backend,
        )

    def contact_time(self, v0: Any, *, wall: bool = False) -> np.ndarray:
        """Reference contact time at normal impact speed ``v0`` (used to set dt from N).

        Hooke: the linear spring-dashpot closed form; Hertz: the damped Hertz time (elastic
        closed form times a factor of e only); Thornton-Ning, JKR, Kuwabara-Kono: the elastic
        Hertz time.

        Examples
        --------
        >>> round(float(Hooke(radius=1e-3, youngs_modulus=1e8).contact_time(1.0)), 7)
        8.87e-05
        """
        raise NotImplementedError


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


def _bad_values(value, bad) -> str:
    """The offending entries of ``value`` (all of a scalar, the first five of a batch)."""
    a = np.asarray(value, dtype=float)
    if a.ndim == 0:
        return repr(float(a))
    shown = a[np.broadcast_to(bad, a.shape)][:5]
    more = int(np.count_nonzero(bad)) - shown.size
    return repr(shown.tolist()) + (f" (and {more} more)" if more > 0 else "")


def _check_inputs(model, wall):
    """Refuse NaN, infinite, zero or negative numbers, and values LIGGGHTS refuses, by name."""

    def positive(name, value):
        a = np.asarray(_numeric(value), dtype=float)
        bad = ~(np.isfinite(a) & (a > 0))
        if np.any(bad):
            raise ContactModelError(
                f"{name} must be a finite number > 0, got {_bad_values(a, bad)}"
            )

    def liggghts_range(name, value, ok, rule):
        a = np.asarray(_numeric(value), dtype=float)
        bad = ~ok(a)
        if np.any(bad):  # LIGGGHTS' own sanity check, in its words
            raise ContactModelError(f"{name}: {rule} required, got {_bad_values(a, bad)}")

    positive("radius", model.radius)
    if not wall:
        positive("other_radius", model.other_radius)
    for which, mat in (("", model.material), ("other ", model.other)):
        positive(f"{which}youngs_modulus", mat.youngs_modulus)
        positive(f"{which}density", mat.density)
        liggghts_range(
            f"{which}poisson_ratio",
            mat.poisson_ratio,
            lambda a: (a >= 0) & (a <= 0.5),
            "0 <= poissonsRatio <= 0.5",
        )
    liggghts_range(
        "restitution",
        model.material.restitution,
        lambda a: (a > 0.05) & (a <= 1),
        "0.05 < coefficientRestitution <= 1",
    )


def _short(value) -> str:
    """repr of a number; batches (arrays, DataArrays) as their size and range only."""
    if np.ndim(value) == 0:
        return repr(value)
    a = np.asarray(getattr(value, "values", value), dtype=float)
    return f"<{a.size} values in [{a.min():.6g}, {a.max():.6g}]>"


def _numeric(value):
    """Float or ndarray (DataArrays are flattened by collide before they get here)."""
    if hasattr(value, "values") and not isinstance(value, np.ndarray):
        value = value.values
    out = np.asarray(value, dtype=float)
    return float(out) if out.ndim == 0 else out
