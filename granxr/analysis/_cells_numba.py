"""Compiled (numba) cell-list kernels; imported only when first used.

Same results as the plain numpy oracle in :mod:`granxr.analysis._cells`. Kept
in a module of their own so the JIT cache (``cache=True``) is reused across
processes.
"""

import numba
import numpy as np


@numba.njit(cache=True, nogil=True, inline="always")
def scan_cell(
    c,
    points,
    radii,
    order,
    start,
    ncell,
    periodic,
    vectors,
    cut2,
    stencil,
    k,
    limit,
    out_i,
    out_j,
    out_dr,
):
    # pairs of cell c with its half stencil, written from slot k while k < limit
    nx, ny, nz = ncell[0], ncell[1], ncell[2]
    p0, p1 = start[c], start[c + 1]
    cx = c // (ny * nz)
    cy = (c // nz) % ny
    cz = c % nz
    for s in range(stencil.shape[0]):
        tx, ty, tz = cx + stencil[s, 0], cy + stencil[s, 1], cz + stencil[s, 2]
        sx = 0
        sy = 0
        sz = 0
        if periodic[0]:
            sx = tx // nx
            tx -= sx * nx
        elif tx < 0 or tx >= nx:
            continue
        if periodic[1]:
            sy = ty // ny
            ty -= sy * ny
        elif ty < 0 or ty >= ny:
            continue
        if periodic[2]:
            sz = tz // nz
            tz -= sz * nz
        elif tz < 0 or tz >= nz:
            continue
        t = (tx * ny + ty) * nz + tz
        q0, q1 = start[t], start[t + 1]
        if q0 == q1:
            continue
        ix = sx * vectors[0, 0] + sy * vectors[1, 0] + sz * vectors[2, 0]
        iy = sx * vectors[0, 1] + sy * vectors[1, 1] + sz * vectors[2, 1]
        iz = sx * vectors[0, 2] + sy * vectors[1, 2] + sz * vectors[2, 2]
        same = stencil[s, 0] == 0 and stencil[s, 1] == 0 and stencil[s, 2] == 0
        for a in range(p0, p1):
            ax = points[a, 0] - ix
            ay = points[a, 1] - iy
            az = points[a, 2] - iz
            b_first = a + 1 if same else q0
            for b in range(b_first, q1):
                dx = points[b, 0] - ax
                dy = points[b, 1] - ay
                dz = points[b, 2] - az
                d2 = dx * dx + dy * dy + dz * dz
                if d2 < cut2 and (radii.shape[0] == 0 or d2 < (radii[a] + radii[b]) ** 2):
                    if k < limit:
                        i = order[a]
                        j = order[b]
                        sign = 1.0
                        if i > j:
                            i, j, sign = j, i, -1.0
                        out_i[k] = i
                        out_j[k] = j
                        out_dr[k, 0] = sign * dx
                        out_dr[k, 1] = sign * dy
                        out_dr[k, 2] = sign * dz
                    k += 1
    return k


@numba.njit(cache=True, nogil=True, parallel=True)
def pair_kernel(points, radii, order, start, ncell, periodic, vectors, cut2, stencil, bounds, cap):
    # one pass; chunk ch (cells bounds[ch]:bounds[ch + 1]) writes into its own slice
    # [ch*cap, (ch+1)*cap); the chunks run side by side (prange)
    nchunks = bounds.shape[0] - 1
    out_i = np.empty(nchunks * cap, dtype=np.int64)
    out_j = np.empty(nchunks * cap, dtype=np.int64)
    out_dr = np.empty((nchunks * cap, 3), dtype=np.float64)
    used = np.zeros(nchunks, dtype=np.int64)
    for ch in numba.prange(nchunks):
        k = ch * cap
        limit = k + cap
        for c in range(bounds[ch], bounds[ch + 1]):
            if start[c + 1] > start[c]:
                k = scan_cell(
                    c,
                    points,
                    radii,
                    order,
                    start,
                    ncell,
                    periodic,
                    vectors,
                    cut2,
                    stencil,
                    k,
                    limit,
                    out_i,
                    out_j,
                    out_dr,
                )
        used[ch] = k - ch * cap
    return out_i, out_j, out_dr, used


@numba.njit(cache=True, nogil=True)
def bin_points(frac, lo, span, ncell, origin, vectors):
    # counting sort of points by cell; returns order, cell starts, wrapped sorted points
    n = frac.shape[0]
    nx, ny, nz = ncell[0], ncell[1], ncell[2]
    cell = np.empty(n, dtype=np.int64)
    start = np.zeros(nx * ny * nz + 1, dtype=np.int64)
    for p in range(n):
        idx = np.empty(3, dtype=np.int64)
        for d in range(3):
            v = int(np.floor((frac[p, d] - lo[d]) / span[d] * ncell[d]))
            idx[d] = min(max(v, 0), ncell[d] - 1)
        cell[p] = (idx[0] * ny + idx[1]) * nz + idx[2]
        start[cell[p] + 1] += 1
    for c in range(nx * ny * nz):
        start[c + 1] += start[c]
    slot = start[:-1].copy()
    order = np.empty(n, dtype=np.int64)
    wrapped = np.empty((n, 3), dtype=np.float64)
    for p in range(n):
        q = slot[cell[p]]
        slot[cell[p]] += 1
        order[q] = p
        for d in range(3):
            wrapped[q, d] = (
                origin[d]
                + frac[p, 0] * vectors[0, d]
                + frac[p, 1] * vectors[1, d]
                + frac[p, 2] * vectors[2, d]
            )
    return order, start, wrapped


@numba.njit(cache=True, nogil=True, parallel=True)
def gather_sorted(i, j, dr, used, cap, n, sort):
    # compact the chunk slices; optionally order by (i, j): a stable counting sort
    # on i, then an insertion sort on j inside each (short) run of equal i. Each
    # chunk counts and places its own pairs (chunk by chunk inside a run, as one
    # pass over the slices in order would), the runs are sorted and the output
    # rows written independently: all side by side (prange), the same bits for
    # any number of threads.
    nch = len(used)
    offsets = np.zeros(nch + 1, dtype=np.int64)
    for ch in range(nch):
        offsets[ch + 1] = offsets[ch] + used[ch]
    total = offsets[nch]
    src = np.empty(total, dtype=np.int64)
    if not sort:
        for ch in numba.prange(nch):
            for q in range(used[ch]):
                src[offsets[ch] + q] = ch * cap + q
    else:
        hist = np.zeros((nch, n), dtype=np.int64)
        for ch in numba.prange(nch):
            for k in range(ch * cap, ch * cap + used[ch]):
                hist[ch, i[k]] += 1
        counts = np.empty(n + 1, dtype=np.int64)  # counts[v]: first slot of the run of i == v
        slot = np.empty((nch, n), dtype=np.int64)  # next slot of chunk ch in that run
        running = 0
        for v in range(n):
            counts[v] = running
            for ch in range(nch):
                slot[ch, v] = running
                running += hist[ch, v]
        counts[n] = running
        for ch in numba.prange(nch):
            for k in range(ch * cap, ch * cap + used[ch]):
                src[slot[ch, i[k]]] = k
                slot[ch, i[k]] += 1
        perm = src
        for v in numba.prange(n):
            for p in range(counts[v] + 1, counts[v + 1]):
                item = perm[p]
                q = p - 1
                while q >= counts[v] and j[perm[q]] > j[item]:
                    perm[q + 1] = perm[q]
                    q -= 1
                perm[q + 1] = item
    oi = np.empty(total, dtype=np.int64)
    oj = np.empty(total, dtype=np.int64)
    odr = np.empty((total, 3), dtype=np.float64)
    dist = np.empty(total, dtype=np.float64)
    for m in numba.prange(total):
        k = src[m]
        oi[m] = i[k]
        oj[m] = j[k]
        odr[m, 0] = dr[k, 0]
        odr[m, 1] = dr[k, 1]
        odr[m, 2] = dr[k, 2]
        dist[m] = np.sqrt(dr[k, 0] ** 2 + dr[k, 1] ** 2 + dr[k, 2] ** 2)
    return oi, oj, dist, odr
