"""select(): regions, masks, safe query strings, drop, laziness, iter_particles."""

from __future__ import annotations

import dask
import numpy as np
import pytest
import xarray as xr

import granxr  # noqa: F401
from granxr.analysis.select import iter_particles, query_mask, select
from granxr.errors import QueryError
from granxr.regions import Cylinder, Slab
from granxr.testing import INT_FILL, make_trajectory


class RaiseIfComputes:
    def __call__(self, dsk, keys, **kwargs):
        raise AssertionError("dask computed although the result should stay lazy")


@pytest.fixture
def ds():
    # a column around the z axis: box centred on it so the seed's cylinder query selects some
    return make_trajectory(
        n_particles=400, n_frames=3, seed=0, box=(-1e-3, 1e-3, -1e-3, 1e-3, -2e-4, 1.2e-3)
    )


def test_seed_query_matches_numpy(ds):
    q = "(x**2 + y**2 <= 2.5e-7) & (z >= 0) & (z <= 1e-3)"
    mask = query_mask(ds, q)
    x, y, z = ds.x.values, ds.y.values, ds.z.values
    expected = (x**2 + y**2 <= 2.5e-7) & (z >= 0) & (z <= 1e-3)
    assert np.array_equal(mask.values, expected)
    assert 0 < expected.sum() < expected.size
    out = select(ds, q)
    assert np.array_equal(out.x.notnull().values, expected)
    # same selection from the equivalent region
    region = Cylinder([0, 0, 5e-4], np.sqrt(2.5e-7), "z", 1e-3)
    xr.testing.assert_identical(out, select(ds, region))


def test_type_and_radius_query_binds_like_pandas(ds):
    mask = query_mask(ds, "type == 2 & radius > 4e-4")
    expected = (ds.type.values == 2) & (ds.radius.values > 4e-4)
    assert np.array_equal(mask.values, expected) and expected.any()
    assert np.array_equal(
        query_mask(ds, "type == 1 | ~(radius > 4e-4)").values,
        (ds.type.values == 1) | ~(ds.radius.values > 4e-4),
    )
    assert np.array_equal(
        query_mask(ds, "0 <= z < 5e-4").values, (ds.z.values >= 0) & (ds.z.values < 5e-4)
    )
    assert np.array_equal(
        query_mask(ds, "sqrt(x**2 + y**2) < 5e-4 and abs(vz) > 0.1").values,
        (np.hypot(ds.x.values, ds.y.values) < 5e-4) & (np.abs(ds.vz.values) > 0.1),
    )


def test_backtick_names(ds):
    ds = ds.rename({"vx": "f_avgv[1]"})
    assert np.array_equal(query_mask(ds, "`f_avgv[1]` > 0").values, ds["f_avgv[1]"].values > 0)


@pytest.mark.parametrize(
    "query, message",
    [
        ("__import__('os')", "call"),
        ("__import__('os').system('true')", "not allowed"),
        ("x.__class__", "attribute"),
        ("(lambda: 1)()", "not allowed"),
        ("[x for x in y]", "not allowed"),
        ("open('f')", "call"),
        ("x > 'a'", "constant"),
        ("nonexistent > 1", "unknown name"),
        ("x + 1", "not a condition"),
        ("x >", "cannot parse"),
        ("", "non-empty"),
        ("x > 1 & 3", "conditions"),
    ],
)
def test_refuses_anything_but_conditions_over_variables(ds, query, message):
    with pytest.raises(QueryError, match=message):
        query_mask(ds, query)


def test_query_error_is_a_value_error(ds):
    with pytest.raises(ValueError):
        select(ds, "__import__('os')")


def test_per_frame_selection_absent_and_fill(ds):
    out = select(ds, Slab("z", 0, 5e-4))
    inside = (ds.z >= 0) & (ds.z <= 5e-4)
    assert np.array_equal(out.x.notnull().values, inside.values)
    # integer variables keep dtype, absent = fill value
    assert out.type.dtype == ds.type.dtype
    assert np.all(out.type.values[~inside.values] == INT_FILL)
    assert np.array_equal(out.type.values[inside.values], ds.type.values[inside.values])
    assert out.natoms.values.tolist() == inside.sum("particle").values.tolist()
    # non-particle variables untouched
    xr.testing.assert_equal(out.box_lo.variable, ds.box_lo.variable)
    assert out.x.attrs == ds.x.attrs


def test_drop_removes_never_selected(ds):
    out = select(ds, "x > 0", drop=True)
    ever = (ds.x > 0).any("frame").values
    assert out.sizes["particle"] == ever.sum()
    assert np.array_equal(out.particle.values, ds.particle.values[ever])


def test_boolean_mask_selection(ds):
    mask = ds.particle % 2 == 0
    out = select(ds, mask)
    assert np.all(out.x.sel(particle=ds.particle[0::2]).isnull())
    assert np.all(out.x.sel(particle=ds.particle[1::2]).notnull())
    with pytest.raises(TypeError, match="boolean"):
        select(ds, ds.x)
    with pytest.raises(TypeError, match="region"):
        select(ds, 42)


def test_select_is_lazy_on_dask(ds):
    lazy = ds.chunk({"frame": 1})
    with dask.config.set(scheduler=RaiseIfComputes()):
        out = select(lazy, "(x**2 + y**2 <= 2.5e-7) & (z >= 0)")
        out2 = lazy.gran.select(Slab("z", 0, 1e-3))
        assert out.x.chunks is not None and out2.type.chunks is not None
    xr.testing.assert_identical(out.compute(), select(ds, "(x**2 + y**2 <= 2.5e-7) & (z >= 0)"))


def test_iter_particles_one_frame():
    ds = make_trajectory(n_particles=6, n_frames=2, seed=0, insert_over_time=True)
    frame = ds.isel(frame=0)
    seen = [int(p.particle) for p in iter_particles(frame)]
    assert seen == [1, 2, 3]
    first = next(iter(ds.isel(frame=[1]).gran.iter_particles()))
    assert float(first.x) == float(ds.x.isel(frame=1, particle=0))
    with pytest.raises(ValueError, match="one frame"):
        next(iter_particles(ds))


def _assert_same_selection(out, ref):
    xr.testing.assert_identical(out, ref)
    assert list(out.variables) == list(ref.variables)
    for name, var in ref.variables.items():
        got = out.variables[name]
        assert got.dims == var.dims and got.dtype == var.dtype, name
        assert got.encoding == var.encoding, name
        assert (got.chunks is None) == (var.chunks is None), name


@pytest.mark.parametrize("seed", range(2))
def test_masking_on_variables_equals_the_dataarray_path(seed, monkeypatch):
    # the fast path (the mask shares the Dataset's coordinates: the copy's Variables masked
    # by numpy's where, no alignment or merge) gives what masking each DataArray gives,
    # whatever the input's shape
    import granxr.analysis.select as sel

    base = make_trajectory(n_particles=80, n_frames=3, seed=seed, boundary="pp ff pp")
    base["flag"] = base["x"] > 0  # a boolean variable stays as it is
    base["x32"] = base["x"].astype(np.float32)
    base["label"] = ("particle", np.array([f"p{k}" for k in range(base.sizes["particle"])]))
    query = f"z > {float(base.z.median())!r} & type == 1"
    region = Slab("z", float(base.z.quantile(0.2)), float(base.z.quantile(0.7)))
    inputs = [
        base,
        base.isel(frame=1),
        base.transpose("particle", "frame", ...),
        base.chunk(frame=2),
    ]
    for k, data in enumerate(inputs):
        for selection in (query, region, data["y"] < 0):
            drop = k == 0 and isinstance(selection, str)
            assert sel._shares_coords(sel._mask_for(data, selection), data)
            before = data.copy(deep=True)
            out = select(data, selection, drop=drop)
            _assert_same_selection(data, before)  # the Dataset selected from is untouched
            with monkeypatch.context() as m:
                m.setattr(sel, "_shares_coords", lambda mask, ds: False)
                ref = select(data, selection, drop=drop)
            _assert_same_selection(out, ref)
            if data.chunks:
                _assert_same_selection(out.compute(), ref.compute())
