"""Cell-list pair search kernels (plain numpy and C).

Both kernels take the same prepared grid (:func:`prepare_grid`) and return the
same pairs, bit for bit; the numpy one is the test oracle and the fallback when
the C extension ``granxr.analysis._pairs`` was not built (no compiler at install
time). The C kernels (:mod:`granxr.analysis._pairs_c`) load with ctypes in a few
milliseconds and scan the cells of one frame on ``parse_threads`` threads.

How the grid works: particles are binned in *fractional* coordinates of the
(possibly triclinic) box. Along dimension ``d`` a cell spans ``1 / n_d`` in
fractional units, whose perpendicular width ``width_d / n_d`` is at least the
cutoff, so two particles closer than the cutoff sit in the same or adjacent
cells. A half stencil (the cell itself plus 13 of its 26 neighbours) visits
every pair once; across periodic faces the neighbour cell wraps and the image
shift is kept with it, so a stencil offset maps to one (cell, image) pair even
when a dimension has only one or two cells.
"""

from __future__ import annotations

import math
import threading
from dataclasses import dataclass

import numpy as np

# Half stencil: (0,0,0) plus the 13 offsets lexicographically greater than it.
HALF_STENCIL = np.array(
    [
        (dx, dy, dz)
        for dx in (-1, 0, 1)
        for dy in (-1, 0, 1)
        for dz in (-1, 0, 1)
        if (dx, dy, dz) >= (0, 0, 0)
    ],
    dtype=np.int64,
)


@dataclass
class Grid:
    """A particle set binned into cells (all arrays in sorted-by-cell order)."""

    points: np.ndarray  # (N, 3) wrapped Cartesian positions, sorted by cell
    order: np.ndarray  # (N,) original row of each sorted point
    start: np.ndarray  # (ncell + 1,) first sorted point of each cell
    ncell: np.ndarray  # (3,) cells per dimension
    periodic: np.ndarray  # (3,) bool
    vectors: np.ndarray  # (3, 3) box edge vectors (rows)
    cutoff: float
    radii: np.ndarray | None = None  # (N,) sorted like points: also require d < r_a + r_b


def fractional(points, origin, vectors) -> np.ndarray:
    """``(points - origin) @ inv(vectors)``, summed term by term in a fixed order: no BLAS call.

    A BLAS product of this size runs on BLAS's own threads, which keep spinning on the cores
    for a while after it returns: the pair scan's threads that follow then ran no faster on
    2 threads than on 1. The BLAS kernel (with FMA or not) also depends on the CPU; this sum
    does not. For an orthogonal box (a diagonal ``vectors``) the values equal the BLAS
    product's bit for bit.

    Examples
    --------
    >>> fractional(np.array([[1.0, 2.0, 3.0]]), np.zeros(3), np.diag([2.0, 4.0, 6.0])).tolist()
    [[0.5, 0.5, 0.5]]
    """
    inv = np.linalg.inv(vectors)
    rel = np.asarray(points, dtype=np.float64) - origin
    x, y, z = rel[:, 0], rel[:, 1], rel[:, 2]
    frac = np.empty_like(rel)
    for d in range(3):
        frac[:, d] = x * inv[0, d] + y * inv[1, d] + z * inv[2, d]
    return frac


def _layout(points, origin, vectors, periodic, cutoff, widths, use_c=False):
    """Fractional coordinates (wrapped along periodic dims), their range and the cells per dim.

    ``use_c``: the C kernel computes them in one pass into this thread's scratch buffer (the
    caller only bins them), with the same bits as the numpy steps.
    """
    n = len(points)
    if use_c:
        from granxr.analysis import _pairs_c

        frac = _scratch("frac", n, 3)
        fmin, fmax = _pairs_c.fractional(
            points, origin, np.linalg.inv(vectors), np.asarray(periodic, dtype=np.uint8), frac
        )
    else:
        frac = fractional(points, origin, vectors)
        for d in range(3):
            if periodic[d]:
                f = frac[:, d] - np.floor(frac[:, d])
                f[f >= 1.0] = 0.0  # -1e-17 wraps to 1.0 in floating point
                frac[:, d] = f
        if n:
            fmin, fmax = frac.min(axis=0), frac.max(axis=0)
    ncell = np.ones(3, dtype=np.int64)
    lo = np.zeros(3)
    span = np.ones(3)
    for d in range(3):
        if n and not periodic[d]:
            lo[d] = fmin[d]
            span[d] = max(fmax[d] - lo[d], 0.0)
    # keep the grid near N cells: a tiny cutoff must not allocate billions of empty cells
    limit = max(27, 2 * n)
    for d in range(3):
        cells = np.floor(span[d] * widths[d] / cutoff) if cutoff > 0 else 1.0
        ncell[d] = int(min(max(cells, 1.0), limit))
    while math.prod(int(c) for c in ncell) > limit:  # Python ints: np.prod can overflow
        ncell = np.maximum(1, ncell // 2)
    span = np.where(span > 0, span, 1.0)
    return frac, lo, span, ncell


def prepare_grid(
    points: np.ndarray,
    origin,
    vectors,
    periodic,
    cutoff: float,
    widths: np.ndarray,
    *,
    use_c: bool = False,
    scratch: bool = False,
) -> Grid:
    """Wrap, bin and sort points for the pair kernels (numpy, or the C counting sort).

    ``scratch`` (C only): the grid's arrays are this thread's scratch buffers, valid until
    the thread's next search (for a caller that drops the grid when its search is done: fresh
    pages cost a fault each, ~10 MB for 100,000 points).
    """
    vectors = np.array(vectors, dtype=np.float64, order="C")
    periodic = np.array(periodic, dtype=np.bool_)
    frac, lo, span, ncell = _layout(points, origin, vectors, periodic, cutoff, widths, use_c)
    if use_c:
        from granxr.analysis import _pairs_c

        out = None
        if scratch:
            n, ncells = len(frac), int(np.prod(ncell))
            out = (
                _scratch("cell", n, dtype=np.int64),
                _scratch("start", ncells + 1, dtype=np.int64),
                _scratch("order", n, dtype=np.int64),
                _scratch("wrapped", n, 3),
            )
        order, start, wrapped = _pairs_c.bin_points(frac, lo, span, ncell, origin, vectors, out=out)
        return Grid(wrapped, order, start, ncell, periodic, vectors, float(cutoff))
    idx = np.clip(np.floor((frac - lo) / span * ncell).astype(np.int64), 0, ncell - 1)
    cell = (idx[:, 0] * ncell[1] + idx[:, 1]) * ncell[2] + idx[:, 2]
    order = np.argsort(cell, kind="stable")
    counts = np.bincount(cell, minlength=int(np.prod(ncell)))
    start = np.zeros(len(counts) + 1, dtype=np.int64)
    np.cumsum(counts, out=start[1:])
    f, o = frac[order], np.asarray(origin, float)
    # periodic dims now inside the box; the kernel's sum, term by term (the same bits)
    wrapped = np.stack(
        [
            o[d] + f[:, 0] * vectors[0, d] + f[:, 1] * vectors[1, d] + f[:, 2] * vectors[2, d]
            for d in range(3)
        ],
        axis=1,
    )
    return Grid(
        np.ascontiguousarray(wrapped),
        order.astype(np.int64),
        start,
        ncell,
        periodic,
        vectors,
        float(cutoff),
    )


def expected_pairs(grid: Grid) -> int:
    """Pair count expected for locally uniform density (sizes the output buffer)."""
    counts = np.diff(grid.start).astype(float)
    cell_volume = abs(np.linalg.det(grid.vectors)) / np.prod(grid.ncell)
    return int((counts * (counts - 1)).sum() / cell_volume * (2.0 / 3.0) * np.pi * grid.cutoff**3)


def _neighbour_cells(grid: Grid, offset: np.ndarray, cells: np.ndarray):
    """For every cell: the neighbour cell at ``offset`` (-1 if none) and its image shift.

    ``cells`` holds the ``(3, ncells)`` integer coordinates of the cells.
    """
    nx, ny, nz = (int(v) for v in grid.ncell)
    coords = [cells[0] + offset[0], cells[1] + offset[1], cells[2] + offset[2]]
    valid = np.ones(nx * ny * nz, dtype=bool)
    shift = np.zeros((nx * ny * nz, 3), dtype=np.int64)
    for d, size in enumerate((nx, ny, nz)):
        if grid.periodic[d]:
            shift[:, d] = np.floor_divide(coords[d], size)
            coords[d] = np.mod(coords[d], size)
        else:
            valid &= (coords[d] >= 0) & (coords[d] < size)
    target = (coords[0] * ny + coords[1]) * nz + coords[2]
    return np.where(valid, target, -1), shift


def numpy_pairs(grid: Grid):
    """Pairs within the cutoff, vectorised numpy (the oracle).

    Returns ``(i, j, dr)``: original rows with ``i < j`` and ``dr = x_j - x_i`` (image-shifted).
    """
    pts = grid.points
    n = len(pts)
    cell_of = np.repeat(np.arange(len(grid.start) - 1), np.diff(grid.start))
    out_a, out_b, out_dr = [], [], []
    cut2 = grid.cutoff * grid.cutoff
    nx, ny, nz = (int(v) for v in grid.ncell)
    cells = np.indices((nx, ny, nz)).reshape(3, -1)
    for offset in HALF_STENCIL:
        target, shift = _neighbour_cells(grid, offset, cells)
        tcell = target[cell_of]
        ok = tcell >= 0
        a_idx = np.arange(n)[ok]
        tcell = tcell[ok]
        counts = grid.start[tcell + 1] - grid.start[tcell]
        a = np.repeat(a_idx, counts)
        first = np.repeat(grid.start[tcell], counts)
        run_start = np.repeat(np.cumsum(counts) - counts, counts)
        b = first + (np.arange(len(a)) - run_start)
        if not offset.any():
            keep = b > a
            a, b = a[keep], b[keep]
        # the kernel's arithmetic, term by term, so both give the same bits
        if grid.periodic.any():
            s, v = shift[cell_of[a]].astype(float), grid.vectors
            image = np.stack(
                [s[:, 0] * v[0, d] + s[:, 1] * v[1, d] + s[:, 2] * v[2, d] for d in range(3)],
                axis=1,
            )
            dr = pts[b] - (pts[a] - image)
        else:
            dr = pts[b] - pts[a]
        d2 = dr[:, 0] * dr[:, 0] + dr[:, 1] * dr[:, 1] + dr[:, 2] * dr[:, 2]
        close = d2 < cut2
        if grid.radii is not None:
            close &= d2 < (grid.radii[a] + grid.radii[b]) ** 2
        out_a.append(a[close])
        out_b.append(b[close])
        out_dr.append(dr[close])
    a = grid.order[np.concatenate(out_a)]
    b = grid.order[np.concatenate(out_b)]
    dr = np.concatenate(out_dr).reshape(-1, 3)
    swap = a > b
    dr[swap] *= -1.0
    return np.where(swap, b, a), np.where(swap, a, b), dr


def c_available() -> bool:
    """True when the C pair search (the extension ``granxr.analysis._pairs``) is built.

    Examples
    --------
    >>> isinstance(c_available(), bool)
    True
    """
    from granxr.analysis import _pairs_c

    return _pairs_c.load() is not None


# Below this many points one thread scans all cells; from it on the cells are split among
# ``parse_threads`` threads. A guess on the safe side: each hand-off costs ~0.1 ms. At 100,000
# points 2 threads give ~1.4-1.5x one thread (benchmarks/README.md, "Neighbours"); the
# crossover below that is not measured (the 0.9-1.1x once measured from 5,000 to 100,000
# points was BLAS's threads holding the cores, since removed).
_C_THREAD_MIN_POINTS = 20_000


def uses_c(backend: str) -> bool:
    """Whether ``backend`` (a ``find_pairs`` backend name) runs the C kernels; checks it.

    Raises ValueError for an unknown name and RuntimeError for ``'c'`` (or its alias
    ``'numba'``) when the extension was not built.

    Examples
    --------
    >>> uses_c("numpy")
    False
    >>> uses_c("auto") == c_available()
    True
    """
    if backend not in ("auto", "c", "numpy", "numba"):
        raise ValueError(f"backend must be 'auto', 'c' or 'numpy', got {backend!r}")
    if backend in ("c", "numba") and not c_available():
        raise RuntimeError(
            f"backend={backend!r}: the C pair search granxr.analysis._pairs is not built (no C "
            "compiler at install time); use backend='numpy' or 'auto'"
        )
    return backend in ("c", "numba") or (backend == "auto" and c_available())


def c_threads(size: int) -> int:
    """Threads for C work on ``size`` points or pairs: ``parse_threads`` from
    ``_C_THREAD_MIN_POINTS`` on, else 1.

    Examples
    --------
    >>> c_threads(10)
    1
    """
    if size < _C_THREAD_MIN_POINTS:
        return 1
    from granxr.options import get_options

    return int(get_options()["parse_threads"])


# pairs found / pairs expected in the previous C search (sizes the next buffer)
_LAST_RATIO = 1.0


def chunk_bounds(start: np.ndarray, nchunks: int) -> np.ndarray:
    """Cell boundaries of ``nchunks`` runs of cells holding about as many points each.

    The work of a chunk grows with its points, not its cells (a settled bed leaves
    cells empty), so the runs are cut where the running point count crosses
    ``k * N / nchunks``. Returns ``nchunks + 1`` ascending int64 cell numbers from 0
    to the number of cells (empty chunks are allowed).

    Examples
    --------
    >>> start = np.array([0, 0, 0, 5, 6, 10])  # 5 cells: 0, 0, 5, 1, 4 points
    >>> chunk_bounds(start, 2).tolist()
    [0, 3, 5]
    """
    ncells = len(start) - 1
    targets = np.arange(1, nchunks) * (start[-1] / nchunks)
    inner = np.searchsorted(start[1:], targets, side="left") + 1  # cells up to the crossing
    return np.concatenate([[0], np.minimum(inner, ncells), [ncells]]).astype(np.int64)


def c_pairs(grid: Grid, *, sort: bool = True, threads: int | None = None, vectors: bool = True):
    """Pairs within the cutoff from the C kernels: ``(i, j, distance, dr)``.

    ``vectors=False``: ``dr`` is None (not copied out: 24 bytes a pair less to write).

    The same pairs and bits as :func:`numpy_pairs` (sorted by ``(i, j)`` when ``sort``;
    unsorted, cell by cell). The cells are cut into ``threads`` runs of about as many points
    (:func:`chunk_bounds`; default: the option ``parse_threads`` from
    ``_C_THREAD_MIN_POINTS`` points on, else 1), each scanned on its own thread (ctypes
    releases the GIL) into its own slice of the output, and the slices joined in cell order:
    the result does not depend on the number of threads.

    Examples
    --------
    >>> pts = np.array([[0.0, 0, 0], [0.5, 0, 0], [3.0, 0, 0]])
    >>> if c_available():
    ...     grid = prepare_grid(pts, np.zeros(3), 3.5 * np.eye(3), (False,) * 3, 1.0,
    ...                         np.full(3, 3.5), use_c=True)
    ...     i, j, d, dr = c_pairs(grid, threads=2)
    ...     assert (i.tolist(), j.tolist(), d.tolist()) == ([0], [1], [0.5])
    """
    from granxr.analysis import _pairs_c

    global _LAST_RATIO
    n = len(grid.points)
    threads = max(1, int(c_threads(n) if threads is None else threads))
    periodic, radii = _pairs_c.check_grid(grid)
    bounds = chunk_bounds(grid.start, threads)
    nch = len(bounds) - 1
    expected = max(expected_pairs(grid), 1)
    # structured packings beat the uniform-density estimate; learn from the last search
    cap = int(max(1.25, 1.1 * _LAST_RATIO) * expected / nch) + 256
    for _ in range(2):  # a second pass only when the estimate was low, then with exact sizes
        out_i, out_j, out_dr = _scan_buffers(nch * cap)

        def scan(ch, cap=cap, out_i=out_i, out_j=out_j, out_dr=out_dr):
            part = slice(ch * cap, (ch + 1) * cap)
            c0, c1 = int(bounds[ch]), int(bounds[ch + 1])
            return _pairs_c._scan(
                grid, periodic, radii, HALF_STENCIL, c0, c1, out_i[part], out_j[part], out_dr[part]
            )

        if nch == 1:
            used = [scan(0)]
        else:
            from granxr._threads import thread_pool

            used = list(thread_pool("pairs", nch).map(scan, range(nch)))
        if max(used) <= cap:
            break
        cap = max(used)
    _LAST_RATIO = float(sum(used)) / expected
    return _pairs_c.gather(
        out_i, out_j, out_dr, used, cap, n, sort, threads=nch, vectors=vectors, scratch=_gather_rows
    )


def _gather_rows(name: str, size: int) -> np.ndarray:
    """The gather's int64 work rows (source rows, counts per particle): this thread's."""
    return _scratch("gather_" + name, size, dtype=np.int64)


_SCRATCH = threading.local()  # this thread's scan buffers, reused by its next search
_SCRATCH_MAX_BYTES = 64 * 2**20


def _scan_buffers(size: int):
    """Scan output buffers for ``size`` pairs (``i``, ``j``, ``dr``), reused by this thread.

    Fresh buffers cost a page fault per page on first write (~14 MB for a 100k-particle
    search), and two scan threads faulting at once ran no faster than one. The gather
    copies the pairs out, so nothing returned shares these buffers (:func:`_scratch`).

    Examples
    --------
    >>> a = _scan_buffers(10)
    >>> b = _scan_buffers(4)
    >>> bool(np.shares_memory(a[0], b[0])), b[2].shape
    (True, (4, 3))
    """
    return (
        _scratch("scan_i", size, dtype=np.int64),
        _scratch("scan_j", size, dtype=np.int64),
        _scratch("scan_dr", size, 3),
    )


def _scratch(name: str, n: int, width: int = 0, dtype=np.float64) -> np.ndarray:
    """A scratch array of ``n`` rows (``(n, width)`` when ``width``), reused by this thread.

    For the arrays one search needs only while it runs (the fractional coordinates, the
    binned grid, the gather's source rows): the next search on the thread overwrites them.
    Up to ``_SCRATCH_MAX_BYTES`` are kept per name and thread.

    Examples
    --------
    >>> a, b = _scratch("doc", 5, 3), _scratch("doc", 3, 3)
    >>> a.shape, b.shape, bool(np.shares_memory(a, b))
    ((5, 3), (3, 3), True)
    """
    held = getattr(_SCRATCH, name, None)
    shape = (n, width) if width else (n,)
    if held is not None and held.dtype == dtype and held.shape[1:] == shape[1:] and len(held) >= n:
        return held[:n]
    out = np.empty(shape, dtype)
    if out.nbytes <= _SCRATCH_MAX_BYTES:
        setattr(_SCRATCH, name, out)
    return out


def numba_available() -> bool:
    """True when numba can be imported (it compiles the contact kernels; not the pair search).

    Examples
    --------
    >>> isinstance(numba_available(), bool)
    True
    """
    try:
        import numba  # noqa: F401  (optional third-party: the numpy contact kernels without it)
    except ImportError:
        return False
    return True


def compile_kernels() -> dict[str, str]:
    """Report the C pair search kernels for ``granxr compile-kernels``: there is nothing to compile.

    The pair search kernels are C, compiled when granxr is installed (``setup.py``) and
    loaded with ctypes in a few milliseconds at first use; this loads them.

    Returns
    -------
    dict
        Kernel name to ``"loaded"`` (the extension ``granxr.analysis._pairs`` is built) or
        ``"not built"`` (no compiler at install time: the numpy kernel searches instead).

    Examples
    --------
    >>> sorted(compile_kernels())
    ['bin_points', 'gather', 'pair_scan']
    """
    state = "loaded" if c_available() else "not built"
    return dict.fromkeys(("bin_points", "pair_scan", "gather"), state)
