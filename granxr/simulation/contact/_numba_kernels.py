"""Fused numba kernels for the common scene: Hooke/Hertz normal, limitForce, tangential history.

The numpy stages in :mod:`~granxr.simulation.contact.kernels` stay the reference (tests compare
both). Each combination of (law, limitForce, wall) is compiled once, with the flags as
compile-time constants, so the loop body contains only the physics the scene uses, and kept in
numba's on-disk cache (filled after an install by ``granxr compile-kernels``:
:func:`compile_kernels`).
Imported only when ``ContactKernel(..., backend="numba")`` is asked for.
"""

from __future__ import annotations

import itertools
import math
from functools import cache

import numba
import numpy as np

from granxr._numba_cache import cache_counts, outcome

_SQRT_5_6 = 0.91287092917527685576161630466800355658790782499663875

HOOKE, HERTZ = 0, 1


@cache
def compiled(law: int, limit_force: bool, wall: bool, tangential_damping: bool):
    """The fused kernel for one combination (compiled on first use, cached).

    On disk too: numba keys a closure's cache entry on the values it closes over, so each
    combination has its own entry.
    """

    @numba.njit(cache=True, fastmath=False)
    def kernel(
        delta,
        normal,
        v_rel,
        w_i,
        w_j,
        xi_in,
        dt,
        c1,
        c2,
        c3,
        c4,
        mu,
        r_i,
        r_j,
        m_eff,
        force,
        torque_i,
        torque_j,
        fn_out,
        touch_out,
        xi_out,
        slip_out,
    ):
        n = delta.shape[0]
        for k in range(n):
            d = delta[k]
            nx, ny, nz = normal[k, 0], normal[k, 1], normal[k, 2]
            vx, vy, vz = v_rel[k, 0], v_rel[k, 1], v_rel[k, 2]
            vn = vx * nx + vy * ny + vz * nz
            if d <= 0.0:
                touch_out[k] = False
                fn_out[k] = 0.0
                for a in range(3):
                    force[k, a] = 0.0
                    torque_i[k, a] = 0.0
                    torque_j[k, a] = 0.0
                    xi_out[k, a] = 0.0
                    slip_out[k, a] = 0.0
                continue
            touch_out[k] = True
            if law == HOOKE:  # c1 = k_n, c2 = gamma_n, c3 = k_t, c4 = gamma_t
                fn = c1[k] * d - c2[k] * vn
                k_t = c3[k]
                gamma_t = c4[k]
            else:  # c1 = E*, c2 = G*, c3 = R*, c4 = beta
                sqrtval = math.sqrt(c3[k] * d)
                s_n = 2.0 * c1[k] * sqrtval
                s_t = 8.0 * c2[k] * sqrtval
                k_n = 4.0 / 3.0 * c1[k] * sqrtval
                gamma_n = -2.0 * _SQRT_5_6 * c4[k] * math.sqrt(s_n * m_eff[k])
                fn = -gamma_n * vn + k_n * d
                k_t = s_t
                gamma_t = -2.0 * _SQRT_5_6 * c4[k] * math.sqrt(s_t * m_eff[k])
            if not tangential_damping:
                gamma_t = 0.0
            if limit_force and fn < 0.0:
                fn = 0.0
            fn_out[k] = fn
            # contact-point slip of i relative to j: vt - (cr_i w_i + cr_j w_j) x n
            if wall:
                cri = r_i[k] - 0.5 * d  # LIGGGHTS: radius - delta/2, walls too
                wrx, wry, wrz = cri * w_i[k, 0], cri * w_i[k, 1], cri * w_i[k, 2]
                crj = 0.0
            else:
                cri = r_i[k] - 0.5 * d
                crj = r_j[k] - 0.5 * d
                wrx = cri * w_i[k, 0] + crj * w_j[k, 0]
                wry = cri * w_i[k, 1] + crj * w_j[k, 1]
                wrz = cri * w_i[k, 2] + crj * w_j[k, 2]
            sx = vx - vn * nx - (wry * nz - wrz * ny)
            sy = vy - vn * ny - (wrz * nx - wrx * nz)
            sz = vz - vn * nz - (wrx * ny - wry * nx)
            xx = xi_in[k, 0] + sx * dt[k]
            xy = xi_in[k, 1] + sy * dt[k]
            xz = xi_in[k, 2] + sz * dt[k]
            p = xx * nx + xy * ny + xz * nz  # projection only, as LIGGGHTS
            xx -= p * nx
            xy -= p * ny
            xz -= p * nz
            fsx, fsy, fsz = -k_t * xx, -k_t * xy, -k_t * xz
            mag = math.sqrt(fsx * fsx + fsy * fsy + fsz * fsz)
            cap = mu[k] * abs(fn)
            if mag > cap:  # Coulomb cap on the spring only; no dashpot
                scale = cap / mag
                ftx, fty, ftz = fsx * scale, fsy * scale, fsz * scale
                inv = 1.0 / k_t if k_t > 0.0 else 1.0
                xx, xy, xz = -ftx * inv, -fty * inv, -ftz * inv
            else:
                ftx = fsx - gamma_t * sx
                fty = fsy - gamma_t * sy
                ftz = fsz - gamma_t * sz
            xi_out[k, 0], xi_out[k, 1], xi_out[k, 2] = xx, xy, xz
            slip_out[k, 0], slip_out[k, 1], slip_out[k, 2] = sx, sy, sz
            force[k, 0] = fn * nx + ftx
            force[k, 1] = fn * ny + fty
            force[k, 2] = fn * nz + ftz
            cx = ny * ftz - nz * fty  # n x F_t
            cy = nz * ftx - nx * ftz
            cz = nx * fty - ny * ftx
            torque_i[k, 0], torque_i[k, 1], torque_i[k, 2] = -cri * cx, -cri * cy, -cri * cz
            torque_j[k, 0], torque_j[k, 1], torque_j[k, 2] = -crj * cx, -crj * cy, -crj * cz

    return kernel


def run(kernel, delta, normal, v_rel, omega_i, omega_j, history, dt):
    """Evaluate a ContactKernel's fused numba version; returns the same KernelOutput."""
    from granxr.simulation.contact.kernels import KernelOutput

    n = delta.shape[0]
    c = kernel.constants

    def arr(x):
        return _f64(np.broadcast_to(np.asarray(x, dtype=float), (n,)))

    if kernel.normal == "hooke":
        law, c1, c2, c3, c4 = HOOKE, c["k_n"], c["gamma_n"], c["k_t"], c["gamma_t"]
    else:
        law, c1, c2, c3, c4 = HERTZ, c["E_eff"], c["G_eff"], c["R_eff"], c["beta"]
    fn = compiled(law, bool(kernel.limit_force), bool(kernel.wall), bool(kernel.tangential_damping))
    force = np.empty((n, 3))
    torque_i = np.empty((n, 3))
    torque_j = np.empty((n, 3))
    fn_out = np.empty(n)
    touch = np.empty(n, dtype=np.bool_)
    xi = np.empty((n, 3))
    slip = np.empty((n, 3))
    xi_in = history.get("xi")
    xi_in = np.zeros((n, 3)) if xi_in is None else _f64(xi_in)
    r_j = c["R_i"] if kernel.wall else c["R_j"]
    fn(
        _f64(delta),
        _f64(normal),
        _f64(v_rel),
        _f64(omega_i),
        _f64(omega_j),
        xi_in,
        arr(np.ravel(dt) if np.ndim(dt) else dt),
        arr(c1),
        arr(c2),
        arr(c3),
        arr(c4),
        arr(c["friction"]),
        arr(c["R_i"]),
        arr(r_j),
        arr(c["m_eff"]),
        force,
        torque_i,
        torque_j,
        fn_out,
        touch,
        xi,
        slip,
    )
    if kernel.wall:
        torque_j[:] = 0.0
    return KernelOutput(force, torque_i, torque_j, fn_out, touch, {"xi": xi}, {"xi": slip})


def _f64(x):
    """A C-contiguous, writable float64 array of ``x`` (a copy only when needed).

    One argument type per kernel input: a read-only array (a broadcast constant, a read-only
    view) would otherwise compile a second specialisation.
    """
    return np.require(np.asarray(x, dtype=np.float64), requirements=["C", "W"])


def compile_kernels() -> dict[str, str]:
    """Compile every fused contact kernel into numba's on-disk cache, or load it from it.

    Each of the 16 combinations of (Hooke or Hertz, limitForce, wall, tangential damping)
    gets the one specialisation :func:`run` calls, so a later process loads it instead of
    compiling it (about a second each). ``granxr compile-kernels`` calls this after an install.

    Returns
    -------
    dict
        ``"hertz+limit_force+wall+damping"``-style names (the flags that are on) to
        ``"compiled"`` (compiled now and written to the cache), ``"loaded"`` (read from the
        cache) or ``"in memory"`` (already used in this process).

    Examples
    --------
    >>> from granxr.simulation.contact import _numba_kernels
    >>> done = _numba_kernels.compile_kernels()
    >>> len(done), done["hertz+limit_force+damping"] in ("compiled", "loaded", "in memory")
    (16, True)
    """
    n = 2
    per_contact = np.ones(n)  # delta, dt, the constants: (n,)
    per_vector = np.zeros((n, 3))  # normal, velocities, history: (n, 3)
    done = {}
    for law, limit_force, wall, damping in itertools.product(
        (HOOKE, HERTZ), (False, True), (False, True), (False, True)
    ):
        fn = compiled(law, limit_force, wall, damping)
        before = cache_counts(fn)
        fn(
            per_contact,  # delta
            *[per_vector] * 5,  # normal, v_rel, w_i, w_j, xi_in
            *[per_contact] * 9,  # dt, c1, c2, c3, c4, mu, r_i, r_j, m_eff
            *[np.empty((n, 3)) for _ in range(3)],  # force, torque_i, torque_j
            np.empty(n),  # fn_out
            np.empty(n, dtype=np.bool_),  # touch_out
            np.empty((n, 3)),  # xi_out
            np.empty((n, 3)),  # slip_out
        )
        flags = [("hooke", "hertz")[law]] + [
            name
            for name, on in (("limit_force", limit_force), ("wall", wall), ("damping", damping))
            if on
        ]
        done["+".join(flags)] = outcome(fn, before)
    return done
