"""LIGGGHTS 3.8's ``hertz/stiffness`` normal model: Hertz with the stiffness given directly.

``F_n = kn sqrt(R* delta) delta + m* gamman sqrt(R* delta) d(delta)/dt`` with ``kn``,
``gamman`` the ``fix property/global`` values of that name (``kt``, ``gammat`` scale the
same way for the tangential spring and dashpot). ``hooke/stiffness`` needs no class of its
own: it is :class:`~granxr.simulation.contact.models.Hooke` with ``k_n=kn``,
``gamma_n=m* gamman`` (``tests/test_sim_models.py`` checks both against LIGGGHTS).

Examples
--------
>>> import numpy as np
>>> m = HertzStiffnessLIGGGHTS(radius=1e-3, kn=1e9, kt=8e8, gamman=0.0, gammat=0.0,
...                            tangential=None)
>>> f = float(m.kernel().normal_force(np.array([1e-5]), np.zeros(1), {})[0][0])
>>> round(f, 12)  # kn sqrt(R* delta) delta
0.707106781187
"""

from __future__ import annotations

import numpy as np

from granxr.errors import ContactModelError
from granxr.simulation.contact import _physics as phys
from granxr.simulation.contact import kernels as _kernels
from granxr.simulation.contact.models import ContactModel

__all__ = ["HertzStiffnessLIGGGHTS"]


class HertzStiffnessLIGGGHTS(ContactModel):
    """``model hertz/stiffness``: ``kn``, ``kt`` (Pa) and ``gamman``, ``gammat`` (s-1 m-1),
    each multiplied by ``sqrt(R* delta)`` (and the dashpots by ``m*``), as LIGGGHTS does.

    Examples
    --------
    >>> HertzStiffnessLIGGGHTS(kn=1e9, kt=8e8, gamman=1e5, gammat=1e5).constants()["kn"]
    array(1.e+09)
    """

    name = "hertz_stiffness_liggghts"

    def _extra_defaults(self):
        return {"kn": 1e9, "kt": 8e8, "gamman": 0.0, "gammat": 0.0}

    def constants(self, *, wall=False):
        c = self.effective(wall=wall)
        x = {k: np.asarray(v, dtype=float) for k, v in self.extra.items()}
        if not all(np.all(np.isfinite(v)) for v in x.values()):
            raise ContactModelError(f"kn, kt, gamman, gammat must be finite, got {x!r}")
        if np.any(x["kn"] <= 0) or np.any(x["kt"] <= 0):
            raise ContactModelError("kn and kt must be > 0")
        if np.any(x["gamman"] < 0) or np.any(x["gammat"] < 0):
            raise ContactModelError("gamman and gammat must be >= 0")
        c.update(x)
        return c

    def contact_time(self, v0, *, wall=False):
        # undamped Hertz time with k = 4/3 E* sqrt(R*) replaced by kn sqrt(R*)
        c = self.constants(wall=wall)
        e_equiv = 0.75 * c["kn"]
        return phys.hertz_contact_time(e_equiv, c["R_eff"], c["m_eff"], np.asarray(v0))


def _stage(ctx, c):
    d = ctx["delta"]
    touch = d > 0.0
    poly = np.sqrt(c["R_eff"] * np.where(touch, d, 0.0))
    k_n = poly * c["kn"]
    gamma_n = poly * c["m_eff"] * c["gamman"]
    ctx["touch"] = touch
    ctx["f_el"] = k_n * d
    ctx["fn"] = np.where(touch, gamma_n * ctx["delta_dot"] + ctx["f_el"], 0.0)
    ctx["k_n"], ctx["k_t"] = k_n, poly * c["kt"]
    ctx["gamma_t"] = poly * c["m_eff"] * c["gammat"]


_kernels._NORMAL.setdefault(HertzStiffnessLIGGGHTS.name, _stage)
