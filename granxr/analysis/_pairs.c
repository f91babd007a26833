/* The cell-list pair search kernels of granxr (loaded with ctypes by
 * granxr/analysis/_pairs_c.py).
 *
 * Plain C99 with no Python API but the empty module init at the end (so that setuptools can
 * build this file as the extension module granxr.analysis._pairs). Same results, bit for bit,
 * as the numpy oracle in granxr/analysis/_cells.py: the same arithmetic in the same order
 * (dx = points[b] - (points[a] - image), d2 = dx*dx + dy*dy + dz*dz, the radii test
 * d2 < (r_a + r_b)^2), which needs -ffp-contract=off (no fused multiply-adds) and no
 * -ffast-math.
 *
 * The callers (_pairs_c.py) check every array's dtype, shape and contiguity; these functions
 * never write outside the sizes they are given.
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h> /* first, as Python asks; used only by the module init at the end */

#include <math.h>
#include <stdint.h>
#include <string.h>

/* Fractional coordinates of n points: frac = (points - origin) @ inv, summed term by term as
 * the numpy oracle does (granxr/analysis/_cells.py, fractional): rel = p - origin, then
 * (rel_x * inv[0][d] + rel_y * inv[1][d]) + rel_z * inv[2][d]. Periodic dims are wrapped as
 * _layout wraps them (f - floor(f); a value that rounds to 1.0 becomes 0.0). lohi (6) gets
 * the minimum and the maximum of each dim, lohi[2d] and lohi[2d + 1]. */
void granxr_fractional(int64_t n, const double *points, const double *origin, const double *inv,
                       const uint8_t *periodic, double *frac, double *lohi) {
    for (int d = 0; d < 3; d++) {
        lohi[2 * d] = INFINITY;
        lohi[2 * d + 1] = -INFINITY;
    }
    for (int64_t p = 0; p < n; p++) {
        const double x = points[3 * p] - origin[0];
        const double y = points[3 * p + 1] - origin[1];
        const double z = points[3 * p + 2] - origin[2];
        for (int d = 0; d < 3; d++) {
            double f = x * inv[d] + y * inv[3 + d] + z * inv[6 + d];
            if (periodic[d]) {
                f = f - floor(f);
                if (f >= 1.0) {
                    f = 0.0;
                }
            }
            frac[3 * p + d] = f;
            if (f < lohi[2 * d]) {
                lohi[2 * d] = f;
            }
            if (f > lohi[2 * d + 1]) {
                lohi[2 * d + 1] = f;
            }
        }
    }
}

/* Counting sort of n points by cell. frac (n, 3) fractional coordinates; lo, span (3); ncell
 * (3); origin (3); vectors (3, 3) rows. Writes cell (n, scratch), start (ncells + 1), order
 * (n: original row of each sorted point) and wrapped (n, 3: Cartesian, sorted by cell). */
void granxr_bin_points(int64_t n, const double *frac, const double *lo, const double *span,
                       const int64_t *ncell, const double *origin, const double *vectors,
                       int64_t *cell, int64_t *start, int64_t *order, double *wrapped) {
    const int64_t ny = ncell[1], nz = ncell[2];
    const int64_t ncells = ncell[0] * ny * nz;
    memset(start, 0, (size_t)(ncells + 1) * sizeof(int64_t));
    for (int64_t p = 0; p < n; p++) {
        int64_t idx[3];
        for (int d = 0; d < 3; d++) {
            double v = floor((frac[3 * p + d] - lo[d]) / span[d] * (double)ncell[d]);
            if (!(v > 0.0)) {
                idx[d] = 0;
            } else if (v > (double)(ncell[d] - 1)) {
                idx[d] = ncell[d] - 1;
            } else {
                idx[d] = (int64_t)v;
            }
        }
        cell[p] = (idx[0] * ny + idx[1]) * nz + idx[2];
        start[cell[p] + 1] += 1;
    }
    for (int64_t c = 0; c < ncells; c++) {
        start[c + 1] += start[c];
    }
    /* place the points, using start[c] as the next slot of cell c; afterwards start[c] holds
     * the first slot of cell c + 1, so shift it back by one cell */
    for (int64_t p = 0; p < n; p++) {
        int64_t q = start[cell[p]]++;
        const double *f = frac + 3 * p;
        order[q] = p;
        for (int d = 0; d < 3; d++) {
            wrapped[3 * q + d] =
                origin[d] + f[0] * vectors[d] + f[1] * vectors[3 + d] + f[2] * vectors[6 + d];
        }
    }
    memmove(start + 1, start, (size_t)ncells * sizeof(int64_t));
    start[0] = 0;
}

/* Pairs of the cells c0 <= c < c1 with their half stencil (nstencil offsets, (0,0,0) first
 * or anywhere), closer than sqrt(cut2) (and than r_a + r_b when nradii > 0). Pair k is
 * written to out_i[k], out_j[k], out_dr[3k..3k+2] while k < limit (original rows, i < j,
 * dr = x_j - x_i); returns the number of pairs found (may exceed limit: nothing is written
 * past it). Order: cell by cell, stencil offset by offset, a then b ascending. */
int64_t granxr_pair_scan(const double *points, const double *radii, int64_t nradii,
                         const int64_t *order, const int64_t *start, const int64_t *ncell,
                         const uint8_t *periodic, const double *vectors, double cut2,
                         const int64_t *stencil, int64_t nstencil, int64_t c0, int64_t c1,
                         int64_t limit, int64_t *out_i, int64_t *out_j, double *out_dr) {
    const int64_t nx = ncell[0], ny = ncell[1], nz = ncell[2];
    int64_t k = 0;
    for (int64_t c = c0; c < c1; c++) {
        const int64_t p0 = start[c], p1 = start[c + 1];
        if (p1 <= p0) {
            continue;
        }
        const int64_t cx = c / (ny * nz), cy = (c / nz) % ny, cz = c % nz;
        for (int64_t s = 0; s < nstencil; s++) {
            const int64_t ox = stencil[3 * s], oy = stencil[3 * s + 1], oz = stencil[3 * s + 2];
            int64_t tx = cx + ox, ty = cy + oy, tz = cz + oz;
            int64_t sx = 0, sy = 0, sz = 0;
            /* floor division (the neighbour is at most one cell outside) */
            if (periodic[0]) {
                sx = tx < 0 ? -((nx - 1 - tx) / nx) : tx / nx;
                tx -= sx * nx;
            } else if (tx < 0 || tx >= nx) {
                continue;
            }
            if (periodic[1]) {
                sy = ty < 0 ? -((ny - 1 - ty) / ny) : ty / ny;
                ty -= sy * ny;
            } else if (ty < 0 || ty >= ny) {
                continue;
            }
            if (periodic[2]) {
                sz = tz < 0 ? -((nz - 1 - tz) / nz) : tz / nz;
                tz -= sz * nz;
            } else if (tz < 0 || tz >= nz) {
                continue;
            }
            const int64_t t = (tx * ny + ty) * nz + tz;
            const int64_t q0 = start[t], q1 = start[t + 1];
            if (q0 == q1) {
                continue;
            }
            const double fx = (double)sx, fy = (double)sy, fz = (double)sz;
            const double ix = fx * vectors[0] + fy * vectors[3] + fz * vectors[6];
            const double iy = fx * vectors[1] + fy * vectors[4] + fz * vectors[7];
            const double iz = fx * vectors[2] + fy * vectors[5] + fz * vectors[8];
            const int same = ox == 0 && oy == 0 && oz == 0;
            for (int64_t a = p0; a < p1; a++) {
                const double ax = points[3 * a] - ix;
                const double ay = points[3 * a + 1] - iy;
                const double az = points[3 * a + 2] - iz;
                for (int64_t b = same ? a + 1 : q0; b < q1; b++) {
                    const double dx = points[3 * b] - ax;
                    const double dy = points[3 * b + 1] - ay;
                    const double dz = points[3 * b + 2] - az;
                    const double d2 = dx * dx + dy * dy + dz * dz;
                    if (!(d2 < cut2)) {
                        continue;
                    }
                    if (nradii > 0) {
                        const double r = radii[a] + radii[b];
                        if (!(d2 < r * r)) {
                            continue;
                        }
                    }
                    if (k < limit) {
                        int64_t i = order[a], j = order[b];
                        double sign = 1.0;
                        if (i > j) {
                            const int64_t tmp = i;
                            i = j;
                            j = tmp;
                            sign = -1.0;
                        }
                        out_i[k] = i;
                        out_j[k] = j;
                        out_dr[3 * k] = sign * dx;
                        out_dr[3 * k + 1] = sign * dy;
                        out_dr[3 * k + 2] = sign * dz;
                    }
                    k++;
                }
            }
        }
    }
    return k;
}

/* The gather: the chunk slices (chunk ch: rows ch*cap .. ch*cap + used[ch] - 1 of i, j, dr)
 * joined into oi, oj, dist, odr (odr NULL: not written), in chunk order or, when sorted, ordered
 * by (i, j): a counting sort on i, then an insertion sort on j inside each run of equal i
 * (the pairs are distinct, so the order is the same whoever placed them). The sorted gather is
 * four steps, each but the second split into parts that run side by side: every part counts
 * its chunks' pairs per i (granxr_count_chunks); one call turns the counts into each part's
 * first slot per i (granxr_count_offsets); every part places its chunks' pairs
 * (granxr_place_chunks); every range of i sorts its runs on j and writes its rows
 * (granxr_sort_runs). Each part reads only its own chunks. dist = sqrt(dx*dx + dy*dy + dz*dz). */

static void write_rows(const int64_t *i, const int64_t *j, const double *dr, const int64_t *src,
                       int64_t m0, int64_t m1, int64_t *oi, int64_t *oj, double *dist,
                       double *odr) {
    for (int64_t m = m0; m < m1; m++) {
        const int64_t k = src[m];
        const double x = dr[3 * k], y = dr[3 * k + 1], z = dr[3 * k + 2];
        oi[m] = i[k];
        oj[m] = j[k];
        if (odr) { /* NULL: the caller does not want the vectors */
            odr[3 * m] = x;
            odr[3 * m + 1] = y;
            odr[3 * m + 2] = z;
        }
        dist[m] = sqrt(x * x + y * y + z * z);
    }
}

/* Step 1: counts[v] (n slots, zeroed here) = the pairs with i == v in chunks ch0 <= ch < ch1.
 * Returns -1 when an i is not within 0..n-1 (nothing else is then valid), else 0. */
int64_t granxr_count_chunks(const int64_t *i, const int64_t *used, int64_t ch0, int64_t ch1,
                            int64_t cap, int64_t n, int64_t *counts) {
    memset(counts, 0, (size_t)n * sizeof(int64_t));
    for (int64_t ch = ch0; ch < ch1; ch++) {
        for (int64_t k = ch * cap; k < ch * cap + used[ch]; k++) {
            const int64_t v = i[k];
            if (v < 0 || v >= n) {
                return -1;
            }
            counts[v] += 1;
        }
    }
    return 0;
}

/* Step 2: the nparts rows of counts (row t: part t's counts, n slots) become each part's
 * first output slot per v (part t's pairs with i == v follow those of the parts before it);
 * starts (n + 1) gets the first slot of each v's run, starts[n] the number of pairs. */
void granxr_count_offsets(int64_t *counts, int64_t nparts, int64_t n, int64_t *starts) {
    int64_t run = 0;
    for (int64_t v = 0; v < n; v++) {
        starts[v] = run;
        for (int64_t t = 0; t < nparts; t++) {
            const int64_t c = counts[t * n + v];
            counts[t * n + v] = run;
            run += c;
        }
    }
    starts[n] = run;
}

/* Step 3: src[slot] = k for the pairs k of chunks ch0 <= ch < ch1, the slots taken from the
 * part's offsets (its row of step 2, advanced here). */
void granxr_place_chunks(const int64_t *i, const int64_t *used, int64_t ch0, int64_t ch1,
                         int64_t cap, int64_t *offsets, int64_t *src) {
    for (int64_t ch = ch0; ch < ch1; ch++) {
        for (int64_t k = ch * cap; k < ch * cap + used[ch]; k++) {
            src[offsets[i[k]]++] = k;
        }
    }
}

/* Step 4: the runs of v0 <= v < v1 (rows starts[v] .. starts[v + 1] - 1 of src) sorted on j
 * (insertion sort: a run holds one particle's few neighbours), then those rows written. */
void granxr_sort_runs(const int64_t *i, const int64_t *j, const double *dr, const int64_t *starts,
                      int64_t v0, int64_t v1, int64_t *src, int64_t *oi, int64_t *oj,
                      double *dist, double *odr) {
    for (int64_t v = v0; v < v1; v++) {
        const int64_t first = starts[v], stop = starts[v + 1];
        for (int64_t p = first + 1; p < stop; p++) {
            const int64_t item = src[p];
            int64_t q = p - 1;
            while (q >= first && j[src[q]] > j[item]) {
                src[q + 1] = src[q];
                q--;
            }
            src[q + 1] = item;
        }
    }
    write_rows(i, j, dr, src, starts[v0], starts[v1], oi, oj, dist, odr);
}

/* Unsorted: the used[ch] rows of chunk ch to output rows base .. (chunk order). src: scratch
 * of the output's length. */
void granxr_copy_chunk(const int64_t *i, const int64_t *j, const double *dr, int64_t cap,
                       int64_t ch, int64_t used, int64_t base, int64_t *src, int64_t *oi,
                       int64_t *oj, double *dist, double *odr) {
    for (int64_t q = 0; q < used; q++) {
        src[base + q] = ch * cap + q;
    }
    write_rows(i, j, dr, src, base, base + used, oi, oj, dist, odr);
}

/* Rows m0 .. m1 - 1 of a frame's contacts from its pairs (i, j: rows of pts; dist; vec: the
 * shortest-image vectors pts[j] - pts[i]), as granxr/analysis/contact_pairs.py's numpy path
 * computes them:
 * - radii given: overlap[m] = (radii[i] + radii[j]) - dist[m];
 * - vec given: periodic[m] = 1 when |vec - (pts[j] - pts[i])|^2 > tol2 (the pair's shortest
 *   image is not the plain difference of the centres), then vec[m] becomes the unit normal
 *   vec / dist (0, 0, 1 for coincident centres). */
void granxr_contact_rows(const int64_t *i, const int64_t *j, const double *dist, double *vec,
                         const double *radii, const double *pts, double tol2, int64_t m0,
                         int64_t m1, double *overlap, int64_t *periodic) {
    for (int64_t m = m0; m < m1; m++) {
        const int64_t a = i[m], b = j[m];
        const double d = dist[m];
        if (radii) {
            overlap[m] = (radii[a] + radii[b]) - d;
        }
        if (!vec) {
            continue;
        }
        double *v = vec + 3 * m;
        const double sx = v[0] - (pts[3 * b] - pts[3 * a]);
        const double sy = v[1] - (pts[3 * b + 1] - pts[3 * a + 1]);
        const double sz = v[2] - (pts[3 * b + 2] - pts[3 * a + 2]);
        periodic[m] = (sx * sx + sy * sy + sz * sz) > tol2;
        if (d == 0.0) {
            v[0] = 0.0;
            v[1] = 0.0;
            v[2] = 1.0;
        } else {
            v[0] = v[0] / d;
            v[1] = v[1] / d;
            v[2] = v[2] / d;
        }
    }
}

/* An empty module, so that setuptools builds this file as granxr.analysis._pairs; granxr
 * loads the functions above with ctypes (which releases the GIL around each call). */

static struct PyModuleDef pairs_module = {PyModuleDef_HEAD_INIT, "_pairs",
                                          "granxr's C pair search kernels (used through ctypes)",
                                          -1, NULL};

PyMODINIT_FUNC PyInit__pairs(void) { return PyModule_Create(&pairs_module); }
