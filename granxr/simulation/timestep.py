"""Time-step advice from the contact physics, not only from the Rayleigh time.

The Rayleigh criterion is velocity-blind and LIGGGHTS' own Hertz check uses the particle mass
instead of the reduced mass (1.32x too long for equal spheres). Here the Hertz (or Hooke)
contact time is computed with the reduced mass and radius at the largest impact speed, and
the number of steps per contact needed for a requested restitution accuracy comes from the
measured work-precision relation of the chosen integrator (``benchmarks/bench_contact.py``).
"""

from __future__ import annotations

import itertools
import math
import warnings
from collections.abc import Iterable
from typing import Any, NamedTuple

import numpy as np

from granxr.errors import ContactModelError
from granxr.simulation.contact import _physics as phys
from granxr.simulation.timestep_table import (
    _error_kind,
    _integrator_kind,
    _normal_kind,
    steps_for_accuracy,
)

__all__ = ["recommend_timestep", "TimestepAdvice", "steps_for_accuracy", "check_timestep"]

_CHECK_ACCURACY = 1e-2  # check_timestep (and a Scene's given dt) warns above this COR error


class TimestepAdvice(NamedTuple):
    """Result of :func:`recommend_timestep`: unpack as ``dt, report = ...``.

    Attributes
    ----------
    dt : float
        Recommended time step [s].
    report : dict
        ``contact_time`` [s] (shortest contact over all species pairs and particle-wall
        contacts, reduced mass, at the largest impact speed), ``rayleigh_time`` [s] (shortest,
        over the particle species only; reported, not a limit), ``steps_per_contact``
        (N = contact_time / dt needed for ``accuracy``), ``fraction_rayleigh`` (dt / T_R),
        ``max_overlap_ratio`` (elastic delta_max / R at that speed), ``impact_speed`` [m/s] (of
        the limiting contact), ``accuracy``, ``model``, ``integrator``, ``limiting_pair``
        ``limiting_contact`` (a sentence: which contact limits, its contact time, speed and
        effective radius and mass) and ``criterion`` (the same, with the fraction of the
        contact time used); ``contact_times`` maps the label of every contact considered to its
        contact time [s]. ``limiting_pair`` is ``((i_material, i_radius), (j_material, j_radius))``
        for two particles, ``((i_material, i_radius), ("wall", k))`` for a particle on the
        ``k``-th of ``walls``, or ``((i_material, i_radius), "wall")`` for a particle on a wall
        of its own material (``walls=None``).
    """

    dt: float
    report: dict[str, Any]


def recommend_timestep(
    materials: Any,
    radii: float | Iterable[float],
    v_max: float,
    *,
    walls: Any = None,
    accuracy: float = 1e-3,
    model: str = "hertz",
    integrator: str = "liggghts",
    error: str = "rms",
) -> TimestepAdvice:
    """Recommend a DEM time step from the contact time at the largest impact speed.

    For every pair of (material, radius) species, and for each species against each wall
    material, the contact time is computed with the reduced mass and radius (Hertz: elastic
    closed form at the impact speed; Hooke: LIGGGHTS' spring from the characteristic
    velocity). A wall is a flat partner of infinite mass: the effective radius and mass of a
    particle-wall contact are the particle's own (R* = r, m* = m), the effective modulus
    combines the particle and wall materials. Each contact time is divided by the steps per
    contact that the integrator needs for a restitution error of ``accuracy`` at that
    contact's restitution (:func:`steps_for_accuracy`; the mean of the two materials' values,
    as the deck writes LIGGGHTS' pair matrix; a wall without a ``restitution`` takes the
    particle's), and the smallest step wins.

    Parameters
    ----------
    materials : Material or sequence of Material
        Objects with ``youngs_modulus``, ``poisson_ratio``, ``density``, ``restitution``
        (and, for Hooke, ``characteristic_velocity``), e.g. ``granxr.params.glass``.
    radii : float or sequence of float
        Particle radii [m]; every radius is combined with every material.
    v_max : float
        Largest particle speed [m/s]. Pair impacts are taken at a relative speed of
        ``2 * v_max`` (as LIGGGHTS does), wall impacts at ``v_max``.
    walls : Material or sequence of Material, optional
        Materials of the walls and meshes the particles touch (never particles themselves).
        ``None`` (default): each species against a wall of its own material; ``()``: no walls.
    accuracy : float, default 1e-3
        Target absolute error of the coefficient of restitution.
    model : {"hertz", "hooke"}
        Normal contact law (Thornton-Ning and JKR load like Hertz: use "hertz").
    integrator : {"liggghts", "euler", "predicted", "rk4"}
        Time integration scheme the step is for ("liggghts" is LIGGGHTS' velocity Verlet).
    error : {"rms", "worst"}, default "rms"
        Bound the RMS error over the contact-onset phase, or the worst phase's error.

    Returns
    -------
    TimestepAdvice
        ``(dt, report)`` named tuple; see :class:`TimestepAdvice` for the report keys.

    Warns
    -----
    UserWarning
        When the elastic overlap at ``v_max`` exceeds 10 % of a radius (the model is then
        outside its validity, and contacts may pass through at higher speeds).

    Examples
    --------
    >>> from types import SimpleNamespace
    >>> glass = SimpleNamespace(youngs_modulus=1e8, poisson_ratio=0.3, density=2500.0,
    ...                         restitution=0.5, characteristic_velocity=1.0)
    >>> dt, report = recommend_timestep(glass, 1e-3, 0.5, accuracy=1e-2)
    >>> round(report["steps_per_contact"]), report["restitution"]
    (16, 0.5)
    >>> round(report["contact_time"] / 8.118081e-5, 5)  # Hertz t_c at 1 m/s relative speed
    1.0
    >>> dt == report["contact_time"] / report["steps_per_contact"]
    True

    A stiff floor under soft grains is a flat partner of infinite mass (R* = r, m* = m), not a
    "particle" of the floor's material: the grain-grain contact still limits.

    >>> steel = SimpleNamespace(youngs_modulus=2e11, poisson_ratio=0.3, density=8050.0)
    >>> dt_floor, report = recommend_timestep(glass, 1e-3, 0.5, walls=[steel], accuracy=1e-2)
    >>> dt_floor == dt, report["limiting_pair"]
    (True, ((0, 0), (0, 0)))
    >>> print(report["criterion"])  # doctest: +NORMALIZE_WHITESPACE
    Hertz contact time 8.12e-05 s of particle (material 0, radius 0.001 m) against particle
    (material 0, radius 0.001 m) at 1 m/s (reduced R* and m*) / 16.3 steps per contact
    (RMS restitution error 0.01 at e = 0.5)
    >>> round(report["contact_times"][((0, 0), ("wall", 0))] * 1e6, 1)  # grain on the floor
    81.2
    """
    advice = _advise(materials, radii, v_max, walls=walls, accuracy=accuracy, model=model,
                     integrator=integrator, error=error)  # fmt: skip
    overlap_ratio = advice.report["max_overlap_ratio"]
    if overlap_ratio > 0.1:
        warnings.warn(
            f"elastic overlap at v_max = {v_max} m/s reaches {overlap_ratio:.3g} of the radius "
            "(> 0.1): the contact law is outside its range and particles may pass through",
            UserWarning,
            stacklevel=2,
        )
    return advice


def _advise(
    materials,
    radii,
    v_max,
    *,
    walls=None,
    accuracy=1e-3,
    model="hertz",
    integrator="liggghts",
    error="rms",
) -> TimestepAdvice:
    """:func:`recommend_timestep` without its warning (safe in threads: no warning filters)."""
    mats = _as_list(materials)
    wall_mats = None if walls is None else _as_list(walls)
    rads = [float(r) for r in np.atleast_1d(np.asarray(radii, dtype=float)).ravel()]
    if not mats or not rads:
        raise ContactModelError("recommend_timestep needs at least one material and one radius")
    if not (np.isfinite(v_max) and v_max > 0):
        raise ContactModelError(f"v_max must be a positive speed, got {v_max!r}")
    if any(r <= 0 for r in rads):
        raise ContactModelError(f"radii must be positive, got {rads}")
    kind = _normal_kind(model)
    species = [
        (im, ir, m, r) for (im, m), (ir, r) in itertools.product(enumerate(mats), enumerate(rads))
    ]

    contacts = {}  # label -> (t_c, delta_max / R_min, restitution)
    for a, b in itertools.combinations_with_replacement(species, 2):
        contacts[(a[0], a[1]), (b[0], b[1])] = _contact(a, b, 2.0 * v_max, kind)
    for a in species:
        if wall_mats is None:  # a wall of the particle's own material
            contacts[(a[0], a[1]), "wall"] = _contact(a, None, v_max, kind)
            continue
        for k, w in enumerate(wall_mats):
            contacts[(a[0], a[1]), ("wall", k)] = _contact(a, None, v_max, kind, w)
    steps = {
        lab: steps_for_accuracy(
            accuracy, model=kind, integrator=integrator, restitution=e, error=error
        )
        for lab, (_, _, e) in contacts.items()
    }
    # the smallest step limits (the first of equal ones)
    label = min(contacts, key=lambda lab: contacts[lab][0] / steps[lab])
    t_c, _, e_limit = contacts[label]
    overlap_ratio = max(ratio for _, ratio, _ in contacts.values())
    t_r = min(
        float(phys.rayleigh_time(r, m.density, m.youngs_modulus, m.poisson_ratio))
        for _, _, m, r in species
    )
    n = steps[label]
    dt = t_c / n
    speed = v_max if _is_wall(label) else 2.0 * v_max
    report = {
        "contact_time": t_c,
        "rayleigh_time": t_r,
        "steps_per_contact": n,
        "fraction_rayleigh": dt / t_r,
        "max_overlap_ratio": overlap_ratio,
        "impact_speed": speed,
        "accuracy": accuracy,
        "error": _error_kind(error),
        "restitution": e_limit,
        "model": kind,
        "integrator": _integrator_kind(integrator),
        "limiting_pair": label,
        "contact_times": {lab: t for lab, (t, _, _) in contacts.items()},
    }
    report["limiting_contact"] = (
        f"{kind.capitalize()} contact time {t_c:.3g} s of {_describe_pair(label, rads)} at "
        f"{speed:.3g} m/s ({_partner_rule(label)})"
    )
    report["criterion"] = (
        f"{report['limiting_contact']} / {n:.3g} steps per contact "
        f"({'RMS' if error == 'rms' else 'worst-phase'} restitution error {accuracy:g} "
        f"at e = {e_limit:.3g})"
    )
    return TimestepAdvice(dt, report)


def check_timestep(
    dt: float,
    materials: Any,
    radii: float | Iterable[float],
    v_max: float,
    *,
    walls: Any = None,
    model: str = "hertz",
    min_steps: float | None = None,
) -> dict[str, Any]:
    """Check a given time step against the rule of :func:`recommend_timestep`.

    The same contact times, pairs and walls as :func:`recommend_timestep` (t_c: the shortest
    Hertz, or Hooke, contact time with the reduced mass at the largest impact speed); the
    step is unsafe when dt > t_c / ``min_steps``. By default ``min_steps`` is the number of
    steps per contact that LIGGGHTS' integrator needs for an RMS restitution error of 1e-2
    at the contact's restitution (16 for Hertz, 38 for Hooke at e = 0.5; 27 and 51 at
    e = 0.1), so the limit is exactly ``recommend_timestep(..., accuracy=1e-2).dt`` while
    ``dt="auto"`` uses the default accuracy 1e-3 (137 steps for Hertz at e = 0.5). The
    report also gives LIGGGHTS' own ``check/timestep/gran`` Hertz fraction, which uses the
    particle mass instead of the reduced mass (2^0.4 = 1.32 times too long for equal
    spheres), and the Rayleigh fraction (reported, not a limit: the Rayleigh time does not
    depend on the impact speed).

    Parameters
    ----------
    dt : float
        Time step [s].
    materials, radii, v_max, walls, model
        As for :func:`recommend_timestep`.
    min_steps : float, optional
        Fewest acceptable steps per contact (default: the steps for an RMS restitution
        error of 1e-2, see :func:`steps_for_accuracy`).

    Returns
    -------
    dict
        ``contact_time``, ``steps_per_contact`` (t_c / dt), ``min_steps``, ``dt_max``
        (t_c / min_steps), ``limiting_pair``, ``impact_speed`` and ``criterion`` (as in
        :class:`TimestepAdvice`, for the limit), ``fraction_rayleigh`` (dt / T_R),
        ``rayleigh_time``, ``liggghts_fraction_hertz`` (what LIGGGHTS reports) and ``ok``
        (dt <= dt_max).

    Warns
    -----
    UserWarning
        When dt > dt_max; the message names the limiting contact and the rule.

    Examples
    --------
    >>> from types import SimpleNamespace
    >>> glass = SimpleNamespace(youngs_modulus=1e8, poisson_ratio=0.3, density=2500.0,
    ...                         restitution=0.5, characteristic_velocity=1.0)
    >>> rep = check_timestep(1e-6, glass, 1e-3, 0.5)
    >>> rep["ok"], round(rep["steps_per_contact"]), round(rep["min_steps"])
    (True, 81, 16)
    >>> rep["dt_max"] == recommend_timestep(glass, 1e-3, 0.5, accuracy=1e-2).dt
    True
    """
    report = _check(dt, materials, radii, v_max, walls=walls, model=model, min_steps=min_steps)
    if not report["ok"]:
        t_c, dt_max = report["contact_time"], report["dt_max"]
        warnings.warn(
            f"dt = {dt:.3g} s gives only {t_c / dt:.1f} steps per contact at v_max = {v_max} m/s;"
            f" the limit is {dt_max:.3g} s = {report['criterion']}; dt / T_Rayleigh = "
            f"{report['fraction_rayleigh']:.3f}",
            UserWarning,
            stacklevel=2,
        )
    return report


def _check(dt, materials, radii, v_max, *, walls=None, model="hertz", min_steps=None) -> dict:
    """:func:`check_timestep` without its warning (safe in threads: no warning filters)."""
    if min_steps is None:
        dt_max, rep = _advise(materials, radii, v_max, walls=walls, model=model,
                              accuracy=_CHECK_ACCURACY)  # fmt: skip
    else:
        _, rep = _advise(materials, radii, v_max, walls=walls, model=model)
        dt_max = rep["contact_time"] / min_steps
    t_c, t_r = rep["contact_time"], rep["rayleigh_time"]
    n_min = t_c / dt_max
    if min_steps is None:
        criterion = rep["criterion"]
    else:
        criterion = f"{rep['limiting_contact']} / {min_steps:g} steps per contact"
    mats = _as_list(materials)
    rads = [float(r) for r in np.atleast_1d(np.asarray(radii, dtype=float)).ravel()]
    # LIGGGHTS: 2.87 (m_i^2 / (R* E*^2 v_rel))^(1/5), m_i the particle mass, v_rel = 2 v_max
    t_lig = min(
        2.87
        * (
            phys.sphere_mass(m.density, r) ** 2
            / (
                phys.reduced(r, r)
                * phys.effective_modulus(
                    m.youngs_modulus, m.poisson_ratio, m.youngs_modulus, m.poisson_ratio
                )
                ** 2
                * 2.0
                * v_max
            )
        )
        ** 0.2
        for m in mats
        for r in rads
    )
    ok = dt <= dt_max
    return {
        "contact_time": t_c,
        "steps_per_contact": t_c / dt,
        "min_steps": n_min,
        "dt_max": dt_max,
        "limiting_pair": rep["limiting_pair"],
        "impact_speed": rep["impact_speed"],
        "criterion": criterion,
        "rayleigh_time": t_r,
        "fraction_rayleigh": dt / t_r,
        "liggghts_fraction_hertz": dt / float(t_lig),
        "ok": bool(ok),
    }


def _contact(a, b, speed, kind, wall=None):
    """Contact time and delta_max / R_min of species a against species b, or (b None) against
    a flat wall of infinite mass (R* = r, m* = m) of material ``wall`` (None: a's material)."""
    _, _, mat_a, r_a = a
    m_a = phys.sphere_mass(mat_a.density, r_a)
    if b is None:
        mat_b = mat_a if wall is None else wall
        r_star, m_star, r_min = r_a, m_a, r_a
    else:
        _, _, mat_b, r_b = b
        m_b = phys.sphere_mass(mat_b.density, r_b)
        r_star, m_star, r_min = phys.reduced(r_a, r_b), phys.reduced(m_a, m_b), min(r_a, r_b)
    e_star = phys.effective_modulus(
        mat_a.youngs_modulus, mat_a.poisson_ratio, mat_b.youngs_modulus, mat_b.poisson_ratio
    )
    rest = _pair_restitution(mat_a, mat_b)
    if kind == "hertz":
        t_c = phys.hertz_contact_time(e_star, r_star, m_star, speed)
        d_max = phys.hertz_max_overlap(e_star, r_star, m_star, speed)
    else:
        k = phys.hooke_stiffness(e_star, r_star, m_star, mat_a.characteristic_velocity)
        gamma = phys.hooke_damping(k, m_star, rest)
        t_c = float(phys.lsd_outcomes(k, gamma, m_star)["contact_time"])
        d_max = speed * math.sqrt(m_star / k)  # elastic amplitude, an upper bound
    return float(t_c), float(d_max / r_min), rest


def _pair_restitution(mat_a, mat_b) -> float:
    """The pair's restitution as the deck writes it (mean of both; a wall without one: a's)."""
    e_a = getattr(mat_a, "restitution", None)
    if e_a is None:
        raise ContactModelError(
            f"the time-step advice depends on the restitution: {mat_a!r} has no 'restitution'"
        )
    e_b = getattr(mat_b, "restitution", None)
    return float(e_a) if e_b is None else 0.5 * (float(e_a) + float(e_b))


def _is_wall(label) -> bool:
    return label[1] == "wall" or label[1][0] == "wall"


def _describe_pair(label, radii) -> str:
    """``label`` of a report in words (materials by index, radii in m)."""

    def particle(im, ir):
        return f"particle (material {im}, radius {radii[ir]:.3g} m)"

    first = particle(*label[0])
    if label[1] == "wall":
        return f"{first} on a wall of its own material"
    if label[1][0] == "wall":
        return f"{first} on wall {label[1][1]}"
    return f"{first} against {particle(*label[1])}"


def _partner_rule(label) -> str:
    return "R* = r, m* = m" if _is_wall(label) else "reduced R* and m*"


def _as_list(materials) -> list:
    if hasattr(materials, "youngs_modulus"):
        return [materials]
    return list(materials)
