"""find_pairs and the box geometry against an O(N^2) brute force."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

import granxr
from granxr.analysis import _cells
from granxr.analysis.geometry import (
    SimulationBox,
    bounds_to_lohi,
    box_matrix,
    lohi_to_bounds,
    periodic_flags,
)
from granxr.analysis.neighbors import find_pairs

BACKENDS = ["numpy"] + (["c"] if _cells.c_available() else [])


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
def test_numpy_and_c_agree_on_large_periodic_triclinic(backend):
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


def test_a_pair_search_does_not_import_numba():
    import subprocess
    import sys

    code = (
        "import sys, numpy as np, granxr, granxr.regions, granxr.analysis.neighbors, "
        "granxr.analysis.select, granxr.analysis.concat\n"
        "from granxr.analysis.neighbors import find_pairs\n"
        "find_pairs(np.random.default_rng(0).random((3000, 3)), None, 0.1)\n"
        "print('numba' in sys.modules)"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"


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
# the C kernels, on several threads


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


needs_c = pytest.mark.skipif(not _cells.c_available(), reason="the C pair search is not built")


def test_the_c_kernel_is_built_and_used(monkeypatch):
    # CI must run the compiled kernel: a silently broken build fails here
    import os

    if not _cells.c_available() and not os.environ.get("CI"):
        pytest.skip("the C pair search is not built (no compiler) and CI is unset")
    assert _cells.c_available()
    called = []
    real = _cells.c_pairs
    monkeypatch.setattr(_cells, "c_pairs", lambda *a, **k: called.append(1) or real(*a, **k))
    find_pairs(np.random.default_rng(0).random((50, 3)), None, 0.2)  # backend='auto'
    assert called == [1]


def test_without_the_extension_auto_is_numpy_and_c_is_an_error(monkeypatch):
    from granxr.analysis import _pairs_c

    points = np.random.default_rng(1).random((300, 3))
    ref = find_pairs(points, None, 0.2, backend="numpy", return_vectors=True)
    monkeypatch.setattr(_pairs_c, "_LIB", [None])
    assert not _cells.c_available()
    got = find_pairs(points, None, 0.2, return_vectors=True)
    assert all(np.array_equal(a, b) for a, b in zip(got, ref, strict=True))
    for backend in ("c", "numba"):
        with pytest.raises(RuntimeError, match="not built"):
            find_pairs(points, None, 0.2, backend=backend)
    with pytest.raises(ValueError, match="backend"):
        find_pairs(points, None, 0.2, backend="fortran")


def _random_frame(seed):
    """A random set (N from 0 to ~400, some tiny) in a random box, maybe with radii."""
    rng = np.random.default_rng(seed)
    n = int(rng.integers(0, 3)) if seed % 10 == 0 else int(rng.integers(2, 400))
    lengths = rng.uniform(0.6, 1.4, 3)
    periodic = tuple(bool(p) for p in rng.random(3) < 0.6)
    tilt = rng.uniform(-0.3, 0.3, 3) * lengths[[0, 0, 1]] if seed % 2 else None
    box = SimulationBox.from_lohi(-lengths / 2, lengths / 2, tilt, periodic)
    # denser at the bottom (empty cells at the top); some points outside the box
    points = box.to_cartesian(rng.random((n, 3)) ** [1, 1, 3]) + rng.normal(0, 0.05, (n, 3))
    cutoff = float(rng.uniform(0.05, 0.5) * box.widths.min())
    radii = None
    if seed % 3 == 0:
        radii = rng.uniform(0.1, 0.5, n) * cutoff
        cutoff = 2 * float(radii.max()) if n else cutoff
    return points, box, cutoff, radii


@needs_c
@pytest.mark.parametrize("seed", range(40))
def test_c_equals_the_numpy_oracle_bit_for_bit(seed, monkeypatch):
    points, box, cutoff, radii = _random_frame(seed)
    monkeypatch.setattr(_cells, "_C_THREAD_MIN_POINTS", 0)  # split even these small sets
    for sort in (True, False):
        ref = find_pairs(
            points, box, cutoff, radii=radii, sort=sort, backend="numpy", return_vectors=True
        )
        for threads in (1, 2, 3):
            with granxr.set_options(parse_threads=threads):
                got = find_pairs(
                    points, box, cutoff, radii=radii, sort=sort, backend="c", return_vectors=True
                )
            if not sort:  # the same rows, each kernel in its own order
                ref_s, got_s = ([a[np.lexsort((r[1], r[0]))] for a in r] for r in (ref, got))
            else:
                ref_s, got_s = ref, got
            for a, b in zip(got_s, ref_s, strict=True):
                assert a.dtype == b.dtype and np.array_equal(a, b)  # same pairs, same bits
        if not sort:  # unsorted: cell by cell, whatever the number of threads
            with granxr.set_options(parse_threads=1):
                one = find_pairs(points, box, cutoff, radii=radii, sort=False, backend="c")
            for a, b in zip(got[:3], one, strict=True):
                assert np.array_equal(a, b)


@needs_c
@pytest.mark.parametrize("periodic", ["pp pp pp", "ff ff ff", "pp ff pp"])
@pytest.mark.parametrize("seed", range(2))
def test_two_threads_find_the_one_thread_pairs_in_the_same_order(seed, periodic):
    rng = np.random.default_rng(seed)
    box = SimulationBox.from_lohi([0, 0, 0], [6, 5, 4], [0.5, -0.4, 0.3], periodic)
    points = box.to_cartesian(rng.random((3000, 3)) ** [1, 1, 3])  # denser at the bottom
    radii = rng.uniform(0.1, 0.25, len(points))
    ref = find_pairs(points, box, 0.5, backend="numpy", return_vectors=True)
    ref_r = find_pairs(points, box, 0.5, radii=radii, backend="numpy", return_vectors=True)
    grid = _cells.prepare_grid(
        points, box.origin, box.vectors, box.periodic, 0.5, box.widths, use_c=True
    )
    for sort in (True, False):
        one = _cells.c_pairs(grid, sort=sort, threads=1)
        for threads in (2, 3):
            assert all(
                np.array_equal(a, b)
                for a, b in zip(_cells.c_pairs(grid, sort=sort, threads=threads), one, strict=True)
            )
    for oracle, kwargs in ((ref, {}), (ref_r, {"radii": radii})):
        got = find_pairs(points, box, 0.5, backend="c", return_vectors=True, **kwargs)
        for a, b in zip(got, oracle, strict=True):
            assert np.array_equal(a, b)  # same pairs, same order, same bits


@needs_c
def test_a_low_estimate_reruns_with_the_exact_size(monkeypatch):
    rng = np.random.default_rng(7)
    points = rng.random((4000, 3)) ** [1, 1, 4]  # far denser than the uniform estimate
    ref = find_pairs(points, None, 0.08, backend="numpy", return_vectors=True)
    from granxr.analysis import _pairs_c

    calls = []
    real = _pairs_c._scan
    monkeypatch.setattr(_pairs_c, "_scan", lambda *a: calls.append(len(a[6])) or real(*a))
    monkeypatch.setattr(_cells, "_LAST_RATIO", 1e-6)
    monkeypatch.setattr(_cells, "expected_pairs", lambda grid: 10)  # a far too small buffer
    got = find_pairs(points, None, 0.08, backend="c", return_vectors=True)
    assert len(calls) == 2 and calls[1] == len(ref[0]) > calls[0]
    for a, b in zip(got, ref, strict=True):
        assert np.array_equal(a, b)


@needs_c
def test_the_c_functions_check_their_arguments():
    from granxr.analysis import _pairs_c

    points = np.random.default_rng(2).random((20, 3))
    grid = _cells.prepare_grid(points, np.zeros(3), np.eye(3), (True,) * 3, 0.3, np.ones(3))
    n = _cells.HALF_STENCIL
    out = np.empty(5, np.int64), np.empty(5, np.int64), np.empty((5, 3))
    ncells = len(grid.start) - 1
    with pytest.raises(ValueError, match="cells"):
        _pairs_c.pair_scan(grid, n, 0, ncells + 1, *out)
    with pytest.raises(TypeError, match="out_dr"):
        _pairs_c.pair_scan(grid, n, 0, ncells, out[0], out[1], np.empty((5, 3), np.float32))
    with pytest.raises(TypeError, match="stencil"):
        _pairs_c.pair_scan(grid, n.astype(np.int32), 0, ncells, *out)
    with pytest.raises(ValueError, match="stencil"):
        _pairs_c.pair_scan(grid, 2 * n, 0, ncells, *out)
    bad = _cells.Grid(**{**grid.__dict__, "start": grid.start[::-1].copy()})
    with pytest.raises(ValueError, match="start"):
        _pairs_c.pair_scan(bad, n, 0, ncells, *out)
    with pytest.raises(ValueError, match="within"):  # an i beyond the n rows sorted
        _pairs_c.gather(np.array([0, 7]), np.array([1, 8]), np.zeros((2, 3)), [2], 2, 5, True)
    with pytest.raises(ValueError, match="used"):
        _pairs_c.gather(np.array([0, 7]), np.array([1, 8]), np.zeros((2, 3)), [3], 2, 9, True)
    with pytest.raises(ValueError, match="ncell"):
        _pairs_c.bin_points(points, np.zeros(3), np.ones(3), [0, 1, 1], np.zeros(3), np.eye(3))


@pytest.mark.parametrize("seed", range(3))
@pytest.mark.parametrize("with_radii", [False, True])
def test_reused_scan_buffers_leave_earlier_results_intact(seed, with_radii):
    """The buffers a thread reuses (scan, grid, radii, gather rows) never back a returned
    array: an earlier search's pairs stay what they were after later (smaller and larger)
    searches."""
    if not _cells.c_available():
        pytest.skip("the C pair search is not built")
    rng = np.random.default_rng(seed)
    first = rng.random((3000, 3))
    radii = rng.uniform(0.01, 0.025, 3000) if with_radii else None
    box = SimulationBox.from_lohi([0, 0, 0], [1, 1, 1], None, (True, False, True))
    got = find_pairs(first, box, 0.05, backend="c", return_vectors=True, radii=radii)
    kept = [a.copy() for a in got]
    for n in (500, 6000):
        more = rng.random((n, 3))
        find_pairs(more, box, 0.05, backend="c", radii=rng.uniform(0.01, 0.025, n))
        find_pairs(more, None, 0.05, backend="c", return_vectors=True)
    for a, b in zip(got, kept, strict=True):
        np.testing.assert_array_equal(a, b)
    oracle = find_pairs(first, box, 0.05, backend="numpy", return_vectors=True, radii=radii)
    for a, b in zip(got, oracle, strict=True):
        np.testing.assert_array_equal(a, b)


# ---- fractional coordinates without BLAS --------------------------------------


def _fractional_cases(seed):
    rng = np.random.default_rng(seed)
    orthogonal = np.diag(rng.uniform(0.5, 3.0, 3))
    triclinic = orthogonal + np.triu(rng.uniform(-0.4, 0.4, (3, 3)), 1)
    origin = rng.uniform(-1, 1, 3)
    pts = origin + rng.uniform(-0.2, 1.2, (400, 3)) @ triclinic
    pts[:3] = origin  # on the origin: the wrap of exact zeros
    pts[3] = origin + triclinic.sum(axis=0)  # the far corner: fractional 1.0
    pts[4] = origin - 1e-17  # wraps to 1.0 in floating point, then to 0.0
    return pts, origin, orthogonal, triclinic


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_fractional_equals_the_matmul_bit_for_bit_in_orthogonal_boxes(seed):
    pts, origin, orthogonal, _ = _fractional_cases(seed)
    expected = (pts - origin) @ np.linalg.inv(orthogonal)
    assert np.array_equal(_cells.fractional(pts, origin, orthogonal), expected)


@pytest.mark.skipif(not _cells.c_available(), reason="the C pair search is not built")
@pytest.mark.parametrize("seed", [0, 1, 2, 3])
@pytest.mark.parametrize("periodic", [(True,) * 3, (False,) * 3, (True, False, True)])
def test_the_c_layout_equals_the_numpy_layout_bit_for_bit(seed, periodic):
    pts, origin, orthogonal, triclinic = _fractional_cases(seed)
    periodic = np.array(periodic)
    for vectors in (orthogonal, triclinic):
        widths = np.abs(np.diag(vectors))
        ref = _cells._layout(pts, origin, vectors, periodic, 0.3, widths, use_c=False)
        got = _cells._layout(pts, origin, vectors, periodic, 0.3, widths, use_c=True)
        for a, b in zip(got, ref, strict=True):
            assert np.array_equal(a, b)
        assert (ref[0][:, periodic] < 1.0).all() and (ref[0][:, periodic] >= 0.0).all()


@pytest.mark.skipif(not _cells.c_available(), reason="the C pair search is not built")
@pytest.mark.parametrize("seed", [0, 1, 2])
@pytest.mark.parametrize("sort", [True, False])
def test_pairs_without_vectors_are_the_pairs_with_them(seed, sort):
    pts = np.random.default_rng(seed).random((3000, 3))
    box = SimulationBox.from_lohi([0, 0, 0], [1, 1, 1], None, (True, True, False))
    with_v = find_pairs(pts, box, 0.05, backend="c", sort=sort, return_vectors=True)
    without = find_pairs(pts, box, 0.05, backend="c", sort=sort)
    assert len(without) == 3 and len(with_v[0]) > 1000
    for a, b in zip(without, with_v[:3], strict=True):
        assert np.array_equal(a, b)
    ref = find_pairs(pts, box, 0.05, backend="numpy", sort=True, return_vectors=True)
    if sort:
        for a, b in zip(with_v, ref, strict=True):
            assert np.array_equal(a, b)
