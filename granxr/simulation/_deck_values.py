"""Values as a LIGGGHTS deck writes them: checked numbers (:func:`_num`) and file paths,
the seeds (:func:`derive_seeds`: primes > 10000 from the scene's one seed) and the time
step (:func:`resolve_timestep`). Re-exported by :mod:`granxr.simulation.deck`.

Examples
--------
>>> from granxr.simulation._deck_values import _nums, is_prime
>>> _nums([1, 0.5]), is_prime(10007)
('1 0.5', True)
"""

from __future__ import annotations

import hashlib
import math
import os
import warnings
from typing import Any

from granxr.errors import DeckValueError
from granxr.simulation._validate import check_text
from granxr.simulation.scene import Scene

__all__ = ["is_prime", "derive_seeds", "resolve_timestep"]


def is_prime(n: int) -> bool:
    """Deterministic primality test for the seed range (trial division).

    Examples
    --------
    >>> [is_prime(n) for n in (10007, 10009, 10011)]
    [True, True, False]
    """
    if n < 2:
        return False
    if n % 2 == 0:
        return n == 2
    for d in range(3, math.isqrt(n) + 1, 2):
        if n % d == 0:
            return False
    return True


def derive_seeds(seed: int, n: int) -> list[int]:
    """``n`` distinct primes in (10000, 2**31) derived from one ``seed``.

    Examples
    --------
    >>> seeds = derive_seeds(1, 3)
    >>> all(s > 10000 and is_prime(s) for s in seeds), len(set(seeds)), derive_seeds(1, 3) == seeds
    (True, 3, True)
    """
    out: list[int] = []
    k = 0
    while len(out) < n:
        digest = hashlib.sha256(f"granxr-seed:{seed}:{k}".encode()).digest()
        candidate = 10007 + int.from_bytes(digest[:4], "little") % (2**30)
        while not is_prime(candidate):
            candidate += 1
        if candidate not in out:
            out.append(candidate)
        k += 1
    return out


def _num(value: Any, what: str = "value") -> str:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise DeckValueError(f"{what} must be a number, got {value!r}")
    if isinstance(value, int):
        return str(value)
    if not math.isfinite(value):
        raise DeckValueError(f"{what} must be finite, got {value!r}")
    return repr(float(value))


def _nums(values, what: str = "value") -> str:
    return " ".join(_num(v, what) for v in values)


def _path(path: str, what: str) -> str:
    check_text(path, what)
    if not os.path.isfile(path):
        raise DeckValueError(f"{what} {path!r} does not exist")
    return '"' + os.path.abspath(path) + '"'


def _timestep_parts(scene: Scene) -> dict[str, Any]:
    """What the time-step rule sees of a scene: particle materials and radii, and the
    materials of the parts particles touch (primitive walls and wall meshes), with names.
    With explicit restitutions (``Contact.pairs``) each atom type's material takes the lowest
    restitution of its pairs (a lower restitution needs more steps per contact: the rule
    stays on the safe side for every pair)."""
    type1 = scene.species[0].material  # a wall or mesh without a material has atom type 1
    touching = [
        *((f"wall {i} ({w.axis} {w.kind})", w.material) for i, w in enumerate(scene.walls)),
        *((f"mesh {m.name!r}", m.material) for m in scene.meshes if m.wall),
    ]
    from granxr.simulation._scene_checks import pair_values

    explicit = pair_values(scene).get("restitution", {})

    def lowered(material, atom_type: int):
        given = [v for (i, j), v in explicit.items() if atom_type in (i, j)]
        if not given or min(given) >= material.restitution:
            return material
        return material.replace(restitution=min(given))

    return {
        "materials": [lowered(sp.material, k) for k, sp in enumerate(scene.species)],
        "radii": scene.radii(),
        "walls": [
            lowered(mat if mat is not None else type1, scene.type_of(mat) - 1)
            for _, mat in touching
        ],
        "species_names": [sp.name for sp in scene.species],
        "wall_names": [name for name, _ in touching],
    }


def _limiting_contact(parts: dict[str, Any], label) -> str:
    """A report's ``limiting_pair`` in the scene's names."""

    def particle(i_material: int, i_radius: int) -> str:
        name, radius = parts["species_names"][i_material], parts["radii"][i_radius]
        return f"species {name!r} (r = {radius:g} m)"

    (a, b) = label
    if b[0] == "wall":
        return f"{particle(*a)} on {parts['wall_names'][b[1]]} (R* = r, m* = m)"
    return f"{particle(*a)} against {particle(*b)}"


def resolve_timestep(scene: Scene) -> tuple[float, dict[str, Any]]:
    """The time step the deck uses, and how it was found.

    One rule gives both: the shortest contact time t_c (Hertz, or Hooke, with the reduced
    mass and radius at ``scene.estimated_v_max()``) over every pair of particle species and
    every species on every primitive wall and wall mesh (a flat partner of infinite mass:
    R* = r, m* = m, the wall's material in the effective modulus; a wall without a material
    is of the first species' material). ``dt="auto"`` is
    :func:`granxr.simulation.timestep.recommend_timestep` (t_c over the steps for an RMS
    restitution error of 1e-3 at the contact's restitution: 137 for Hertz at e = 0.5). A given
    ``dt`` is checked by :func:`~granxr.simulation.timestep.check_timestep`: a ``UserWarning``
    naming the limiting contact says when dt exceeds t_c over the steps for an RMS restitution
    error of 1e-2 (17 for Hertz at e = 0.5). For the normal
    models given by stiffnesses (``hooke/hysteresis``, ``luding``, ``hooke/stiffness``,
    ``hertz/stiffness``) there is no such rule: ``Scene.dt`` must be given and is used
    unchecked (``info["checked"]`` is False; ``dt="auto"`` raises DeckValueError).

    Examples
    --------
    >>> from granxr.simulation.scene import example_scene
    >>> dt, info = resolve_timestep(example_scene())
    >>> dt, info["source"], info["ok"]
    (1e-05, 'given', True)
    >>> print(info["limit"])
    species 'grain' (r = 0.001 m) against species 'grain' (r = 0.001 m)
    """
    # the warning-free forms of recommend_timestep / check_timestep: their overlap warning is
    # about v_max, the unsafe-dt one is said below in the scene's names (and warning filters,
    # which catch_warnings would change, are not thread-safe: sweeps write decks in threads)
    from granxr.simulation.timestep import _advise, _check

    v_max = scene.estimated_v_max()
    from granxr.simulation._models import DT_GIVEN_MODELS

    if scene.contact.model in DT_GIVEN_MODELS:  # stiffness-given models: no t_c rule here
        if scene.dt == "auto":
            raise DeckValueError(
                f"Contact model {scene.contact.model!r}: granxr has no contact-time rule for "
                'it, so dt="auto" cannot be honoured; give Scene.dt'
            )
        return float(scene.dt), {"source": "given", "checked": False, "v_max": v_max}
    parts = _timestep_parts(scene)
    args = (parts["materials"], parts["radii"], v_max)
    common = {"walls": parts["walls"], "model": scene.contact.model}
    dt_auto, report = _advise(*args, **common)
    if scene.dt == "auto":
        dt = float(dt_auto)
    else:
        dt = float(scene.dt)
        report = _check(dt, *args, **common)
    limit = _limiting_contact(parts, report["limiting_pair"])
    info = {"source": "recommend_timestep" if scene.dt == "auto" else "given", "v_max": v_max}
    info.update(report, limit=limit, dt_auto=float(dt_auto))
    if scene.dt != "auto" and not report["ok"]:
        warnings.warn(
            f"dt={dt:g} s is unsafe for this scene: {report['steps_per_contact']:.2g} steps per "
            f"contact of {limit} at {report['impact_speed']:.3g} m/s (v_max={v_max:.3g} m/s); "
            f"keep dt <= {report['dt_max']:.3g} s = its contact time {report['contact_time']:.3g}"
            f" s / {report['min_steps']:.3g} steps (an RMS restitution error of 1e-2); "
            f'dt="auto" gives {dt_auto:.3g} s (1e-3); dt / T_Rayleigh = '
            f"{report['fraction_rayleigh']:.3g} (reported, not a limit)",
            UserWarning,
            stacklevel=3,
        )
    return dt, info
