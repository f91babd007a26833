"""The contact-model base: material values, :class:`ContactModel` and its input checks.

:class:`ContactModel` holds the two bodies' material values, radii and the chosen sub-models;
the force laws (:mod:`granxr.simulation.contact.models` and the LIGGGHTS-variant modules)
subclass it.

Examples
--------
>>> MaterialValues.from_any(youngs_modulus=1e7).youngs_modulus
10000000.0
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any, ClassVar

import numpy as np

from granxr.errors import ContactModelError
from granxr.simulation.contact import _physics as phys

__all__ = ["MaterialValues", "ContactModel"]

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
        >>> from granxr.simulation.contact import Hertz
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
        >>> from granxr.simulation.contact import Hertz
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
        >>> from granxr.simulation.contact import Hooke
        >>> c = Hooke(radius=1e-3, restitution=1.0).constants(wall=True)
        >>> float(c["gamma_n"]), float(c["m_eff"]) == float(c["m_i"])
        (0.0, True)
        """
        return self.effective(wall=wall)

    def kernel(self, *, wall: bool = False, backend: str = "numpy"):
        """The specialised vectorised force kernel for this combination of sub-models.

        Examples
        --------
        >>> from granxr.simulation.contact import Hertz, Hooke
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
        >>> from granxr.simulation.contact import Hooke
        >>> round(float(Hooke(radius=1e-3, youngs_modulus=1e8).contact_time(1.0)), 7)
        8.87e-05
        """
        raise NotImplementedError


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
