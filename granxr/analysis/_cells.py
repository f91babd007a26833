"""Cell-list pair search kernels (plain numpy and numba).

Both kernels take the same prepared grid (:func:`prepare_grid`) and return the
same unsorted pairs; the numpy one is the test oracle and the fallback when
numba is not installed. numba is imported only when a numba kernel is first used.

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
import sys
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


def _layout(points, origin, vectors, periodic, cutoff, widths):
    """Fractional coordinates (wrapped along periodic dims), their range and the cells per dim."""
    n = len(points)
    frac = (points - origin) @ np.linalg.inv(vectors)
    ncell = np.ones(3, dtype=np.int64)
    lo = np.zeros(3)
    span = np.ones(3)
    for d in range(3):
        if periodic[d]:
            f = frac[:, d] - np.floor(frac[:, d])
            f[f >= 1.0] = 0.0  # -1e-17 wraps to 1.0 in floating point
            frac[:, d] = f
        elif n:
            lo[d] = frac[:, d].min()
            span[d] = max(frac[:, d].max() - lo[d], 0.0)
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
    use_numba: bool = False,
) -> Grid:
    """Wrap, bin and sort points for the pair kernels (numpy, or a numba counting sort)."""
    # fresh writable copies: a read-only box array (a frozen region, a read-only view) would
    # make numba compile a second specialisation of every kernel it reaches
    vectors = np.array(vectors, dtype=np.float64, order="C")
    periodic = np.array(periodic, dtype=np.bool_)
    frac, lo, span, ncell = _layout(points, origin, vectors, periodic, cutoff, widths)
    if use_numba:
        order, start, wrapped = _kernels()[2](
            frac, lo, span, ncell, np.array(origin, dtype=np.float64), vectors
        )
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


# Until the numba kernels are loaded in this process, the numpy kernel (2-4x slower, no
# load: ~0.6 s from numba's cache, which `granxr compile-kernels` fills after an install;
# ~9 s compiling them where it has not) searches the first
# _NUMPY_BUDGET points of "auto" calls; both give the same bits, so the choice changes no result.
_NUMPY_BUDGET = 300_000
_NUMPY_USED = [0]
_NUMBA_LOADED_MIN_POINTS = 100


def auto_numba(n: int, min_points: int) -> bool:
    """Whether ``backend="auto"`` uses the numba kernels for a search over ``n`` points.

    Once loaded they are faster from ~100 points on; before that, searches
    under ``min_points`` points, and the first ``_NUMPY_BUDGET`` points in all,
    go to the numpy kernel.
    """
    if "granxr.analysis._cells_numba" in sys.modules:
        return n >= _NUMBA_LOADED_MIN_POINTS
    if n < min_points:
        return False
    if _NUMPY_USED[0] + n <= _NUMPY_BUDGET:
        _NUMPY_USED[0] += n
        return False
    return numba_available()


def numba_available() -> bool:
    """True when numba can be imported."""
    try:
        import numba  # noqa: F401  (optional third-party: the numpy kernels without it)
    except ImportError:
        return False
    return True


# pairs found / pairs expected in the previous numba search (sizes the next buffer)
_LAST_RATIO = 1.0


def _kernels():
    from granxr.analysis import _cells_numba as k

    return k.pair_kernel, k.gather_sorted, k.bin_points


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


def numba_pairs(grid: Grid, *, sort: bool = True):
    """Pairs within the cutoff from the compiled kernel: ``(i, j, distance, dr)``.

    Same pairs as :func:`numpy_pairs`; sorted by ``(i, j)`` when ``sort``.
    """
    import numba

    global _LAST_RATIO
    pair_kernel, gather_sorted, _ = _kernels()
    bounds = chunk_bounds(grid.start, max(1, numba.get_num_threads()))
    nchunks = len(bounds) - 1
    expected = max(expected_pairs(grid), 1)
    # structured packings beat the uniform-density estimate; learn from the last search
    cap = int(max(1.25, 1.1 * _LAST_RATIO) * expected / nchunks) + 256
    radii = np.empty(0) if grid.radii is None else grid.radii
    args = (
        grid.points,
        radii,
        grid.order,
        grid.start,
        grid.ncell,
        grid.periodic,
        grid.vectors,
        grid.cutoff * grid.cutoff,
        HALF_STENCIL,
        bounds,
    )
    i, j, dr, used = pair_kernel(*args, cap)
    if used.max() > cap:  # estimate too low: rerun with the exact size
        cap = int(used.max())
        i, j, dr, used = pair_kernel(*args, cap)
    _LAST_RATIO = float(used.sum()) / expected
    return gather_sorted(i, j, dr, used, cap, len(grid.points), sort)


def compile_kernels() -> dict[str, str]:
    """Compile the numba cell-list kernels into numba's on-disk cache, or load them from it.

    Runs the numba pair search once on a small periodic, polydisperse set, so every kernel
    the search calls gets the one specialisation (argument types) that
    :func:`~granxr.analysis.neighbors.find_pairs` uses, written to numba's cache (the
    ``__pycache__`` folder beside ``_cells_numba.py``, or ``NUMBA_CACHE_DIR``). A later
    process then loads the compiled code instead of compiling it (seconds). ``granxr
    compile-kernels`` calls this after an install; nothing else needs to.

    Returns
    -------
    dict
        Kernel name to ``"compiled"`` (compiled now and written to the cache), ``"loaded"``
        (read from the cache) or ``"in memory"`` (already used in this process).

    Raises
    ------
    ImportError
        numba is not installed (the numpy kernels need no compiling).

    Examples
    --------
    >>> from granxr.analysis import _cells
    >>> sorted(_cells.compile_kernels())
    ['bin_points', 'gather_sorted', 'pair_kernel']
    """
    global _LAST_RATIO
    from granxr._numba_cache import cache_counts, outcome
    from granxr.analysis import _cells_numba as k

    dispatchers = {
        "bin_points": k.bin_points,
        "pair_kernel": k.pair_kernel,
        "gather_sorted": k.gather_sorted,
    }
    before = {name: cache_counts(d) for name, d in dispatchers.items()}
    ratio = _LAST_RATIO  # the warm-up must not size the buffers of the next real search
    try:
        pts = np.random.default_rng(0).random((64, 3)) * 2.0
        grid = prepare_grid(
            pts,
            np.zeros(3),
            2.0 * np.eye(3),
            (True, False, True),
            0.6,
            np.full(3, 2.0),
            use_numba=True,
        )
        grid.radii = np.full(len(pts), 0.3)
        numba_pairs(grid, sort=True)
    finally:
        _LAST_RATIO = ratio
    return {name: outcome(d, before[name]) for name, d in dispatchers.items()}
