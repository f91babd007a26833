"""Per-frame analyses of dask-backed data run one task per frame chunk (granxr.analysis._fused).

The fused graph must give the values of the unfused one and of the numpy path, have exactly
one task per output chunk, read each frame once, and be left alone when chunks share work.
"""

import dask
import dask.array as da
import numpy as np
import pytest
import xarray as xr

import granxr
from granxr.analysis._fused import compute_fused, fuse_array, fuse_dataarray
from granxr.analysis.neighbors import contacts, coordination
from granxr.testing import make_trajectory, write_dump

SEEDS = [0, 1, 2]


@pytest.fixture(params=SEEDS)
def dump(request, tmp_path):
    ds = make_trajectory(n_particles=300, n_frames=5, seed=request.param, boundary="pp pp ff")
    return ds, write_dump(ds, tmp_path / "a.dump")


def _tasks(obj) -> int:
    return len(obj.data.__dask_graph__())


def test_coordination_of_a_lazy_read_is_one_task_per_frame(dump):
    _, path = dump
    lazy = granxr.open_trajectory(path, chunks={"frame": 1})
    got = coordination(lazy)
    assert _tasks(got) == lazy.sizes["frame"]  # a read and a dozen cuts each, before
    with dask.config.set(scheduler="synchronous"):
        values = got.compute()
    xr.testing.assert_identical(values, coordination(granxr.open_trajectory(path).load()))


def test_a_slice_of_a_fused_result_runs_only_its_own_frame(dump):
    from granxr import _cache

    _, path = dump
    lazy = granxr.open_trajectory(path, chunks={"frame": 1})
    _cache.FRAMES.clear()
    with dask.config.set(scheduler="synchronous"):
        one = coordination(lazy).isel(frame=3).compute()
    assert len(_cache.FRAMES) == 1  # one frame parsed, not five
    xr.testing.assert_identical(one, coordination(lazy.isel(frame=3).load()))


def test_per_frame_analyses_are_fused_and_unchanged(dump):
    ds, path = dump
    lazy = granxr.open_trajectory(path, chunks={"frame": 2})
    eager = granxr.open_trajectory(path).load()
    for name, kwargs in (("packing_fraction", {}), ("rdf", {"r_max": 0.002, "bins": 6})):
        got = getattr(lazy.gran, name)(**kwargs)
        assert _tasks(got) == len(lazy.chunksizes["frame"]), name
        with dask.config.set(scheduler="synchronous"):
            xr.testing.assert_allclose(got.compute(), getattr(eager.gran, name)(**kwargs))


def test_contacts_of_a_lazy_read_equal_the_eager_ones(dump):
    _, path = dump
    lazy = granxr.open_trajectory(path, chunks={"frame": 1})
    with dask.config.set(scheduler="synchronous"):
        got = contacts(lazy, progress=False)
    xr.testing.assert_identical(got, contacts(granxr.open_trajectory(path).load(), progress=False))


@pytest.mark.parametrize("seed", SEEDS)
def test_shared_work_is_not_fused(seed):
    x = da.from_array(np.random.default_rng(seed).random((4, 10)), chunks=(1, 10))
    centred = x - x.mean(axis=0)  # every chunk needs the one mean over all frames
    out = centred * 2
    assert fuse_array(out) is out  # fusing would compute the mean once per chunk
    split = x.rechunk((1, 5))
    halves = split + 1
    assert fuse_array(halves).compute().tolist() == halves.compute().tolist()


@pytest.mark.parametrize("seed", SEEDS)
def test_fused_array_equals_the_unfused_one(seed):
    values = np.random.default_rng(seed).random((6, 8))
    x = da.from_array(values, chunks=(2, 8))
    out = (x[:, ::-1] * 3 + 1).T
    fused = fuse_array(out)
    assert len(fused.__dask_graph__()) == 3
    assert fused.chunks == out.chunks
    assert np.array_equal(fused.compute(), out.compute())
    assert np.array_equal(fused[:, 2:4].compute(), values[2:4, ::-1].T * 3 + 1)


def test_numpy_data_and_empty_task_lists_pass_through():
    arr = xr.DataArray(np.arange(3.0), dims="frame")
    assert fuse_dataarray(arr) is arr
    assert compute_fused([]) == []


def test_compute_fused_falls_back_when_tasks_share_work():
    x = da.from_array(np.arange(8.0), chunks=4)
    total = x.sum()  # both tasks below need it
    tasks = [dask.delayed(float)(total + k) for k in range(2)]
    with dask.config.set(scheduler="synchronous"):
        assert compute_fused(tasks) == [28.0, 29.0]
