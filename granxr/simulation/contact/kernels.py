"""Vectorised contact force kernels, composed once per combination of sub-models.

A :class:`ContactKernel` is a fixed list of stages (normal law, then only the cohesion,
limitForce, tangential and rolling stages the model uses), each a numpy function over arrays of
contacts. Nothing is decided per contact: a scene without rolling friction never evaluates it.

Conventions (LIGGGHTS ``pair gran``): ``normal`` is the unit vector from body j to body i,
``v_rel = v_i - v_j``, the returned force acts on i (j gets its opposite), overlap
``delta > 0`` means touching, and ``delta_dot = -v_rel . normal`` is the approach rate.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from granxr.errors import ContactModelError
from granxr.simulation.contact.normal_laws import (
    _NORMAL,
    _NORMAL_HISTORY,
    _SQRT_5_6,  # noqa: F401  (re-exported: the LIGGGHTS-variant modules use it)
    _thornton_ning_adhesive,
    jkr_contact_radius,
    jkr_force,
)

__all__ = ["ContactKernel", "KernelOutput", "jkr_contact_radius", "jkr_force"]


@dataclass
class KernelOutput:
    """Forces on body i, torques on i and j, normal force, new history and history rates."""

    force: np.ndarray  # (n, 3)
    torque_i: np.ndarray | None  # (n, 3) or None without tangential/rolling
    torque_j: np.ndarray | None
    normal_force: np.ndarray  # (n,) signed, > 0 repulsive (including cohesion)
    touching: np.ndarray  # (n,) bool
    history: dict[str, np.ndarray]
    rates: dict[str, np.ndarray]  # d(history)/dt, for integrators that carry history as state


class ContactKernel:
    """One specialised force kernel; built by :meth:`ContactModel.kernel`.

    Parameters
    ----------
    normal : {"hooke", "hertz", "kuwabara_kono", "thornton_ning", "jkr"}
    constants : dict
        Effective constants (floats, or arrays of one value per contact).
    wall : bool
        Particle-wall contact (body j does not move or rotate).
    limit_force, tangential, rolling, cohesion, tangential_damping
        The sub-models, as in :class:`~granxr.simulation.contact.models.ContactModel`.
    backend : {"numpy", "numba"}
        "numba" runs one fused compiled loop (Hooke/Hertz, limitForce, tangential history
        only); numpy stays the reference.

    Examples
    --------
    >>> import numpy as np
    >>> from granxr.simulation.contact import Hooke
    >>> k = Hooke(k_n=1000.0, gamma_n=0.0, tangential=None).kernel()
    >>> out = k.normal_force(np.array([1e-4, -1e-4]), np.zeros(2), {})
    >>> out[0].tolist()
    [0.1, 0.0]
    """

    def __init__(
        self,
        *,
        normal,
        constants,
        wall=False,
        limit_force=False,
        tangential=None,
        rolling=None,
        cohesion=None,
        tangential_damping=True,
        backend="numpy",
    ):
        self.constants = dict(constants)
        self.wall = bool(wall)
        self.normal = normal
        self.limit_force = limit_force
        self.tangential = tangential
        self.rolling = rolling
        self.cohesion = cohesion
        self.tangential_damping = tangential_damping
        self._normal_stage = _NORMAL[normal]
        self.adhesive = normal == "thornton_ning" and bool(self.constants.get("adhesive"))
        if self.adhesive:  # Thornton & Ning 1998, chosen here once for the whole scene
            self._normal_stage = _thornton_ning_adhesive
        stages = []
        if cohesion:
            stages.append(
                _sjkr_pair
                if cohesion == "sjkr" and not wall
                else _sjkr_wall
                if cohesion == "sjkr"
                else _sjkr2_pair
                if not wall
                else _sjkr2_wall
            )
        self._scalar_stages = ([_limit_force] if limit_force else []) + stages
        self._vector_stages = []
        if tangential:
            self._vector_stages.append(
                _tangential_history if tangential == "history" else _tangential_capped
            )
        if rolling:
            self._vector_stages.append(_ROLLING[rolling])
        self.features = tuple(
            [normal]
            + (["adhesion"] if self.adhesive else [])
            + (["limit_force"] if limit_force else [])
            + ([cohesion] if cohesion else [])
            + ([tangential] if tangential else [])
            + ([rolling] if rolling else [])
        )
        if backend not in ("numpy", "numba"):
            raise ContactModelError(f"unknown backend {backend!r}; valid: 'numpy', 'numba'")
        if backend == "numba" and not (
            normal in ("hooke", "hertz")
            and tangential == "history"
            and not rolling
            and not cohesion
        ):
            raise ContactModelError(
                "the numba backend covers hooke/hertz + limitForce + tangential history; "
                f"use backend='numpy' for {'+'.join(self.features)}"
            )
        self.backend = backend

    def __repr__(self):
        return f"ContactKernel({'+'.join(self.features)}, wall={self.wall})"

    def subset(self, index) -> ContactKernel:
        """The same kernel for a subset of the contacts (per-contact constants are indexed)."""
        new = object.__new__(ContactKernel)
        new.__dict__.update(self.__dict__)
        new.constants = {
            k: (v[index] if isinstance(v, np.ndarray) and v.ndim else v)
            for k, v in self.constants.items()
        }
        return new

    def history_keys(self) -> tuple[str, ...]:
        keys = list(_NORMAL_HISTORY.get(self.normal, ()))
        if self.adhesive:
            keys.append("formed")
        if self.tangential:
            keys.append("xi")
        if self.rolling in ("epsd", "epsd2"):
            keys.append("m_roll")
        return tuple(keys)

    def new_history(self, n: int) -> dict[str, np.ndarray]:
        """Zeroed history arrays for ``n`` contacts."""
        hist = {}
        for key in self.history_keys():
            if key in ("xi", "m_roll"):
                hist[key] = np.zeros((n, 3))
            elif key == "formed":
                hist[key] = np.zeros(n, dtype=bool)
            else:
                hist[key] = np.zeros(n)
        return hist

    # ------------------------------------------------------------------ evaluation
    def normal_force(self, delta, delta_dot, history):
        """Normal force only (normal law, limitForce, cohesion): (F_n, touching, ctx)."""
        ctx = {"delta": delta, "delta_dot": delta_dot, "hist_in": history, "hist": {}}
        self._normal_stage(ctx, self.constants)
        if not self.tangential_damping and "gamma_t" in ctx:  # LIGGGHTS tangential_damping off
            ctx["gamma_t"] = 0.0 * ctx["gamma_t"]
        ctx["fn_raw"] = ctx["fn"]
        for stage in self._scalar_stages:
            stage(ctx, self.constants)
        touch = ctx["touch"]
        return np.where(touch, ctx["fn"] + ctx.get("f_coh", 0.0), 0.0), touch, ctx

    def __call__(self, delta, normal, v_rel, omega_i, omega_j, history, dt) -> KernelOutput:
        """Evaluate the kernel for ``n`` contacts.

        ``delta`` (n,), ``normal`` (n, 3), ``v_rel`` (n, 3), ``omega_i``/``omega_j`` (n, 3) (or
        None without tangential or rolling), ``history`` from :meth:`new_history` or a
        previous call, ``dt`` the history increment time (0 for rate-based integrators).
        """
        if self.backend == "numba":
            from granxr.simulation.contact import _numba_kernels

            return _numba_kernels.run(self, delta, normal, v_rel, omega_i, omega_j, history, dt)
        vn = np.einsum("ij,ij->i", v_rel, normal)
        fn, touch, ctx = self.normal_force(delta, -vn, history)
        ctx.update(
            normal=normal,
            v_rel=v_rel,
            vn=vn,
            omega_i=omega_i,
            omega_j=omega_j,
            dt=dt,
            fn_total=fn,
            rates={},
        )
        ctx["force"] = fn[:, None] * normal
        ctx["torque_i"] = ctx["torque_j"] = None
        for stage in self._vector_stages:
            stage(ctx, self.constants, self.wall)
        return KernelOutput(
            ctx["force"], ctx["torque_i"], ctx["torque_j"], fn, touch, ctx["hist"], ctx["rates"]
        )


# ----------------------------------------------------------------- limitForce, cohesion
def _limit_force(ctx, c):
    ctx["fn"] = np.maximum(ctx["fn"], 0.0)


def _sjkr_pair(ctx, c):
    # exact lens-circle area of the two spheres' intersection (LIGGGHTS cohesion sjkr)
    ri, rj = c["R_i"], c["R_j"]
    r = ri + rj - ctx["delta"]
    area = math.pi / 4.0 * (ri + rj - r) * (r + ri - rj) * (r - ri + rj) * (r + ri + rj) / (r * r)
    ctx["f_coh"] = -c["cohesion"] * area * ctx["touch"]


def _sjkr_wall(ctx, c):
    r = c["R_i"] - ctx["delta"]
    ctx["f_coh"] = -c["cohesion"] * math.pi * (c["R_i"] ** 2 - r * r) * ctx["touch"]


def _sjkr2_pair(ctx, c):
    ctx["f_coh"] = -c["cohesion"] * 2.0 * math.pi * ctx["delta"] * 2.0 * c["R_eff"] * ctx["touch"]


def _sjkr2_wall(ctx, c):
    ctx["f_coh"] = -c["cohesion"] * 2.0 * math.pi * c["R_i"] * ctx["delta"] * ctx["touch"]


# ------------------------------------------------------------------------ tangential
def _cross(a, b):
    return np.stack(
        (
            a[:, 1] * b[:, 2] - a[:, 2] * b[:, 1],
            a[:, 2] * b[:, 0] - a[:, 0] * b[:, 2],
            a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0],
        ),
        axis=1,
    )


def _dot(a, b):
    return np.einsum("ij,ij->i", a, b)


def _lever_arms(ctx, c, wall):
    d = ctx["delta"]
    if wall:
        return c["R_i"] - 0.5 * d, None  # LIGGGHTS: radius - delta/2, walls too
    return c["R_i"] - 0.5 * d, c["R_j"] - 0.5 * d


def _slip_velocity(ctx, c, wall):
    """Tangential velocity of i's contact point relative to j's."""
    n, v = ctx["normal"], ctx["v_rel"]
    vt = v - ctx["vn"][:, None] * n
    cr_i, cr_j = _lever_arms(ctx, c, wall)
    wr = cr_i[:, None] * ctx["omega_i"] if np.ndim(cr_i) else cr_i * ctx["omega_i"]
    if not wall:
        wr = wr + (cr_j[:, None] if np.ndim(cr_j) else cr_j) * ctx["omega_j"]
    return vt - _cross(wr, n), cr_i, cr_j


def _history_spring(ctx, c, wall):
    n, touch = ctx["normal"], ctx["touch"]
    v_slip, cr_i, cr_j = _slip_velocity(ctx, c, wall)
    xi = ctx["hist_in"].get("xi")
    xi = np.zeros_like(n) if xi is None else xi
    xi = xi + v_slip * ctx["dt"]
    xi = xi - _dot(xi, n)[:, None] * n  # projection only, as LIGGGHTS (no rotation)
    xi = xi * touch[:, None]
    k_t = _col(ctx["k_t"])
    f_spring = -k_t * xi
    f_cap = c["friction"] * np.abs(ctx["fn"])  # mu |F_n| of the normal model (with limitForce)
    return v_slip, xi, f_spring, f_cap, k_t, cr_i, cr_j


def _finish_tangential(ctx, c, wall, f_t, xi, v_slip, cr_i, cr_j):
    touch = ctx["touch"][:, None]
    f_t = f_t * touch
    ctx["hist"]["xi"] = xi
    ctx["rates"]["xi"] = v_slip * touch
    ctx["force"] = ctx["force"] + f_t
    n = ctx["normal"]
    nxf = _cross(n, f_t)
    ctx["torque_i"] = -_col(cr_i) * nxf
    ctx["torque_j"] = np.zeros_like(nxf) if wall else -_col(cr_j) * nxf


def _tangential_history(ctx, c, wall):
    """LIGGGHTS tangential history: cap on the spring only, dashpot added uncapped."""
    v_slip, xi, f_spring, f_cap, k_t, cr_i, cr_j = _history_spring(ctx, c, wall)
    mag = np.sqrt(_dot(f_spring, f_spring))
    slide = mag > f_cap
    scale = np.where(slide, f_cap / np.where(slide, mag, 1.0), 1.0)[:, None]
    gamma_t = _col(ctx["gamma_t"])
    f_t = np.where(slide[:, None], f_spring * scale, f_spring - gamma_t * v_slip)
    xi = np.where(slide[:, None], -f_t / np.where(k_t > 0, k_t, 1.0), xi)
    _finish_tangential(ctx, c, wall, f_t, xi, v_slip, cr_i, cr_j)


def _tangential_capped(ctx, c, wall):
    """History spring with the total (spring + dashpot) force capped at mu |F_n|."""
    v_slip, xi, f_spring, f_cap, k_t, cr_i, cr_j = _history_spring(ctx, c, wall)
    mag_s = np.sqrt(_dot(f_spring, f_spring))
    slide = mag_s > f_cap
    gamma_t = _col(ctx["gamma_t"])
    f_t = np.where(
        slide[:, None],
        f_spring * (f_cap / np.where(slide, mag_s, 1.0))[:, None],
        f_spring - gamma_t * v_slip,
    )
    mag = np.sqrt(_dot(f_t, f_t))
    over = mag > f_cap
    f_t = f_t * np.where(over, f_cap / np.where(over, mag, 1.0), 1.0)[:, None]
    xi = np.where(slide[:, None], -f_t / np.where(k_t > 0, k_t, 1.0), xi)
    _finish_tangential(ctx, c, wall, f_t, xi, v_slip, cr_i, cr_j)


# -------------------------------------------------------------------------- rolling
def _rolling_omega(ctx, c, wall):
    n = ctx["normal"]
    if wall:  # LIGGGHTS hands walls cr/r * omega_i (cr = R - delta/2, r = R - delta)
        d = ctx["delta"]
        w = ctx["omega_i"] * _col((c["R_i"] - 0.5 * d) / (c["R_i"] - d))
    else:
        w = ctx["omega_i"] - ctx["omega_j"]
    return w - _dot(w, n)[:, None] * n  # torsional part removed


def _add_rolling_torque(ctx, wall, m_r):
    ti = ctx["torque_i"]
    ctx["torque_i"] = m_r if ti is None else ti + m_r
    if ctx["torque_j"] is None:
        ctx["torque_j"] = np.zeros_like(m_r) if wall else -m_r
    elif not wall:
        ctx["torque_j"] = ctx["torque_j"] - m_r


def _rolling_cdt(ctx, c, wall):
    w = _rolling_omega(ctx, c, wall)
    mag = np.sqrt(_dot(w, w))
    unit = w / np.where(mag > 0, mag, 1.0)[:, None]
    m_r = -_col(c["rolling_friction"] * c["R_eff"] * ctx["f_el"] * ctx["touch"]) * unit
    _add_rolling_torque(ctx, wall, m_r)


def _rolling_epsd_common(ctx, c, wall, k_r, damped):
    n, touch = ctx["normal"], ctx["touch"]
    w = _rolling_omega(ctx, c, wall)
    m_s = ctx["hist_in"].get("m_roll")
    m_s = np.zeros_like(n) if m_s is None else m_s
    k_r = _col(k_r)
    m_s = (m_s - k_r * w * ctx["dt"]) * touch[:, None]  # not projected, as LIGGGHTS
    m_cap = c["rolling_friction"] * c["R_eff"] * np.abs(ctx["fn"])
    mag = np.sqrt(_dot(m_s, m_s))
    capped = mag > m_cap
    m_s = m_s * np.where(capped, m_cap / np.where(capped, mag, 1.0), 1.0)[:, None]
    m_r = m_s
    if damped:
        if wall:
            i_r = 1.4 * c["m_i"] * c["R_i"] ** 2
        else:
            a, b = c["m_i"] * c["R_i"] ** 2, c["m_j"] * c["R_j"] ** 2
            i_r = 1.4 * a * b / (a + b)
        m_damp = -_col(c["rolling_damping"] * 2.0 * np.sqrt(i_r * k_r[:, 0])) * w
        m_r = np.where(capped[:, None], m_s, m_s + m_damp)
    m_r = m_r * touch[:, None]
    ctx["hist"]["m_roll"] = m_s
    ctx["rates"]["m_roll"] = -k_r * w * touch[:, None]
    _add_rolling_torque(ctx, wall, m_r)


def _rolling_epsd(ctx, c, wall):
    k_r = 2.25 * ctx["k_n"] * c["rolling_friction"] ** 2 * c["R_eff"] ** 2
    _rolling_epsd_common(ctx, c, wall, k_r * np.ones_like(ctx["delta"]), damped=True)


def _rolling_epsd2(ctx, c, wall):
    k_r = ctx["k_t"] * c["R_eff"] ** 2
    _rolling_epsd_common(ctx, c, wall, k_r * np.ones_like(ctx["delta"]), damped=False)


_ROLLING = {"cdt": _rolling_cdt, "epsd": _rolling_epsd, "epsd2": _rolling_epsd2}


def _col(x: Any) -> Any:
    """Per-contact values as a column for (n, 3) arithmetic; scalars pass through."""
    return x[:, None] if isinstance(x, np.ndarray) and x.ndim == 1 else x
