"""LIGGGHTS 3.8's ``thornton_ning`` normal model step by step (its incremental form).

:class:`~granxr.simulation.contact.models.ThorntonNing` integrates Thornton's law exactly;
LIGGGHTS' ``normal_model_thornton_ning.h`` instead adds, each step, the tangent stiffness at
the *new* overlap times the overlap increment (``F += 2 E* a d(delta)`` while elastic, with
``a`` from the previous force), keeps ten history values per contact (the previous overlap
and force, the maxima, yield/adhesion/detaching flags) and applies its own detaching rules.
:class:`ThorntonNingLIGGGHTS` reproduces that recipe, so that a two-sphere LIGGGHTS run and
:func:`~granxr.simulation.contact.collide` (integrator ``"liggghts"``) give the same
velocities to ~1e-12 (``tests/test_sim_models.py``). Like LIGGGHTS it has no normal
dashpot; its tangential dashpot is LIGGGHTS' ``gammat`` of this model (which has the
opposite sign of the Hertz model's).

Examples
--------
>>> from granxr.simulation.contact import collide
>>> m = ThorntonNingLIGGGHTS(radius=1e-3, youngs_modulus=1e8, yield_ratio=0.005,
...                          tangential=None)
>>> out = collide(m, 1.0, dt=2e-7)
>>> 0.1 < float(out.restitution) < 0.2
True
"""

from __future__ import annotations

import math

import numpy as np

from granxr.errors import ContactModelError
from granxr.simulation.contact import _physics as phys
from granxr.simulation.contact import kernels as _kernels
from granxr.simulation.contact.models import ContactModel

__all__ = ["ThorntonNingLIGGGHTS"]

_KEYS = (
    "tn_virgin", "tn_delta_old", "tn_delta_max", "tn_force_old", "tn_force_max",
    "tn_adhesion", "tn_detach_delta", "tn_detaching", "tn_detach_force", "tn_yielded",
)  # fmt: skip


class ThorntonNingLIGGGHTS(ContactModel):
    """Thornton-Ning as LIGGGHTS 3.8 computes it (``model thornton_ning``), step by step.

    ``surface_energy`` is LIGGGHTS ``surfaceEnergy`` (J m-2; the pull-off force is
    ``3/2 pi w R*``), ``yield_ratio`` its ``coefficientYieldRatio`` (yield contact radius
    ``a_y = yield_ratio * R_i``, the yield pressure follows). Meant for fixed-step runs with
    the ``"liggghts"`` integrator: the force depends on the step.

    Examples
    --------
    >>> c = ThorntonNingLIGGGHTS(radius=1e-3, surface_energy=0.05, yield_ratio=0.02).constants()
    >>> round(float(c["f_c"] / (1.5 * math.pi * 0.05 * 5e-4)), 12)
    1.0
    """

    name = "thornton_ning_liggghts"

    def _extra_defaults(self):
        return {"surface_energy": 0.0, "yield_ratio": 0.01}

    def constants(self, *, wall=False):
        c = self.effective(wall=wall)
        w = np.asarray(self.extra["surface_energy"], dtype=float)
        ratio = np.asarray(self.extra["yield_ratio"], dtype=float)
        if np.any(w < 0) or not np.all(np.isfinite(w)):
            raise ContactModelError(f"surface_energy must be finite and >= 0, got {w!r}")
        if np.any(ratio <= 0) or not np.all(np.isfinite(ratio)):
            raise ContactModelError(f"yield_ratio must be finite and > 0, got {ratio!r}")
        e, r = c["E_eff"], c["R_eff"]
        a_y = c["R_i"] * ratio
        p_y = 2.0 * e * a_y / (math.pi * r) - np.sqrt(2.0 * w * e / (math.pi * a_y))
        if np.any(p_y <= 0):
            raise ContactModelError("Invalid yield stress, please check surface energy and "
                                    f"yield ratio (LIGGGHTS' check): p_y = {p_y!r}")  # fmt: skip
        limit = (2.0 * e * e * w / (math.pi**2 * r)) ** (1.0 / 3.0)
        c.update(w=w, a_y=a_y, p_y=p_y, plastic_from_start=p_y < limit,
                 f_c=1.5 * math.pi * w * r)  # fmt: skip
        return c

    def contact_time(self, v0, *, wall=False):
        c = self.effective(wall=wall)
        return phys.hertz_contact_time(c["E_eff"], c["R_eff"], c["m_eff"], np.asarray(v0))


def _fl(force, fc, adhesion):
    root = np.sqrt(fc * (force + fc))
    return force + 2.0 * np.where(adhesion == 1, fc - root, fc + root)


def _a(fl, e, r, delta, w):
    # pow(x, 1/3) as in C: NaN for x < 0
    return np.where(w == 0, np.sqrt(r * delta), np.power(3.0 * r * fl / (4.0 * e), 1.0 / 3.0))


def _elastic_df(a, e, fl, fc):
    ratio = (3.0 * np.sqrt(fl) - 3.0 * np.sqrt(fc)) / (3.0 * np.sqrt(fl) - np.sqrt(fc))
    return np.where(fc != 0, 2.0 * e * a * ratio, 2.0 * e * a)


def _plastic_df(a_y, e, fl, fc, p_y, r):
    up = 3.0 * math.pi * r * p_y * np.sqrt(fl) - 2.0 * a_y * e * np.sqrt(fc)
    return np.where(fc != 0, up / (3.0 * np.sqrt(fl) - np.sqrt(fc)), 2.0 * e * a_y)


def _branch2(force_old, fc, adhesion, e, r, delta, dn, w):
    fl = _fl(force_old, fc, adhesion)
    df = _elastic_df(_a(fl, e, r, delta, w), e, fl, fc) * dn
    return force_old + df, df


def _stage(ctx, c):
    with np.errstate(invalid="ignore", divide="ignore"):
        _stage_body(ctx, c)


def _stage_body(ctx, c):
    d = ctx["delta"]
    n = d.shape
    h = {k: ctx["hist_in"].get(k, np.zeros(n)) for k in _KEYS}
    touch = d > 0.0
    e, r0, w = c["E_eff"] + np.zeros(n), c["R_eff"] + np.zeros(n), c["w"] + np.zeros(n)
    a_y, p_y = c["a_y"] + np.zeros(n), c["p_y"] + np.zeros(n)
    pfs = np.asarray(c["plastic_from_start"]) + np.zeros(n, dtype=bool)
    fc0 = 1.5 * math.pi * w * r0
    # first touch: LIGGGHTS' initialisation of the history
    virgin = h["tn_virgin"] != 1
    force_old = np.where(virgin, -(8.0 / 9.0) * fc0, h["tn_force_old"])
    delta_old = np.where(virgin, 0.0, h["tn_delta_old"])
    force_max = np.where(virgin, force_old, h["tn_force_max"])
    delta_max = np.where(virgin, 0.0, h["tn_delta_max"])
    adhesion = np.where(virgin, 0.0, h["tn_adhesion"])
    det_delta = np.where(virgin, 0.0, h["tn_detach_delta"])
    detaching = np.where(virgin, 0.0, h["tn_detaching"])
    det_force = np.where(virgin, -(5.0 / 9.0) * fc0, h["tn_detach_force"])
    yielded = np.where(virgin, 0.0, h["tn_yielded"])
    # a detached contact waits at zero force until the overlap is back at its detaching point
    waiting = (detaching == 1) & (d < det_delta)
    back = (detaching == 1) & (d >= det_delta)
    detaching = np.where(back, 0.0, detaching)
    delta_old = np.where(back, det_delta, delta_old)
    force_old = np.where(back, det_force, force_old)
    dn = d - delta_old
    loading = d >= delta_max
    delta_max = np.where(loading & ~waiting, d, delta_max)
    # loading: plastic once yielded (or from the start), else elastic
    fl = _fl(force_old, fc0, 0)
    a = _a(fl, e, r0, d, w)
    yielded = np.where(loading & ~waiting & (yielded == 0) & (a >= a_y), 1.0, yielded)
    plastic = pfs | (yielded == 1)
    df_plastic = _plastic_df(a_y, e, fl, fc0, p_y, r0) * dn
    f_el, df_el = _branch2(force_old, fc0, adhesion, e, r0, d, dn, w)
    # unloading after yield: the enlarged radius and its pull-off force
    fl_max = _fl(force_max, fc0, 0)
    r_p = r0 * fl_max / (force_max + np.sqrt(4.0 * fc0 * fl_max))
    fc_p = 1.5 * math.pi * w * r_p
    f_un, df_un = _branch2(force_old, fc_p, adhesion, e, r_p, d, dn, w)
    use_p = ~loading & (yielded == 1)
    f = np.where(loading, np.where(plastic, force_old + df_plastic, f_el),
                 np.where(use_p, f_un, f_el))  # fmt: skip
    df = np.where(loading, np.where(plastic, df_plastic, df_el), np.where(use_p, df_un, df_el))
    r = np.where(use_p, r_p, r0)
    fc = np.where(use_p, fc_p, fc0)
    # no cohesion: the contact lets go where the force would turn negative
    let_go = (w == 0) & (f < 0)
    f = np.where(let_go, 0.0, f)
    detaching = np.where(let_go, 1.0, detaching)
    det_delta = np.where(let_go, d, det_delta)
    det_force = np.where(let_go, 0.0, det_force)
    # below -f_c: the other branch of the JKR curve
    flip = f < -fc
    adhesion = np.where(flip, 1.0 - adhesion, adhesion)
    f_flip, df_flip = _branch2(force_old, fc, adhesion, e, r, d, dn, w)
    f, df = np.where(flip, f_flip, f), np.where(flip, df_flip, df)
    # adhesive detachment: wait at zero force, reload from the same point later
    detach = (adhesion == 1) & (f + 3.0 * df >= -(5.0 / 9.0) * fc)
    f = np.where(detach, 0.0, f)
    detaching = np.where(detach, 1.0, detaching)
    det_delta = np.where(detach, delta_old, det_delta)
    det_force = np.where(detach, force_old, det_force)
    f = np.where(waiting, 0.0, f)
    force_max = np.maximum(f, force_max)
    new = {"tn_virgin": np.ones(n), "tn_delta_old": d, "tn_delta_max": delta_max,
           "tn_force_old": f, "tn_force_max": force_max, "tn_adhesion": adhesion,
           "tn_detach_delta": det_delta, "tn_detaching": detaching,
           "tn_detach_force": det_force, "tn_yielded": yielded}  # fmt: skip
    # apart: LIGGGHTS' surfacesClose clears the history
    for key, value in new.items():
        ctx["hist"][key] = np.where(touch, value, 0.0)
    fn = np.where(touch, f, 0.0)
    ctx["touch"] = touch
    ctx["fn"] = ctx["f_el"] = fn
    sqrtval = np.sqrt(r0 * np.where(touch, d, 0.0))
    ctx["k_n"] = 4.0 / 3.0 * e * sqrtval
    ctx["k_t"] = 8.0 * c["G_eff"] * sqrtval
    # LIGGGHTS' thornton_ning: gammat = 2 sqrt(5/6) betaeff sqrt(k_t m*) (betaeff < 0)
    ctx["gamma_t"] = 2.0 * _kernels._SQRT_5_6 * c["beta"] * np.sqrt(ctx["k_t"] * c["m_eff"])


# the kernel's normal-law table: this model's stage and its history (all floats)
_kernels._NORMAL.setdefault(ThorntonNingLIGGGHTS.name, _stage)
_kernels._NORMAL_HISTORY.setdefault(ThorntonNingLIGGGHTS.name, _KEYS)
