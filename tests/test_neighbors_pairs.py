"""find_pairs and the box geometry against an O(N^2) brute force."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from granxr.analysis import _cells
from granxr.analysis.geometry import (
    SimulationBox,
    bounds_to_lohi,
    box_matrix,
    lohi_to_bounds,
    periodic_flags,
)
from granxr.analysis.neighbors import find_pairs

BACKENDS = ["numpy"] + (["numba"] if _cells.numba_available() else [])


def brute_pairs(points, box, cutoff):
    """Every (i, j, distance) with i < j closer than cutoff, over all 27 periodic images."""
    n = len(points)
    if box is None or not any(box.periodic):
        images = np.zeros((1, 3))
    else:
        shifts = itertools.product(*[(-1, 0, 1) if p else (0,) for p in box.periodic])
        images = np.array(list(shifts), dtype=float) @ box.vectors
    out = {}
    for a in range(n):
        for b in range(a + 1, n):
            d = np.linalg.norm(points[b] - points[a] + images, axis=1).min()
            if d < cutoff:
                out[(a, b)] = d
    return out


def as_dict(i, j, d):
    return dict(zip(zip(i.tolist(), j.tolist(), strict=True), d.tolist(), strict=True))


def random_case(seed):
    rng = np.random.default_rng(seed)
    n = int(rng.integers(2, 250))
    lengths = rng.uniform(0.6, 1.4, 3)
    periodic = tuple(bool(p) for p in rng.random(3) < 0.6)
    tilt = rng.uniform(-0.3, 0.3, 3) * lengths[[0, 0, 1]] if seed % 2 else None
    box = SimulationBox.from_lohi(-lengths / 2, lengths / 2, tilt, periodic)
    points = box.to_cartesian(rng.random((n, 3)))
    # some points outside along periodic dims: the search must wrap them
    points += rng.normal(0, 0.05, points.shape)
    cutoff = float(rng.uniform(0.05, 0.45) * box.widths.min())
    return points, box, cutoff


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("seed", range(12))
def test_identical_to_brute_force(seed, backend):
    points, box, cutoff = random_case(seed)
    expected = brute_pairs(box.wrap(points), box, cutoff)
    i, j, d = find_pairs(points, box, cutoff, backend=backend)
    got = as_dict(i, j, d)
    assert set(got) == set(expected)
    assert np.allclose([got[k] for k in expected], list(expected.values()), rtol=1e-12)
    assert np.all(i < j)


@pytest.mark.parametrize("backend", BACKENDS)
def test_free_space_and_sorted_output(backend):
    rng = np.random.default_rng(3)
    points = rng.random((400, 3))
    i, j, d = find_pairs(points, None, 0.1, backend=backend)
    assert set(as_dict(i, j, d)) == set(brute_pairs(points, None, 0.1))
    key = i * len(points) + j
    assert np.all(np.diff(key) > 0)


@pytest.mark.parametrize("backend", BACKENDS)
def test_numpy_and_numba_agree_on_large_periodic_triclinic(backend):
    rng = np.random.default_rng(11)
    box = SimulationBox.from_lohi([0, 0, 0], [10, 8, 6], [2.0, -1.0, 1.5], "pp pp pp")
    points = box.to_cartesian(rng.random((6000, 3)))
    ref = find_pairs(points, box, 0.7, backend="numpy")
    i, j, d, v = find_pairs(points, box, 0.7, backend=backend, return_vectors=True)
    assert np.array_equal(i, ref[0]) and np.array_equal(j, ref[1])
    assert np.array_equal(d, ref[2])  # the same bits: the numpy kernel does the same sums
    assert np.array_equal(v, find_pairs(points, box, 0.7, backend="numpy", return_vectors=True)[3])
    # vectors are the minimum-image displacements x_j - x_i
    assert np.allclose(v, box.minimum_image(points[j] - points[i]))
    assert np.allclose(np.linalg.norm(v, axis=1), d)


def test_small_periodic_box_one_cell_per_dimension():
    # cutoff just under half the box: one or two cells per dim, every image counted once
    rng = np.random.default_rng(5)
    box = SimulationBox.from_lohi([0, 0, 0], [1, 1, 1], [0.3, 0.2, -0.1], "pp pp pp")
    points = box.to_cartesian(rng.random((60, 3)))
    cutoff = 0.49 * box.widths.min()
    for backend in BACKENDS:
        got = as_dict(*find_pairs(points, box, cutoff, backend=backend))
        assert set(got) == set(brute_pairs(points, box, cutoff))


def test_pairs_across_periodic_face():
    box = SimulationBox.from_lohi([0, 0, 0], [1, 1, 1], periodic="pp ff ff")
    pts = np.array([[0.02, 0.5, 0.5], [0.98, 0.5, 0.5], [0.5, 0.02, 0.5], [0.5, 0.98, 0.5]])
    i, j, d, v = find_pairs(pts, box, 0.1, return_vectors=True)
    assert (i.tolist(), j.tolist()) == ([0], [1])
    assert np.allclose(d, 0.04) and np.allclose(v, [[-0.04, 0, 0]])


@pytest.mark.parametrize("n", [0, 1])
def test_zero_and_one_point(n):
    i, j, d = find_pairs(np.zeros((n, 3)), None, 1.0)
    assert len(i) == len(j) == len(d) == 0


def test_coincident_points_are_a_pair():
    i, j, d = find_pairs(np.zeros((3, 3)), None, 0.1)
    assert (i.tolist(), j.tolist(), d.tolist()) == ([0, 0, 1], [1, 2, 2], [0.0, 0.0, 0.0])


def test_cutoff_is_strict():
    pts = np.array([[0.0, 0, 0], [0.5, 0, 0]])
    assert len(find_pairs(pts, None, 0.5)[0]) == 0
    assert len(find_pairs(pts, None, np.nextafter(0.5, 1))[0]) == 1


def test_bad_input_raises():
    box = SimulationBox.from_lohi([0, 0, 0], [1, 1, 1], periodic="pp pp pp")
    with pytest.raises(ValueError, match="half the periodic box width"):
        find_pairs(np.zeros((2, 3)), box, 0.6)
    with pytest.raises(ValueError, match="NaN"):
        find_pairs(np.array([[0, 0, np.nan], [0, 0, 0]]), None, 0.1)
    with pytest.raises(ValueError, match="shape"):
        find_pairs(np.zeros((3, 2)), None, 0.1)
    with pytest.raises(ValueError, match="cutoff"):
        find_pairs(np.zeros((3, 3)), None, -1.0)


def test_tiny_cutoff_does_not_allocate_huge_grid():
    pts = np.random.default_rng(0).random((1000, 3)) * 1e3
    grid = _cells.prepare_grid(
        pts, pts.min(0), np.diag(np.ptp(pts, 0)), [False] * 3, 1e-9, np.ptp(pts, 0)
    )
    assert np.prod(grid.ncell) <= 2 * len(pts)


# ---- geometry ---------------------------------------------------------------


def test_periodic_flags():
    assert periodic_flags("pp pp fm") == (True, True, False)
    assert periodic_flags(None) == (False, False, False)
    with pytest.raises(ValueError, match="boundary"):
        periodic_flags("pp pp")


def test_bounds_round_trip_and_matrix():
    lo, hi, tilt = np.array([0.0, -1, 2]), np.array([3.0, 1, 5]), np.array([0.5, -0.7, 0.25])
    blo, bhi = lohi_to_bounds(lo, hi, tilt)
    assert np.allclose(blo, [-0.7, -1.0, 2.0]) and np.allclose(bhi, [3.5, 1.25, 5.0])
    assert np.allclose(bounds_to_lohi(blo, bhi, tilt), (lo, hi))
    h = box_matrix(lo, hi, tilt)
    assert np.allclose(h, [[3, 0, 0], [0.5, 2, 0], [-0.7, 0.25, 3]])


def test_minimum_image_exact_for_skewed_box():
    rng = np.random.default_rng(2)
    box = SimulationBox.from_lohi([0, 0, 0], [1, 1, 1], [0.5, 0.5, -0.5], "pp pp pp")
    dr = rng.normal(0, 1, (200, 3))
    got = box.minimum_image(dr)
    shifts = np.array(list(itertools.product(range(-7, 8), repeat=3))) @ box.vectors
    best = np.linalg.norm(dr[:, None, :] + shifts[None], axis=2).min(axis=1)
    assert np.allclose(np.linalg.norm(got, axis=1), best)
    # still an image of the input: differs by a lattice vector
    frac = box.to_fractional(got - dr + box.origin)
    assert np.allclose(frac, np.round(frac))


def test_wrap_puts_points_in_cell_along_periodic_dims_only():
    box = SimulationBox.from_lohi([0, 0, 0], [2, 2, 2], [0.4, 0, 0], "pp ff pp")
    pts = np.array([[5.3, 3.0, -0.5], [-1.0, -1.0, 4.5]])
    frac = box.to_fractional(box.wrap(pts))
    assert np.all((frac[:, [0, 2]] >= 0) & (frac[:, [0, 2]] < 1))
    assert np.allclose(frac[:, 1], box.to_fractional(pts)[:, 1])
    assert box.volume == pytest.approx(8.0)


def test_numba_is_not_imported_until_a_kernel_runs():
    import subprocess
    import sys

    code = (
        "import sys, granxr, granxr.regions, granxr.analysis.neighbors, "
        "granxr.analysis.select, granxr.analysis.concat; "
        "print('numba' in sys.modules)"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"


def test_auto_searches_with_numpy_until_the_budget_then_loads_numba():
    import subprocess
    import sys

    code = (
        "import sys, numpy as np\n"
        "from granxr.analysis import _cells\n"
        "from granxr.analysis.neighbors import find_pairs\n"
        "_cells._NUMPY_BUDGET = 12000\n"
        "pts = np.random.default_rng(3).random((5000, 3)) * 20\n"
        "ref = find_pairs(pts, None, 1.0, backend='numpy')\n"
        "seen = []\n"
        "for _ in range(3):\n"
        "    got = find_pairs(pts, None, 1.0)\n"
        "    assert all(np.array_equal(a, b) for a, b in zip(got, ref))\n"
        "    seen.append('granxr.analysis._cells_numba' in sys.modules)\n"
        "print(seen)\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    expected = "[False, False, True]" if _cells.numba_available() else "[False, False, False]"
    assert out.stdout.strip() == expected


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("seed", range(4))
def test_radii_criterion_inside_the_search(seed, backend):
    points, box, cutoff = random_case(seed)
    rng = np.random.default_rng(seed + 100)
    radii = rng.uniform(0.2, 0.5, len(points)) * cutoff
    i, j, d = find_pairs(points, box, 2 * radii.max(), radii=radii, backend=backend)
    expected = {
        k
        for k, dist in brute_pairs(box.wrap(points), box, 2 * radii.max()).items()
        if dist < radii[k[0]] + radii[k[1]]
    }
    assert set(zip(i.tolist(), j.tolist(), strict=True)) == expected
    with pytest.raises(ValueError, match="radii"):
        find_pairs(points, box, cutoff, radii=radii[:-1])


# ---------------------------------------------------------------------------
# the numba kernels on several threads


def test_chunk_bounds_balance_points_not_cells():
    rng = np.random.default_rng(4)
    counts = rng.integers(0, 9, 500)
    counts[:300] = 0  # a settled bed: the first cells are empty
    start = np.concatenate([[0], np.cumsum(counts)])
    for nchunks in (1, 2, 3, 4):
        bounds = _cells.chunk_bounds(start, nchunks)
        assert len(bounds) == nchunks + 1 and bounds[0] == 0 and bounds[-1] == 500
        assert np.all(np.diff(bounds) >= 0)
        points = np.diff(start[bounds])
        assert points.sum() == start[-1]
        assert points.max() <= start[-1] / nchunks + counts.max()  # off by one cell at most


@pytest.mark.skipif(not _cells.numba_available(), reason="numba is not installed")
@pytest.mark.parametrize("periodic", ["pp pp pp", "ff ff ff", "pp ff pp"])
@pytest.mark.parametrize("seed", range(3))
def test_two_threads_find_the_one_thread_pairs_in_the_same_order(seed, periodic):
    import numba

    if numba.config.NUMBA_NUM_THREADS < 2:
        pytest.skip("numba has fewer than 2 threads here (NUMBA_NUM_THREADS)")
    rng = np.random.default_rng(seed)
    box = SimulationBox.from_lohi([0, 0, 0], [6, 5, 4], [0.5, -0.4, 0.3], periodic)
    points = box.to_cartesian(rng.random((3000, 3)) ** [1, 1, 3])  # denser at the bottom
    radii = rng.uniform(0.1, 0.25, len(points))
    ref = find_pairs(points, box, 0.5, backend="numpy", return_vectors=True)
    ref_r = find_pairs(points, box, 0.5, radii=radii, backend="numpy", return_vectors=True)
    before = numba.get_num_threads()
    try:
        got = {}
        for threads in (1, 2):
            numba.set_num_threads(threads)
            got[threads] = (
                find_pairs(points, box, 0.5, backend="numba", return_vectors=True),
                find_pairs(points, box, 0.5, radii=radii, backend="numba", return_vectors=True),
            )
    finally:
        numba.set_num_threads(before)
    for threads in (1, 2):
        for mine, oracle in zip(got[threads], (ref, ref_r), strict=True):
            for a, b in zip(mine, oracle, strict=True):
                assert np.array_equal(a, b)  # same pairs, same order, same bits


@pytest.mark.skipif(not _cells.numba_available(), reason="numba is not installed")
@pytest.mark.parametrize("nchunks", [2, 3, 5])
def test_the_cells_split_into_chunks_that_each_do_their_share(nchunks):
    # the prange kernel with the cells cut into chunks: each chunk finds its own
    # pairs, and together (compacted, sorted) they are the one-chunk result
    from granxr.analysis import _cells_numba as kernels

    rng = np.random.default_rng(nchunks)
    box = SimulationBox.from_lohi([0, 0, 0], [5, 5, 5], None, "pp ff pp")
    points = box.to_cartesian(rng.random((2000, 3)))
    grid = _cells.prepare_grid(
        points, box.origin, box.vectors, box.periodic, 0.4, box.widths, use_numba=True
    )
    args = (
        grid.points,
        np.empty(0),
        grid.order,
        grid.start,
        grid.ncell,
        grid.periodic,
        grid.vectors,
        0.16,
        _cells.HALF_STENCIL,
    )
    cap = 20000
    whole = kernels.gather_sorted(
        *_cells_pairs(kernels, args, _cells.chunk_bounds(grid.start, 1), cap), cap, 2000, True
    )
    i, j, dr, used = _cells_pairs(kernels, args, _cells.chunk_bounds(grid.start, nchunks), cap)
    assert len(used) == nchunks and np.all(used > 0) and used.max() < 0.7 * used.sum()
    split = kernels.gather_sorted(i, j, dr, used, cap, 2000, True)
    for a, b in zip(split, whole, strict=True):
        assert np.array_equal(a, b)
    unsorted = kernels.gather_sorted(i, j, dr, used, cap, 2000, False)
    pairs = sorted(zip(unsorted[0].tolist(), unsorted[1].tolist(), strict=True))
    assert pairs == list(zip(whole[0].tolist(), whole[1].tolist(), strict=True))


def _cells_pairs(kernels, args, bounds, cap):
    return kernels.pair_kernel(*args, bounds, cap)
