"""The C pair search kernels (``granxr/analysis/_pairs.c``), loaded with ctypes.

The extension module ``granxr.analysis._pairs`` is built at install time (``setup.py``,
optional: without a compiler the numpy kernel of :mod:`granxr.analysis._cells` searches).
Its file is loaded with :class:`ctypes.CDLL` in a few milliseconds (no JIT, nothing to
compile at first use), and its calls release the GIL, so the cells of one frame are scanned
on threads side by side.

The arithmetic is the numpy oracle's, term by term, so both give the same bits. Every
argument is checked here (dtype, contiguity, shape, bounds) before its pointer reaches C.
"""

from __future__ import annotations

import ctypes

import numpy as np

from granxr._clib import open_extension

__all__ = [
    "bin_points",
    "check_grid",
    "contact_rows",
    "fractional",
    "gather",
    "load",
    "pair_scan",
]

_LIB: list = []  # [CDLL or None] once load() has run


def load():
    """The loaded C library, or None when the extension was not built (no compiler).

    Examples
    --------
    >>> lib = load()
    >>> lib is None or callable(lib.granxr_pair_scan)
    True
    """
    if not _LIB:
        _LIB.append(_open())
    return _LIB[0]


def _open():
    lib = open_extension("granxr.analysis._pairs")
    if lib is None:
        return None
    i64, f64, ptr = ctypes.c_int64, ctypes.c_double, ctypes.c_void_p
    lib.granxr_fractional.restype = None
    lib.granxr_fractional.argtypes = [i64] + [ptr] * 6
    lib.granxr_bin_points.restype = None
    lib.granxr_bin_points.argtypes = [i64] + [ptr] * 10
    lib.granxr_pair_scan.restype = i64
    lib.granxr_pair_scan.argtypes = [ptr, ptr, i64, ptr, ptr, ptr, ptr, ptr, f64, ptr, i64]
    lib.granxr_pair_scan.argtypes += [i64, i64, i64, ptr, ptr, ptr]
    lib.granxr_count_chunks.restype = i64
    lib.granxr_count_chunks.argtypes = [ptr, ptr, i64, i64, i64, i64, ptr]
    lib.granxr_count_offsets.restype = None
    lib.granxr_count_offsets.argtypes = [ptr, i64, i64, ptr]
    lib.granxr_place_chunks.restype = None
    lib.granxr_place_chunks.argtypes = [ptr, ptr, i64, i64, i64, ptr, ptr]
    lib.granxr_sort_runs.restype = None
    lib.granxr_sort_runs.argtypes = [ptr] * 4 + [i64, i64] + [ptr] * 5
    lib.granxr_copy_chunk.restype = None
    lib.granxr_copy_chunk.argtypes = [ptr, ptr, ptr, i64, i64, i64, i64] + [ptr] * 5
    lib.granxr_contact_rows.restype = None
    lib.granxr_contact_rows.argtypes = [ptr] * 6 + [f64, i64, i64, ptr, ptr]
    return lib


def _lib():
    lib = load()
    if lib is None:
        raise RuntimeError("the C pair search granxr.analysis._pairs is not built")
    return lib


def _check(name, arr, dtype, shape):
    """``arr`` as the C-contiguous ``dtype`` array of ``shape`` the C code reads."""
    if not (
        isinstance(arr, np.ndarray)
        and arr.dtype == dtype
        and arr.flags.c_contiguous
        and arr.shape == shape
    ):
        got = getattr(arr, "dtype", type(arr).__name__), getattr(arr, "shape", None)
        raise TypeError(
            f"{name} must be a C-contiguous {np.dtype(dtype)} array of shape {shape}, "
            f"got {got[0]} with shape {got[1]}"
        )
    return arr


def fractional(points, origin, inv, periodic, out):
    """Fractional coordinates into ``out`` (N, 3), periodic dims wrapped; returns ``(lo, hi)``.

    The same values, bit for bit, as ``granxr.analysis._cells.fractional`` followed by the
    periodic wrap of ``_cells._layout``; ``lo`` and ``hi`` (3,) are each dim's minimum and
    maximum.

    Examples
    --------
    >>> import numpy as np
    >>> if load() is not None:
    ...     out = np.empty((2, 3))
    ...     lo, hi = fractional(np.array([[1.0, 2, 3], [5, 2, 1]]), np.zeros(3),
    ...                         np.diag([0.25, 0.5, 0.5]), np.array([True, False, False]), out)
    ...     assert out.tolist() == [[0.25, 1.0, 1.5], [0.25, 1.0, 0.5]]
    ...     assert lo.tolist() == [0.25, 1.0, 0.5] and hi.tolist() == [0.25, 1.0, 1.5]
    """
    points = np.ascontiguousarray(points, dtype=np.float64)
    if points.ndim != 2 or points.shape[1] != 3:
        raise ValueError(f"points must have shape (N, 3), got {points.shape}")
    origin = _check("origin", np.ascontiguousarray(origin, dtype=np.float64), np.float64, (3,))
    inv = _check("inv", np.ascontiguousarray(inv, dtype=np.float64), np.float64, (3, 3))
    periodic = np.ascontiguousarray(periodic, dtype=np.uint8)
    _check("periodic", periodic, np.uint8, (3,))
    _check("out", out, np.float64, points.shape)
    lohi = np.empty(6)
    _lib().granxr_fractional(
        len(points),
        points.ctypes.data,
        origin.ctypes.data,
        inv.ctypes.data,
        periodic.ctypes.data,
        out.ctypes.data,
        lohi.ctypes.data,
    )
    return lohi[0::2].copy(), lohi[1::2].copy()


def bin_points(frac, lo, span, ncell, origin, vectors, *, out=None):
    """Counting sort of points by cell: ``(order, start, wrapped)``, as the numpy oracle bins.

    ``frac`` (N, 3) fractional coordinates, ``lo`` and ``span`` (3,) their range, ``ncell``
    (3,) cells per dimension (each >= 1), ``origin`` (3,) and ``vectors`` (3, 3) the box.
    ``out``: the arrays to write, ``(cell, start, order, wrapped)`` of shapes (N,),
    (cells + 1,), (N,) and (N, 3) (int64, int64, int64, float64); else they are allocated.

    Examples
    --------
    >>> import numpy as np
    >>> if load() is not None:
    ...     frac = np.array([[0.9, 0.1, 0.1], [0.1, 0.1, 0.1]])
    ...     order, start, pts = bin_points(frac, np.zeros(3), np.ones(3),
    ...                                    np.array([2, 1, 1]), np.zeros(3), np.eye(3))
    ...     assert order.tolist() == [1, 0] and start.tolist() == [0, 1, 2]
    """
    frac = np.ascontiguousarray(frac, dtype=np.float64)
    if frac.ndim != 2 or frac.shape[1] != 3:
        raise ValueError(f"frac must have shape (N, 3), got {frac.shape}")
    n = len(frac)
    ncell = _check("ncell", np.ascontiguousarray(ncell, dtype=np.int64), np.int64, (3,))
    if ncell.min() < 1:
        raise ValueError(f"ncell must be >= 1 in every dimension, got {ncell.tolist()}")
    lo = _check("lo", np.ascontiguousarray(lo, dtype=np.float64), np.float64, (3,))
    span = _check("span", np.ascontiguousarray(span, dtype=np.float64), np.float64, (3,))
    origin = _check("origin", np.ascontiguousarray(origin, dtype=np.float64), np.float64, (3,))
    vectors = np.ascontiguousarray(vectors, dtype=np.float64)
    _check("vectors", vectors, np.float64, (3, 3))
    ncells = int(ncell[0]) * int(ncell[1]) * int(ncell[2])
    if out is None:
        cell = np.empty(n, dtype=np.int64)
        start = np.empty(ncells + 1, dtype=np.int64)
        order = np.empty(n, dtype=np.int64)
        wrapped = np.empty((n, 3), dtype=np.float64)
    else:
        cell, start, order, wrapped = out
        _check("cell", cell, np.int64, (n,))
        _check("start", start, np.int64, (ncells + 1,))
        _check("order", order, np.int64, (n,))
        _check("wrapped", wrapped, np.float64, (n, 3))
    _lib().granxr_bin_points(
        n,
        frac.ctypes.data,
        lo.ctypes.data,
        span.ctypes.data,
        ncell.ctypes.data,
        origin.ctypes.data,
        vectors.ctypes.data,
        cell.ctypes.data,
        start.ctypes.data,
        order.ctypes.data,
        wrapped.ctypes.data,
    )
    return order, start, wrapped


def check_grid(grid):
    """Check a grid's arrays for the C scan: ``(periodic as uint8, radii or empty)``.

    Examples
    --------
    >>> import numpy as np
    >>> from granxr.analysis import _cells
    >>> grid = _cells.prepare_grid(np.zeros((2, 3)), np.zeros(3), np.eye(3), (True,) * 3,
    ...                            0.4, np.ones(3))
    >>> periodic, radii = check_grid(grid)
    >>> periodic.tolist(), radii.shape
    ([1, 1, 1], (0,))
    """
    n = len(grid.points)
    ncell = _check("grid.ncell", grid.ncell, np.int64, (3,))
    ncells = int(ncell[0]) * int(ncell[1]) * int(ncell[2])
    _check("grid.points", grid.points, np.float64, (n, 3))
    _check("grid.order", grid.order, np.int64, (n,))
    _check("grid.start", grid.start, np.int64, (ncells + 1,))
    _check("grid.vectors", grid.vectors, np.float64, (3, 3))
    periodic = np.ascontiguousarray(grid.periodic, dtype=np.uint8)
    _check("grid.periodic", periodic, np.uint8, (3,))
    radii = np.empty(0) if grid.radii is None else grid.radii
    if grid.radii is not None:
        _check("grid.radii", radii, np.float64, (n,))
    if grid.start[0] != 0 or grid.start[-1] != n or np.any(np.diff(grid.start) < 0):
        raise ValueError("grid.start must rise from 0 to the number of points")
    if n and (grid.order.min() < 0 or grid.order.max() >= n):
        raise ValueError("grid.order must hold rows 0..N-1")
    return periodic, radii


def pair_scan(grid, stencil, c0, c1, out_i, out_j, out_dr):
    """Scan the cells ``c0 <= c < c1`` of ``grid`` (a :class:`~granxr.analysis._cells.Grid`).

    Writes the first ``len(out_i)`` pairs found into ``out_i``, ``out_j`` (original rows,
    ``i < j``) and ``out_dr`` (``x_j - x_i``), and returns how many pairs there are (more
    than fit means: call again with larger outputs).

    Examples
    --------
    >>> import numpy as np
    >>> from granxr.analysis import _cells
    >>> if load() is not None:
    ...     pts = np.array([[0.0, 0, 0], [0.5, 0, 0], [3.0, 0, 0]])
    ...     grid = _cells.prepare_grid(pts, np.zeros(3), 3.5 * np.eye(3), (False,) * 3, 1.0,
    ...                                np.full(3, 3.5))
    ...     i, j, dr = np.empty(4, np.int64), np.empty(4, np.int64), np.empty((4, 3))
    ...     k = pair_scan(grid, _cells.HALF_STENCIL, 0, len(grid.start) - 1, i, j, dr)
    ...     assert k == 1 and (i[0], j[0]) == (0, 1) and dr[0].tolist() == [0.5, 0.0, 0.0]
    """
    periodic, radii = check_grid(grid)
    stencil = _check("stencil", stencil, np.int64, (len(stencil), 3))
    if len(stencil) and np.abs(stencil).max() > 1:
        raise ValueError("stencil offsets must be -1, 0 or 1")
    ncells = len(grid.start) - 1
    c0, c1 = int(c0), int(c1)
    if not 0 <= c0 <= c1 <= ncells:
        raise ValueError(f"cells {c0}..{c1} are not within 0..{ncells}")
    limit = len(out_i)
    for name, arr, dtype, shape in (
        ("out_i", out_i, np.int64, (limit,)),
        ("out_j", out_j, np.int64, (limit,)),
        ("out_dr", out_dr, np.float64, (limit, 3)),
    ):
        _check(name, arr, dtype, shape)
        if not arr.flags.writeable:
            raise TypeError(f"{name} must be writeable")
    return _scan(grid, periodic, radii, stencil, c0, c1, out_i, out_j, out_dr)


def _scan(grid, periodic, radii, stencil, c0, c1, out_i, out_j, out_dr):
    """:func:`pair_scan` on arguments already checked (:func:`check_grid`)."""
    limit = len(out_i)
    return int(
        _lib().granxr_pair_scan(
            grid.points.ctypes.data,
            radii.ctypes.data,
            len(radii),
            grid.order.ctypes.data,
            grid.start.ctypes.data,
            grid.ncell.ctypes.data,
            periodic.ctypes.data,
            grid.vectors.ctypes.data,
            float(grid.cutoff) * float(grid.cutoff),
            stencil.ctypes.data,
            len(stencil),
            c0,
            c1,
            limit,
            out_i.ctypes.data,
            out_j.ctypes.data,
            out_dr.ctypes.data,
        )
    )


def gather(i, j, dr, used, cap, n, sort, threads=1, *, vectors=True, scratch=None):
    """Compact chunk slices into ``(i, j, distance, dr)``, ordered by ``(i, j)`` when ``sort``.

    Chunk ``ch`` holds ``used[ch]`` pairs in rows ``ch * cap ...`` of ``i``, ``j``, ``dr``;
    the ``i`` values must be below ``n``. Unsorted, the pairs keep chunk order. With
    ``threads > 1`` the work is split (by chunk; the sorted order's runs of equal ``i`` by
    ranges of ``i``) and done on that many threads; the result is the same.
    ``vectors=False``: ``dr`` is not copied out (None is returned in its place).
    ``scratch``: a function ``(name, size)`` giving an int64 array of ``size`` elements the
    gather may overwrite, named ``"src"``, ``"counts"`` and ``"starts"`` (e.g. buffers the
    thread reuses; default: new arrays).

    Examples
    --------
    >>> import numpy as np
    >>> if load() is not None:
    ...     i, j = np.array([1, 9, 0, 0]), np.array([2, 9, 3, 1])
    ...     dr = np.arange(12.0).reshape(4, 3)
    ...     oi, oj, d, odr = gather(i, j, dr, np.array([1, 2]), 2, 3, True)
    ...     assert oi.tolist() == [0, 0, 1] and oj.tolist() == [1, 3, 2]
    """
    lib = _lib()
    used = np.ascontiguousarray(used, dtype=np.int64)
    cap, n, threads = int(cap), int(n), max(1, int(threads))
    nch = len(used)
    size = nch * cap
    _check("i", i, np.int64, (size,))
    _check("j", j, np.int64, (size,))
    _check("dr", dr, np.float64, (size, 3))
    if nch and (used.min() < 0 or used.max() > cap):
        raise ValueError(f"used must be within 0..{cap} (cap)")
    total = int(used.sum())
    if scratch is None:

        def scratch(name, size):
            return np.empty(size, dtype=np.int64)

    src = _check("scratch src", scratch("src", total), np.int64, (total,))
    oi = np.empty(total, dtype=np.int64)
    oj = np.empty(total, dtype=np.int64)
    dist = np.empty(total, dtype=np.float64)
    odr = np.empty((total, 3), dtype=np.float64) if vectors else None
    outs = (
        src.ctypes.data,
        oi.ctypes.data,
        oj.ctypes.data,
        dist.ctypes.data,
        None if odr is None else odr.ctypes.data,
    )
    ins = (i.ctypes.data, j.ctypes.data, dr.ctypes.data)

    def run(tasks, jobs):
        if len(jobs) == 1 or threads == 1:
            return [tasks(job) for job in jobs]
        from granxr._threads import thread_pool

        return list(thread_pool("pairs", threads).map(tasks, jobs))

    if not sort:
        bases = np.concatenate([[0], np.cumsum(used)[:-1]]).astype(np.int64)

        def copy(ch):
            lib.granxr_copy_chunk(*ins, cap, ch, int(used[ch]), int(bases[ch]), *outs)

        run(copy, range(nch))
        return oi, oj, dist, odr
    # counting sort on i: each part counts and places its own chunks (side by side), one
    # call turns the counts into the parts' slots, then ranges of i sort their runs on j
    parts = max(1, min(threads, nch))
    chunk_edges = [nch * t // parts for t in range(parts + 1)]
    counts = _check("scratch counts", scratch("counts", parts * n), np.int64, (parts * n,))
    starts = _check("scratch starts", scratch("starts", n + 1), np.int64, (n + 1,))

    def part(t):  # part t's chunks and its row of counts
        chunks = (i.ctypes.data, used.ctypes.data, chunk_edges[t], chunk_edges[t + 1], cap)
        return chunks, counts.ctypes.data + 8 * t * n

    def count(t):
        chunks, row = part(t)
        return lib.granxr_count_chunks(*chunks, n, row)

    if min(run(count, range(parts))) < 0:
        raise ValueError(f"the pairs' i must be within 0..{n - 1} to sort them")
    lib.granxr_count_offsets(counts.ctypes.data, parts, n, starts.ctypes.data)

    def place(t):
        chunks, row = part(t)
        lib.granxr_place_chunks(*chunks, row, src.ctypes.data)

    run(place, range(parts))
    # ranges of i holding about as many pairs each
    cuts = np.searchsorted(starts, [total * t // threads for t in range(1, threads)], "left")
    v_edges = [0, *(min(int(c), n) for c in cuts), n]

    def sort_runs(t):
        lib.granxr_sort_runs(*ins, starts.ctypes.data, v_edges[t], v_edges[t + 1], *outs)

    run(sort_runs, range(threads))
    return oi, oj, dist, odr


def contact_rows(i, j, dist, vec, radii, points, tol, threads=1):
    """Overlaps, periodic flags and unit normals of a frame's pairs, in one pass.

    ``i``, ``j`` (int64, M) are rows of ``points`` (N, 3) and of ``radii`` (N,); ``dist`` (M,)
    and ``vec`` (M, 3) are the pairs' distances and shortest-image vectors. Returns
    ``(overlap, periodic)``: ``overlap = radii[i] + radii[j] - dist`` (None when ``radii`` is
    None) and, when ``vec`` is given, ``periodic`` (int64, 1 where
    ``|vec - (points[j] - points[i])| > tol``); ``vec`` is then overwritten with the unit
    normals ``vec / dist`` (``(0, 0, 1)`` where ``dist == 0``). Without ``vec``, ``periodic``
    is None. The same values as the numpy path of :mod:`granxr.analysis.contact_pairs`; the
    rows are split over ``threads`` threads (the result does not depend on it).

    Examples
    --------
    >>> import numpy as np
    >>> if load() is not None:
    ...     pts = np.array([[0.0, 0, 0], [0.9, 0, 0]])
    ...     vec = np.array([[-0.1, 0.0, 0.0]])  # the image across a periodic face
    ...     ov, per = contact_rows(np.array([0]), np.array([1]), np.array([0.1]), vec,
    ...                            np.array([0.1, 0.1]), pts, 1e-9)
    ...     assert np.allclose(ov, [0.1]) and per.tolist() == [1]
    ...     assert vec.tolist() == [[-1.0, 0.0, 0.0]]
    """
    if radii is None and vec is None:
        return None, None
    m = len(i)
    _check("i", i, np.int64, (m,))
    _check("j", j, np.int64, (m,))
    _check("dist", dist, np.float64, (m,))
    if vec is not None:
        _check("vec", vec, np.float64, (m, 3))
        _check("points", points, np.float64, (len(points), 3))
    n = len(points) if points is not None else len(radii)
    if radii is not None:  # a frame's radii may be a strided view of the frames' array
        radii = _check("radii", np.ascontiguousarray(radii, dtype=np.float64), np.float64, (n,))
    if m and (min(int(i.min()), int(j.min())) < 0 or max(int(i.max()), int(j.max())) >= n):
        raise ValueError(f"the pairs' rows must be within 0..{n - 1}")
    overlap = None if radii is None else np.empty(m)
    periodic = None if vec is None else np.empty(m, dtype=np.int64)
    lib = _lib()

    def rows(span):
        m0, m1 = span
        lib.granxr_contact_rows(
            i.ctypes.data,
            j.ctypes.data,
            dist.ctypes.data,
            None if vec is None else vec.ctypes.data,
            None if radii is None else radii.ctypes.data,
            None if vec is None else points.ctypes.data,
            float(tol) * float(tol),
            m0,
            m1,
            None if overlap is None else overlap.ctypes.data,
            None if periodic is None else periodic.ctypes.data,
        )

    threads = max(1, min(int(threads), m))
    spans = [(m * t // threads, m * (t + 1) // threads) for t in range(threads)]
    if threads == 1:
        rows(spans[0])
    else:
        from granxr._threads import thread_pool

        list(thread_pool("pairs", threads).map(rows, spans))
    return overlap, periodic
