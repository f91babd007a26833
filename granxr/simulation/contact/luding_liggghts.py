"""LIGGGHTS 3.8's ``luding`` normal model (Luding 2008 elasto-plastic adhesive spring).

Loading on ``k_1`` (``LoadingStiffness``, N m-1), un- and reloading on ``k_2``, which grows
with the maximum overlap from ``k_1`` to ``k_2max = k_1 * UnloadingStiffness`` (a ratio)
reached at ``delta_lim = k_2max / (k_2max - k_1) * phi_f * 2 R*`` (``phi_f`` the
``coefficientPlasticityDepth``), an adhesive branch ``-k_c delta`` with
``k_c = k_1 * coefficientAdhesionStiffness``, a constant ``pullOffForce`` ``f_0``, and a
dashpot ``gamma = sqrt(4 m* k_1 / (1 + (pi / ln e)^2))`` on the normal and the tangential
relative velocity (``k_t = k_1``). As in LIGGGHTS (whose ``limitForce`` defaults to on for
this model) a negative total force is cut to zero when ``k_c = f_0 = 0``.
:class:`LudingLIGGGHTS` follows ``normal_model_luding.h`` line by line, including how the
adhesive branch moves the stored maximum overlap, so that a two-sphere LIGGGHTS run and
:func:`~granxr.simulation.contact.collide` agree to ~1e-12 (``tests/test_sim_models.py``).

Examples
--------
>>> from granxr.simulation.contact import collide
>>> m = LudingLIGGGHTS(radius=1e-3, loading_stiffness=1000.0, unloading_ratio=2.0,
...                    plasticity_depth=0.05, restitution=0.9, tangential=None)
>>> out = collide(m, 1.0, dt=1e-6)
>>> 0.0 < float(out.restitution) < 0.9
True
"""

from __future__ import annotations

import math

import numpy as np

from granxr.errors import ContactModelError
from granxr.simulation.contact import _physics as phys
from granxr.simulation.contact import kernels as _kernels
from granxr.simulation.contact.models import ContactModel

__all__ = ["LudingLIGGGHTS", "HookeHysteresisLIGGGHTS"]


class LudingLIGGGHTS(ContactModel):
    """Luding's elasto-plastic adhesive spring as LIGGGHTS 3.8 computes it (``model luding``).

    ``loading_stiffness`` k_1 (N m-1, LIGGGHTS ``LoadingStiffness``), ``unloading_ratio``
    k_2max / k_1 (> 1, ``UnloadingStiffness``), ``adhesion_ratio`` k_c / k_1
    (``coefficientAdhesionStiffness``), ``plasticity_depth`` phi_f
    (``coefficientPlasticityDepth``), ``pull_off_force`` f_0 (N, ``pullOffForce``); the
    damping comes from ``restitution``.

    Examples
    --------
    >>> c = LudingLIGGGHTS(radius=1e-3, loading_stiffness=1000.0, unloading_ratio=2.0,
    ...                    plasticity_depth=0.05).constants()
    >>> round(float(c["delta_lim"]), 12)  # 2 * 0.05 * 2 * R* with R* = 0.5 mm
    0.0001
    """

    name = "luding_liggghts"

    def _extra_defaults(self):
        return {"loading_stiffness": 1000.0, "unloading_ratio": 2.0, "adhesion_ratio": 0.0,
                "plasticity_depth": 0.05, "pull_off_force": 0.0}  # fmt: skip

    def constants(self, *, wall=False):
        c = self.effective(wall=wall)
        x = {k: np.asarray(v, dtype=float) for k, v in self.extra.items()}
        for k, v in x.items():
            if not np.all(np.isfinite(v)):
                raise ContactModelError(f"{k} must be finite, got {v!r}")
        if np.any(x["loading_stiffness"] <= 0) or np.any(x["unloading_ratio"] <= 1):
            raise ContactModelError(
                "loading_stiffness must be > 0 and unloading_ratio > 1, got "
                f"{x['loading_stiffness']!r}, {x['unloading_ratio']!r}"
            )
        if np.any(x["adhesion_ratio"] < 0) or np.any(x["plasticity_depth"] < 0):
            raise ContactModelError("adhesion_ratio and plasticity_depth must be >= 0")
        k1 = x["loading_stiffness"]
        k2max = k1 * x["unloading_ratio"]
        ln_e = np.log(c["restitution"])
        gamma = np.sqrt(4.0 * c["m_eff"] * k1 / (1.0 + (math.pi / ln_e) ** 2))
        c.update(k1=k1, k2max=k2max, kc=x["adhesion_ratio"] * k1, f0=x["pull_off_force"],
                 delta_lim=(k2max / (k2max - k1)) * x["plasticity_depth"] * 2.0 * c["R_eff"],
                 gamma=gamma)  # fmt: skip
        return c

    def contact_time(self, v0, *, wall=False):
        c = self.constants(wall=wall)
        return math.pi * np.sqrt(c["m_eff"] / c["k1"]) + 0.0 * np.asarray(v0)


def _stage(ctx, c):
    with np.errstate(invalid="ignore", divide="ignore"):
        _stage_body(ctx, c)


def _stage_body(ctx, c):
    d = ctx["delta"]
    n = d.shape
    touch = d > 0.0
    k1, k2max, kc = c["k1"] + np.zeros(n), c["k2max"] + np.zeros(n), c["kc"] + np.zeros(n)
    f0, lim = c["f0"] + np.zeros(n), c["delta_lim"] + np.zeros(n)
    stored = ctx["hist_in"].get("luding_delta_max", np.zeros(n))
    d_max = np.where(d > stored, d, stored)
    big = d_max >= lim
    k2 = np.where(big, k2max, k1 + (k2max - k1) * d_max / np.where(lim > 0, lim, 1.0))
    f_big = k2 * (d - lim) + k1 * lim
    f_small = k2 * (d - d_max) + k1 * d_max
    adhesive = np.where(big, f_big < -kc * d, (f_small < k1 * d) & ~(f_small > -kc * d))
    f_hys = np.where(
        big,
        np.where(adhesive, -kc * d, f_big),
        np.where(f_small >= k1 * d, k1 * d, np.where(adhesive, -kc * d, f_small)),
    )
    if c.get("hysteresis"):  # hooke/hysteresis moves the stored maximum differently
        back = 0.5 * (d + np.sqrt(d * d + 4.0 * ((k1 + kc) * d * lim / (k2max - k1))))
    else:
        back = (k2 + kc) / (k2 - k1) * d
    new_max = np.where(adhesive, back, d_max)
    fn = f_hys + c["gamma"] * ctx["delta_dot"] + f0  # Fn_damping = -gamma v_n
    if not c.get("hysteresis"):  # luding: LIGGGHTS' limitForce, on by default
        fn = np.where((fn < 0.0) & (kc == 0) & (f0 == 0), 0.0, fn)
    ctx["touch"] = touch
    ctx["fn"] = ctx["f_el"] = np.where(touch, fn, 0.0)
    ctx["hist"]["luding_delta_max"] = np.where(touch, new_max, 0.0)  # surfacesClose: reset
    ctx["k_n"] = ctx["k_t"] = k1
    ctx["gamma_t"] = c["gamma"] + np.zeros(n)


class HookeHysteresisLIGGGHTS(ContactModel):
    """LIGGGHTS 3.8's ``hooke/hysteresis``: the same hysteretic spring as ``luding`` with
    ``k_1`` the ``hooke`` stiffness (from ``characteristic_velocity``), ``k_2max = k_1 *
    max_stiffness_ratio`` (``coefficientMaxElasticStiffness``), ``k_c = k_1 *
    adhesion_ratio`` (``coefficientAdhesionStiffness``), ``plasticity_depth``
    (``coefficientPlasticityDepth``), no pull-off force and no force limit, and its own rule
    for the maximum overlap on the adhesive branch.

    Examples
    --------
    >>> m = HookeHysteresisLIGGGHTS(radius=1e-3, youngs_modulus=1e8, characteristic_velocity=1.0)
    >>> round(float(m.constants()["k1"]), 2)  # the hooke stiffness
    6882.62
    """

    name = "hooke_hysteresis_liggghts"

    def _extra_defaults(self):
        return {"max_stiffness_ratio": 2.0, "adhesion_ratio": 0.0, "plasticity_depth": 0.05}

    def constants(self, *, wall=False):
        c = self.effective(wall=wall)
        x = {k: np.asarray(v, dtype=float) for k, v in self.extra.items()}
        if np.any(x["max_stiffness_ratio"] <= 1) or not all(
            np.all(np.isfinite(v)) for v in x.values()
        ):
            raise ContactModelError("max_stiffness_ratio must be > 1 and every value finite, "
                                    f"got {x!r}")  # fmt: skip
        if np.any(x["adhesion_ratio"] < 0) or np.any(x["plasticity_depth"] < 0):
            raise ContactModelError("adhesion_ratio and plasticity_depth must be >= 0")
        k1 = phys.hooke_stiffness(c["E_eff"], c["R_eff"], c["m_eff"], c["v_char"])
        k2max = k1 * x["max_stiffness_ratio"]
        ln_e = np.log(c["restitution"])
        c.update(
            k1=k1,
            k2max=k2max,
            kc=x["adhesion_ratio"] * k1,
            f0=0.0,
            hysteresis=True,
            delta_lim=(k2max / (k2max - k1)) * x["plasticity_depth"] * 2.0 * c["R_eff"],
            gamma=np.sqrt(4.0 * c["m_eff"] * k1 / (1.0 + (math.pi / ln_e) ** 2)),
        )
        return c

    def contact_time(self, v0, *, wall=False):
        c = self.constants(wall=wall)
        return math.pi * np.sqrt(c["m_eff"] / c["k1"]) + 0.0 * np.asarray(v0)


for _model in (LudingLIGGGHTS, HookeHysteresisLIGGGHTS):
    _kernels._NORMAL.setdefault(_model.name, _stage)
    _kernels._NORMAL_HISTORY.setdefault(_model.name, ("luding_delta_max",))
