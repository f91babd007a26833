"""granxr.set_options: call and context-manager forms, validation, and the options' effects."""

from __future__ import annotations

import os

import numpy as np
import pytest
import xarray as xr

import granxr
from granxr import _threads
from granxr._cache import FRAMES, LRUCache
from granxr.errors import OptionError
from granxr.testing import make_trajectory, write_dump

DEFAULTS = granxr.get_options()


@pytest.fixture(autouse=True)
def _restore_options():
    FRAMES.clear()
    yield
    granxr.set_options(**DEFAULTS)
    FRAMES.clear()


@pytest.fixture
def dump(tmp_path):
    ds = make_trajectory(n_particles=200, n_frames=8, seed=5, insert_over_time=True)
    return write_dump(ds, os.path.join(tmp_path, "t.dump"), shuffle=True)


def test_call_sets_globally_until_changed():
    granxr.set_options(progress=False, cache_bytes=1234)
    assert granxr.get_options()["progress"] is False
    assert granxr.get_options()["cache_bytes"] == 1234
    granxr.set_options(progress=True)
    assert granxr.get_options()["progress"] is True
    assert granxr.get_options()["cache_bytes"] == 1234  # untouched options stay


def test_context_manager_restores_on_exit_and_on_error():
    with granxr.set_options(parse_threads=1, index_cache=False):
        assert granxr.get_options()["parse_threads"] == 1
        with granxr.set_options(parse_threads=3):
            assert granxr.get_options()["parse_threads"] == 3
        assert granxr.get_options()["parse_threads"] == 1
        assert granxr.get_options()["index_cache"] is False
    assert granxr.get_options() == DEFAULTS
    with pytest.raises(RuntimeError, match="boom"):
        with granxr.set_options(progress=False):
            raise RuntimeError("boom")
    assert granxr.get_options() == DEFAULTS


def test_context_manager_restores_a_value_set_by_a_call_before_it():
    granxr.set_options(cache_bytes=10)
    with granxr.set_options(cache_bytes=20):
        assert granxr.get_options()["cache_bytes"] == 20
    assert granxr.get_options()["cache_bytes"] == 10


def test_get_options_is_a_copy():
    opts = granxr.get_options()
    opts["progress"] = "nonsense"
    assert granxr.get_options()["progress"] is True


def test_unknown_option_lists_the_valid_ones():
    with pytest.raises(OptionError) as info:
        granxr.set_options(colour=True)
    assert isinstance(info.value, ValueError)
    for name in ("progress", "index_cache", "cache_bytes", "parse_threads"):
        assert name in str(info.value)
    assert "'colour'" in str(info.value)


@pytest.mark.parametrize(
    ("name", "value"),
    [
        ("progress", "no"),
        ("progress", 0),
        ("index_cache", None),
        ("cache_bytes", -1),
        ("cache_bytes", 1.5),
        ("cache_bytes", True),
        ("parse_threads", 0),
        ("parse_threads", 2.0),
        ("parse_threads", "4"),
    ],
)
def test_bad_values_raise_and_change_nothing(name, value):
    with pytest.raises(OptionError, match=name):
        valid = {"cache_bytes": 5} if name != "cache_bytes" else {"progress": False}
        granxr.set_options(**valid, **{name: value})
    assert granxr.get_options() == DEFAULTS  # not even the valid one was set


def test_integer_options_accept_numpy_integers():
    granxr.set_options(cache_bytes=np.int64(99), parse_threads=np.int32(2))
    assert granxr.get_options()["cache_bytes"] == 99
    assert type(granxr.get_options()["cache_bytes"]) is int


@pytest.mark.parametrize("how", ["call", "with"])
def test_progress_option_turns_bars_off(dump, tmp_path, capsys, how):
    from granxr.io.export.netcdf import convert

    convert(dump, tmp_path / "on.nc")  # progress=None follows the option (default True)
    assert "converting on.nc" in capsys.readouterr().err
    if how == "call":
        granxr.set_options(progress=False)
        convert(dump, tmp_path / "off.nc")
    else:
        with granxr.set_options(progress=False):
            convert(dump, tmp_path / "off.nc")
    assert "converting" not in capsys.readouterr().err
    # the function's own argument wins over the option
    with granxr.set_options(progress=False):
        convert(dump, tmp_path / "forced.nc", progress=True)
    assert "converting forced.nc" in capsys.readouterr().err


def _load(path) -> xr.Dataset:
    with xr.open_dataset(path, engine="liggghts") as ds:
        return ds.load()


def test_cache_bytes_bounds_the_frame_cache(dump):
    reference = make_trajectory(n_particles=200, n_frames=8, seed=5, insert_over_time=True)
    full = _load(dump)
    unbounded = FRAMES.nbytes
    assert unbounded > 0
    FRAMES.clear()
    for limit, kept in ((0, range(0, 1)), (unbounded // 3, range(1, 9))):
        with granxr.set_options(cache_bytes=limit):
            ds = _load(dump)
            assert FRAMES.nbytes <= limit
            assert len(FRAMES) in kept  # none, or some (a read too large keeps single columns)
        xr.testing.assert_identical(ds, full)  # a small cache changes no value
        FRAMES.clear()
    np.testing.assert_allclose(full.x.values, reference.x.values)


def test_lowering_cache_bytes_evicts_at_the_next_insertion(dump, tmp_path):
    _load(dump)
    before = FRAMES.nbytes
    other = write_dump(make_trajectory(10, 2, seed=1), os.path.join(tmp_path, "other.dump"))
    with granxr.set_options(cache_bytes=before // 2):
        assert FRAMES.nbytes == before  # nothing happens until something is inserted
        with xr.open_dataset(other, engine="liggghts") as ds:
            ds.x.isel(frame=0).load()  # a read that inserts
        assert 0 < FRAMES.nbytes <= before // 2


def test_lru_cache_with_a_fixed_bound_ignores_the_option():
    cache = LRUCache(max_bytes=100)
    with granxr.set_options(cache_bytes=0):
        cache.put("a", 1, 60)
    assert cache.get("a") == 1 and cache.max_bytes == 100


@pytest.mark.parametrize("threads", [1, 3])
def test_parse_threads_option_sets_the_pool_and_keeps_the_values(dump, threads):
    reference = _load(dump)
    FRAMES.clear()
    with granxr.set_options(parse_threads=threads):
        xr.testing.assert_identical(_load(dump), reference)
    if threads > 1:
        pid, size, pool = _threads._POOLS["frames"]
        assert (pid, size, pool._max_workers) == (os.getpid(), threads, threads)


def test_progress_bar_is_text_without_ipywidgets(monkeypatch):
    # tqdm.auto would warn "IProgress not found" in a notebook without ipywidgets
    import importlib.util
    import warnings

    import tqdm.std

    from granxr.options import progress_bar

    real = importlib.util.find_spec
    monkeypatch.setattr(
        importlib.util, "find_spec", lambda name, *a: None if name == "ipywidgets" else real(name)
    )
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        bar = progress_bar(range(2), disable=True)
    assert type(bar) is tqdm.std.tqdm
    assert list(bar) == [0, 1]


def test_every_progress_bar_is_made_by_progress_bar():
    # one way to make a bar: no module imports tqdm itself but granxr.options
    from pathlib import Path

    root = Path(granxr.__file__).parent
    offenders = [
        str(p.relative_to(root))
        for p in root.rglob("*.py")
        if p.name != "options.py" and "from tqdm" in p.read_text()
    ]
    assert offenders == []
