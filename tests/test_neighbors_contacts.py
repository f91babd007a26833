"""contacts / overlaps / coordination / wall_contacts on particle Datasets."""

from __future__ import annotations

import itertools

import dask
import numpy as np
import pytest
import xarray as xr

import granxr  # noqa: F401  (registers .gran)
from granxr.analysis.geometry import simulation_box
from granxr.analysis.neighbors import contacts, coordination, overlaps, wall_contacts
from granxr.regions import Plane
from granxr.testing import make_trajectory


class RaiseIfComputes:
    """A dask scheduler that fails when anything is computed."""

    def __call__(self, dsk, keys, **kwargs):
        raise AssertionError("dask computed although the result should stay lazy")


def _c_built() -> bool:
    from granxr.analysis import _cells

    return _cells.c_available()


def brute_contacts(ds, frame, skin=0.0, cutoff=None):
    """{(i_id, j_id): (distance, overlap)} by an O(N^2) search over all 27 images."""
    one = ds.isel(frame=frame)
    pts = np.stack([one[c].values for c in "xyz"], axis=1)
    rad = one["radius"].values
    ids = one["particle"].values
    ok = np.all(np.isfinite(pts), axis=1)
    pts, rad, ids = pts[ok], rad[ok], ids[ok]
    box = simulation_box(ds, frame)
    shifts = itertools.product(*[(-1, 0, 1) if p else (0,) for p in box.periodic])
    images = np.array(list(shifts), float) @ box.vectors
    out = {}
    for a in range(len(pts)):
        for b in range(a + 1, len(pts)):
            d = np.linalg.norm(pts[b] - pts[a] + images, axis=1).min()
            ov = rad[a] + rad[b] - d
            if (cutoff is None and ov > -skin) or (cutoff is not None and d < cutoff):
                out[(int(ids[a]), int(ids[b]))] = (d, ov)
    return out


def case(seed):
    rng = np.random.default_rng(seed)
    boundary = ["ff ff ff", "pp pp ff", "pp pp pp", "pp ff pp"][seed % 4]
    tilt = tuple(rng.uniform(-2e-3, 2e-3, 3)) if seed % 3 == 0 else None
    return make_trajectory(
        n_particles=int(rng.integers(150, 350)),
        n_frames=2,
        seed=seed,
        boundary=boundary,
        tilt=tilt,
        insert_over_time=seed % 2 == 1,
    )


@pytest.mark.parametrize("seed", range(10))
def test_contacts_match_brute_force(seed):
    ds = case(seed)
    skin = 5e-5 if seed % 5 == 0 else 0.0
    c = contacts(ds, skin=skin, progress=False)
    for f in range(ds.sizes["frame"]):
        expected = brute_contacts(ds, f, skin=skin)
        rows = c.where(c.frame == f, drop=True)
        got = dict(
            zip(
                zip(
                    rows.i.values.astype(int).tolist(),
                    rows.j.values.astype(int).tolist(),
                    strict=True,
                ),
                zip(rows.distance.values, rows.overlap.values, strict=True),
                strict=True,
            )
        )
        assert set(got) == set(expected)
        for key, (d, ov) in expected.items():
            assert got[key][0] == pytest.approx(d, rel=1e-10)
            assert got[key][1] == pytest.approx(ov, rel=1e-9, abs=1e-15)
    assert int(c.ncontacts.sum()) == c.sizes["contact"]
    assert np.allclose(np.linalg.norm(c.normal.values, axis=1), 1.0)


def test_cutoff_criterion_and_layout():
    ds = make_trajectory(n_particles=200, n_frames=1, seed=4, boundary="pp pp pp")
    c = contacts(ds, cutoff=8e-4, progress=False)
    assert set(zip(c.i.values.tolist(), c.j.values.tolist(), strict=True)) == set(
        brute_contacts(ds, 0, cutoff=8e-4)
    )
    assert c.normal.dims == ("contact", "spatial")
    assert c.frame.dims == ("contact",) and "timestep" in c.coords
    assert c.attrs["contact_kind"] == "pair"
    # periodic flag: the pairs whose plain centre difference is not the shortest image
    pos = {
        int(p): np.array([ds[v].sel(particle=p).item(0) for v in "xyz"])
        for p in np.unique(np.r_[c.i.values, c.j.values])
    }
    plain = np.array(
        [
            np.linalg.norm(pos[int(j)] - pos[int(i)])
            for i, j in zip(c.i.values, c.j.values, strict=True)
        ]
    )
    assert np.array_equal(c.periodic.values == 1, ~np.isclose(plain, c.distance.values))


def _pair_ds(positions, radii, boundary="ff ff ff"):
    n = len(radii)
    ds = make_trajectory(
        n_particles=n,
        n_frames=1,
        seed=0,
        boundary=boundary,
        columns=("x", "y", "z", "radius"),
        box=(-1, 2, -1, 2, -1, 2),
    )
    pos = np.asarray(positions, float).reshape(1, n, 3)
    for k, c in enumerate("xyz"):
        ds[c].values[:] = pos[..., k]
    ds["radius"].values[:] = np.asarray(radii, float)[None]
    return ds


def test_exactly_touching_is_not_a_contact_without_skin():
    ds = _pair_ds([[0, 0, 0], [1.0, 0, 0]], [0.5, 0.5])
    assert contacts(ds, progress=False).sizes["contact"] == 0
    c = contacts(ds, skin=1e-12, progress=False)
    assert c.sizes["contact"] == 1 and c.overlap.item() == 0.0
    assert c.normal.values.tolist() == [[1.0, 0.0, 0.0]]


def test_coincident_centres_have_a_unit_normal():
    ds = _pair_ds([[0.3, 0.3, 0.3]] * 3, [0.1, 0.2, 0.3])
    c = contacts(ds, progress=False)
    assert c.sizes["contact"] == 3
    assert not np.isnan(c.normal.values).any()
    assert np.allclose(c.normal.values, [[0, 0, 1]] * 3)
    assert np.allclose(c.overlap.values, [0.3, 0.4, 0.5])


@pytest.mark.parametrize("n", [0, 1])
def test_zero_and_one_particle(n):
    ds = make_trajectory(n_particles=n, n_frames=2, seed=0)
    c = contacts(ds, progress=False)
    assert c.sizes["contact"] == 0 and c.ncontacts.values.tolist() == [0, 0]
    z = coordination(ds)
    assert z.shape == (2, n) and np.all(z.values == 0)


def test_all_absent_frame():
    ds = make_trajectory(n_particles=30, n_frames=2, seed=0)
    ds["x"][0] = np.nan
    c = contacts(ds, progress=False)
    assert c.ncontacts.values[0] == 0
    assert np.isnan(coordination(ds).values[0]).all()


def test_ids_not_in_row_order_still_give_i_less_than_j():
    ds = make_trajectory(n_particles=250, n_frames=1, seed=7)
    ref = contacts(ds, progress=False)
    flipped = ds.isel(particle=slice(None, None, -1))
    c = contacts(flipped, progress=False)
    assert np.array_equal(c.i.values, ref.i.values) and np.array_equal(c.j.values, ref.j.values)
    assert np.allclose(c.normal.values, ref.normal.values)


def test_overlaps_and_coordination_agree_with_contacts():
    ds = make_trajectory(
        n_particles=300, n_frames=3, seed=2, boundary="pp pp ff", insert_over_time=True
    )
    c = contacts(ds, progress=False)
    ov = overlaps(ds, progress=False)
    assert np.array_equal(ov.values, c.overlap.values) and "i" in ov.coords
    z = coordination(ds)
    assert z.dims == ("frame", "particle")
    for f in range(3):
        rows = c.where(c.frame == f, drop=True)
        counts = np.bincount(
            np.r_[rows.i.values, rows.j.values].astype(int), minlength=int(ds.particle.max()) + 1
        )[ds.particle.values]
        present = ds.x.isel(frame=f).notnull().values
        assert np.array_equal(z.isel(frame=f).values[present], counts[present])
        assert np.isnan(z.isel(frame=f).values[~present]).all()


def test_accessor_delegates():
    ds = make_trajectory(n_particles=150, n_frames=1, seed=1)
    assert ds.gran.contacts(progress=False).identical(contacts(ds, progress=False))
    assert ds.gran.coordination().identical(coordination(ds))


def test_missing_radius_needs_cutoff():
    ds = make_trajectory(n_particles=10, n_frames=1, columns=("x", "y", "z"))
    with pytest.raises(KeyError, match="radius"):
        contacts(ds)
    assert contacts(ds, cutoff=1e-3, progress=False).sizes["contact"] >= 0
    assert "overlap" not in contacts(ds, cutoff=1e-3, progress=False)


# ---- dask --------------------------------------------------------------------


def test_contacts_on_dask_equal_numpy():
    ds = make_trajectory(
        n_particles=300, n_frames=4, seed=5, boundary="pp pp pp", tilt=(1e-3, 0, 5e-4)
    )
    ref = contacts(ds, progress=False)
    got = contacts(ds.chunk({"frame": 1}))
    xr.testing.assert_identical(got, ref)


def test_coordination_is_lazy_on_dask():
    ds = make_trajectory(n_particles=300, n_frames=4, seed=5, boundary="pp pp ff")
    lazy_ds = ds.chunk({"frame": 2})
    with dask.config.set(scheduler=RaiseIfComputes()):
        z = coordination(lazy_ds)
        assert z.chunks is not None
    xr.testing.assert_identical(z.compute(), coordination(ds))


@pytest.mark.parametrize("seed", range(3))
def test_numpy_inputs_give_what_the_dask_path_gives(seed):
    # numpy-backed inputs skip apply_ufunc / assign_coords; the result must not change
    ds = make_trajectory(
        n_particles=300, n_frames=3, seed=seed, boundary="pp pp ff", insert_over_time=True
    )
    for sub in (ds, ds.isel(frame=1), ds.transpose("particle", "frame", ...)):
        lazy = sub.chunk({"frame": 1}) if "frame" in sub.dims else sub.chunk()
        xr.testing.assert_identical(coordination(sub), coordination(lazy).compute())
        c = contacts(sub, progress=False)
        ov = overlaps(sub, progress=False)
        expected = c["overlap"].assign_coords(i=c["i"], j=c["j"])
        expected.attrs["frames"] = c.attrs["frames"]
        xr.testing.assert_identical(ov, expected)
        np.testing.assert_array_equal(ov.attrs["frames"], c.attrs["frames"])


def test_contacts_on_distributed_local_cluster():
    distributed = pytest.importorskip("distributed")
    ds = make_trajectory(n_particles=200, n_frames=4, seed=6, boundary="pp pp pp")
    with (
        distributed.LocalCluster(
            n_workers=2, threads_per_worker=1, processes=False, dashboard_address=":0"
        ) as cluster,
        distributed.Client(cluster),
    ):
        got = contacts(ds.chunk({"frame": 1}))
        z = coordination(ds.chunk({"frame": 2})).compute()
    xr.testing.assert_identical(got, contacts(ds, progress=False))
    xr.testing.assert_identical(z, coordination(ds))


# ---- walls -------------------------------------------------------------------


def test_wall_contacts_against_direct_computation():
    ds = make_trajectory(n_particles=400, n_frames=2, seed=3)
    walls = [Plane([0, 0, 0], "z"), Plane([0.01, 0, 0], [-1, 0, 0]), Plane([0, 0, 5e-3], [0, 1, 1])]
    wc = wall_contacts(ds, walls)
    expected = set()
    for f in range(2):
        one = ds.isel(frame=f)
        pts = np.stack([one[c].values for c in "xyz"], axis=1)
        for w, plane in enumerate(walls):
            d = np.abs((pts - plane.point) @ plane.normal)
            for p in np.flatnonzero(one.radius.values - d > 0):
                expected.add((f, int(one.particle[p]), w))
    got = set(
        zip(wc.frame.values.tolist(), wc.i.values.tolist(), wc.wall.values.tolist(), strict=True)
    )
    assert got == expected
    # the contact point lies on the wall plane, one distance away along the normal
    for w, plane in enumerate(walls):
        sel = wc.where(wc.wall == w, drop=True)
        assert np.allclose((sel.contact_point.values - plane.point) @ plane.normal, 0, atol=1e-15)
    assert np.all(wc.triangle.values == -1)
    assert np.allclose(wc.overlap + wc.distance, ds.radius.isel(frame=0).sel(particle=wc.i).values)


@pytest.mark.parametrize("seed", range(8))
def test_periodic_flag_shortcut_equals_the_full_test(seed):
    # _spans_periodic (numpy path) tests |vec - (x_j - x_i)| > tol only where it can pass, the
    # C pass on every pair; both must equal that test on every pair: triclinic boxes, points
    # outside the box (unwrapped by whole box vectors or a little) and points at the faces
    from granxr.analysis import _cells, _pairs_c
    from granxr.analysis.contact_pairs import _periodic_tol, _spans_periodic
    from granxr.analysis.geometry import SimulationBox
    from granxr.analysis.neighbors import find_pairs

    rng = np.random.default_rng(seed)
    lengths = rng.uniform(0.8, 1.2, 3)
    periodic = [(True, True, True), (True, False, True), (False, True, False)][seed % 3]
    tilt = rng.uniform(-0.3, 0.3, 3) * lengths[[0, 0, 1]] if seed % 2 else None
    box = SimulationBox.from_lohi(-lengths / 2, lengths / 2, tilt, periodic)
    frac = rng.random((1500, 3))
    frac[:200] = rng.choice([0.0, 1e-12, 1 - 1e-12, 1e-7], size=(200, 3))  # at the faces
    frac[200:500] += rng.integers(-2, 3, (300, 3)) * np.array(periodic)  # unwrapped images
    frac[500:600] += rng.normal(0, 1e-3, (100, 3))  # just outside
    points = box.to_cartesian(frac)
    a, b, dist, vec = find_pairs(points, box, 0.1, return_vectors=True, backend="numpy")
    shift = vec - (points[b] - points[a])
    tol = 1e-9 * max(float(np.abs(points).max()), 1.0)
    assert tol == _periodic_tol(points, box)
    full = np.einsum("ij,ij->i", shift, shift) > tol * tol
    assert 0 < full.sum() < len(a)
    np.testing.assert_array_equal(_spans_periodic(points, box, a, b, vec, dist, tol), full)
    if _cells.c_available():
        normals = vec.copy()
        _, flags = _pairs_c.contact_rows(a, b, dist, normals, None, points, tol, threads=3)
        np.testing.assert_array_equal(flags, full.astype(np.int64))
        with np.errstate(invalid="ignore"):
            expected = vec / dist[:, None]
        expected[dist == 0] = (0.0, 0.0, 1.0)  # coincident centres
        np.testing.assert_array_equal(normals, expected)


@pytest.mark.skipif(not _c_built(), reason="the C pair search is not built")
@pytest.mark.parametrize("seed", range(8))
def test_c_and_numpy_paths_give_identical_contacts(seed, monkeypatch):
    # the C pass (overlap, periodic flag, normals, on 1-3 threads) against the numpy oracle,
    # bit for bit: periodic, walled and triclinic boxes, absent particles, coincident centres,
    # ids out of row order, a skin and a plain cutoff
    from granxr.analysis import _cells
    from granxr.options import set_options

    monkeypatch.setattr(_cells, "_C_THREAD_MIN_POINTS", 2)  # small frames on threads too

    ds = case(seed)
    if seed % 2 == 0:  # two coincident centres in every frame
        for v in ("x", "y", "z"):
            ds[v][:, 1] = ds[v][:, 0]
    if seed % 4 == 1:
        ds = ds.isel(particle=np.random.default_rng(seed).permutation(ds.sizes["particle"]))
    kw = [{}, {"skin": 2e-4}, {"cutoff": 2.2e-3}][seed % 3]
    ref = contacts(ds, backend="numpy", progress=False, **kw)
    assert ref.sizes["contact"] > 0
    for threads in (1, 2, 3):
        with set_options(parse_threads=threads):
            got = contacts(ds, backend="c", progress=False, **kw)
            zc = coordination(ds, backend="c", **kw)
        xr.testing.assert_identical(got, ref)
        xr.testing.assert_identical(zc, coordination(ds, backend="numpy", **kw))


@pytest.mark.parametrize("seed", range(3))
def test_earlier_contacts_stay_intact_after_later_searches(seed, monkeypatch):
    # the frame's points and the gather's rows live in buffers the thread reuses: no
    # returned array may share them (sorted gather on 2 threads, larger and smaller frames)
    from granxr.analysis import _cells
    from granxr.options import set_options

    monkeypatch.setattr(_cells, "_C_THREAD_MIN_POINTS", 2)

    def one_frame(k):  # one frame, ids 0..n-1: the outputs are the search's own arrays
        ds = case(k).isel(frame=[1])
        return ds.assign_coords(particle=np.arange(ds.sizes["particle"]))

    with set_options(parse_threads=2):
        first = contacts(one_frame(seed), progress=False)
        kept = first.copy(deep=True)
        for k in (1, 2, 3):
            contacts(one_frame(seed + 4 * k), progress=False)
            coordination(case(seed + 4 * k + 1))
    xr.testing.assert_identical(first, kept)
    ref = contacts(one_frame(seed), backend="numpy", progress=False)
    xr.testing.assert_identical(first, ref)


def _general_path(obj):
    """The same object built by xarray's general constructors from plain values."""
    if isinstance(obj, xr.DataArray):
        return _general_path(obj.to_dataset(name="_")).rename({"_": obj.name})[obj.name]
    coords = {k: (v.dims, v.values, v.attrs) for k, v in obj.coords.items()}
    data = {k: (v.dims, v.values, v.attrs) for k, v in obj.data_vars.items()}
    return xr.Dataset(data, coords=coords, attrs=obj.attrs)


@pytest.mark.parametrize("seed", range(3))
def test_fast_path_outputs_equal_the_general_constructors(seed):
    # contacts() builds its Variables on xarray's fast path and coordination() wraps x's
    # coordinates as they are: dims, dtypes, attrs, coordinates and indexes as xarray's
    # general constructors give them
    ds = make_trajectory(n_particles=300, n_frames=2, seed=seed, boundary="pp pp ff")
    for sub in (ds, ds.isel(frame=1), ds.transpose("particle", "frame", ...)):
        for out in (
            contacts(sub, progress=False),
            coordination(sub),
            overlaps(sub, progress=False),
        ):
            ref = _general_path(out)
            xr.testing.assert_identical(out, ref)
            assert dict(out.xindexes).keys() == dict(ref.xindexes).keys()
            if isinstance(out, xr.DataArray):
                out, ref = out.to_dataset(name="_"), ref.to_dataset(name="_")
            for name, var in ref.variables.items():
                assert out.variables[name].dtype == var.dtype, name
                assert out.variables[name].dims == var.dims, name


@pytest.mark.parametrize("seed", range(3))
def test_consecutive_and_scattered_ids_give_the_same_pairs(seed):
    # consecutive rising ids take the pairs' rows plus the first id (no gather); scattered
    # and falling ids map rows through the ids: the same contacts either way
    ds = make_trajectory(n_particles=300, n_frames=1, seed=seed, boundary="pp pp ff")
    base = contacts(ds, progress=False)
    for offset, scale in ((1, 1), (7, 3), (10_000, -1)):
        other = contacts(ds.assign_coords(particle=ds.particle * scale + offset), progress=False)
        ends = np.sort(np.stack([base.i.values, base.j.values]) * scale + offset, axis=0)
        key = np.lexsort([ends[1], ends[0]])
        np.testing.assert_array_equal(other.i.values, ends[0][key])
        np.testing.assert_array_equal(other.j.values, ends[1][key])
        np.testing.assert_array_equal(other.distance.values, base.distance.values[key])
        np.testing.assert_array_equal(other.periodic.values, base.periodic.values[key])
        sign = 1.0 if scale > 0 else -1.0
        np.testing.assert_array_equal(other.normal.values, sign * base.normal.values[key])


@pytest.mark.parametrize("seed", range(2))
def test_dimension_order_does_not_matter(seed):
    # a transposed Dataset (particle before frame; frame last) gives the same contacts,
    # overlaps and coordination, also for a selection (its neighbours among the parent's)
    ds = make_trajectory(n_particles=200, n_frames=3, seed=seed, boundary="pp pp ff")
    sub = ds.gran.select(f"z > {float(ds.z.median())!r}")
    for data in (ds, sub):
        for order in (("particle", "frame", ...), (..., "frame")):
            flipped = data.transpose(*order)
            assert flipped["x"].dims[0] == "particle"
            for among in ("all", "selection"):
                xr.testing.assert_identical(
                    contacts(flipped, progress=False, among=among),
                    contacts(data, progress=False, among=among),
                )
                xr.testing.assert_identical(
                    overlaps(flipped, progress=False, among=among),
                    overlaps(data, progress=False, among=among),
                )
                c = coordination(flipped, among=among)
                assert c.dims == flipped["x"].dims
                xr.testing.assert_identical(
                    c.transpose("frame", "particle"), coordination(data, among=among)
                )
