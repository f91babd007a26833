"""Laziness, pickling, dask schedulers, alignment and the frame-index cache."""

from __future__ import annotations

import os
import pickle
import stat
from pathlib import Path

import dask
import numpy as np
import pytest
import xarray as xr

import granxr
from granxr._cache import FRAMES
from granxr.io import backend
from granxr.io.dump import index as index_mod
from granxr.io.dump import scan as dump_scan
from granxr.io.dump import sidecar
from granxr.testing import make_trajectory, write_dump


@pytest.fixture
def dump_path(tmp_path):
    ds = make_trajectory(30, 6, seed=11, insert_over_time=True)
    return write_dump(ds, tmp_path / "t.dump", shuffle=True), ds


@pytest.fixture
def parse_log(monkeypatch):
    """Record every (file, frame, columns) the row parser is asked for."""
    calls = []
    real = index_mod.read_piece

    def spy(index, frame, names, **kwargs):
        calls.append((os.path.basename(index.path), frame, tuple(names)))
        return real(index, frame, names, **kwargs)

    monkeypatch.setattr(index_mod, "read_piece", spy)
    FRAMES.clear()
    return calls


def test_open_parses_no_frame_and_access_parses_only_the_frames_touched(dump_path, parse_log):
    path, _ = dump_path
    ds = granxr.open_trajectory(path)
    assert parse_log == []  # only the index was read
    _ = ds.x.isel(frame=3).values
    every = ("x", "y", "z")  # a frame that fits the cache is parsed once for every column
    assert [c[1] for c in parse_log] == [3]
    assert set(every) <= set(parse_log[0][2]) and "id" in parse_log[0][2]
    _ = ds.x.isel(frame=3).values  # cached
    _ = ds.vx.isel(frame=3).values  # parsed with x
    _ = ds.x.isel(frame=[3, 4]).values
    assert [c[1] for c in parse_log] == [3, 4]


def test_a_read_larger_than_the_cache_converts_only_its_column(dump_path, parse_log):
    path, _ = dump_path
    ds = granxr.open_trajectory(path)
    frame_bytes = ds.sizes["particle"] * 8 * len(ds.data_vars)
    with granxr.set_options(cache_bytes=3 * frame_bytes):
        _ = ds.x.values  # 6 frames: more than the cache holds
    assert [c[1] for c in parse_log] == list(range(6))
    assert all(c[2] == ("x", "id") for c in parse_log)


@pytest.mark.parametrize("select", [{}, {"frame": 2}, {"frame": [1, 4]}])
def test_loading_every_variable_parses_each_frame_once(dump_path, monkeypatch, select):
    path, ds0 = dump_path
    from granxr.io.dump import text

    calls = []
    real = text.parse_rows

    def counting(data, nrows, columns, wanted, **kw):
        calls.append((kw.get("frame"), tuple(wanted)))
        return real(data, nrows, columns, wanted, **kw)

    ds = granxr.open_trajectory(path)
    FRAMES.clear()
    monkeypatch.setattr(text, "parse_rows", counting)
    loaded = ds.isel(**select).load()
    frames = np.atleast_1d(np.arange(6)[select.get("frame", slice(None))])
    assert sorted(c[0] for c in calls) == sorted(frames.tolist())  # one parse per frame
    assert all(set(ds0.data_vars) - {"box_lo", "box_hi"} <= set(c[1]) for c in calls)
    for name in ds0.data_vars:
        np.testing.assert_array_equal(loaded[name].values, ds0[name].isel(**select).values)


def test_later_garbage_frames_are_not_parsed(tmp_path):
    ds = make_trajectory(5, 3, seed=1)
    path = write_dump(ds, tmp_path / "g.dump")
    with open(path) as fh:
        lines = fh.read().splitlines()
    # corrupt the x values of the last frame (ids stay valid, so the index is fine)
    start = len(lines) - 5
    header = [ln for ln in lines if ln.startswith("ITEM: ATOMS")][0].split()[2:]
    col = header.index("x")
    for k in range(start, len(lines)):
        parts = lines[k].split()
        parts[col] = "garbage"
        lines[k] = " ".join(parts) + " "
    (tmp_path / "g.dump").write_text("\n".join(lines) + "\n")
    opened = granxr.open_trajectory(path)
    np.testing.assert_array_equal(opened.x.isel(frame=0).values, ds.x.values[0])
    with pytest.raises(granxr.errors.DumpFormatError, match="garbage"):
        opened.x.isel(frame=2).values  # noqa: B018


def _garbage_in(path, column):
    """Replace every value of ``column`` in the dump with a token that is not a number."""
    path = Path(path)
    lines = path.read_text().splitlines()
    header = [ln for ln in lines if ln.startswith("ITEM: ATOMS")][0].split()[2:]
    col = header.index(column)
    out, in_rows = [], False
    for ln in lines:
        if ln.startswith("ITEM:"):
            in_rows = ln.startswith("ITEM: ATOMS")
        elif in_rows and ln.strip():
            parts = ln.split()
            parts[col] = "garbage"
            ln = " ".join(parts)
        out.append(ln)
    path.write_text("\n".join(out) + "\n")


@pytest.mark.parametrize("bad", ["vx", "radius"])
def test_a_column_not_asked_for_is_skipped_not_converted(tmp_path, bad):
    ds0 = make_trajectory(20, 3, seed=4)
    path = write_dump(ds0, tmp_path / "g.dump", shuffle=True)
    _garbage_in(path, bad)
    FRAMES.clear()
    ds = granxr.open_trajectory(path, columns=["x", "z"]).load()
    for name in ("x", "z"):
        np.testing.assert_array_equal(ds[name].values, ds0[name].values)
    # without columns=, the other variables still read; only the bad one fails, naming it
    full = granxr.open_trajectory(path)
    np.testing.assert_array_equal(full.x.isel(frame=1).values, ds0.x.values[1])
    with pytest.raises(granxr.errors.DumpFormatError, match=f"garbage.*{bad}"):
        full[bad].isel(frame=1).values  # noqa: B018


def test_columns_reach_the_kernel_as_a_colmap_with_skips(dump_path, monkeypatch):
    from granxr.io.dump import text

    path, ds0 = dump_path
    real = text._kernel()
    if real is None:
        pytest.skip("the C row parser is not built (or GRANXR_NO_C_PARSER is set)")
    seen = []

    def spy(buf, nrows, colmap, out, stop, row0):
        seen.append((colmap.copy(), stop))
        return real(buf, nrows, colmap, out, stop, row0)

    ds = granxr.open_trajectory(path, columns=["x", "radius"])
    FRAMES.clear()
    monkeypatch.setattr(text, "_KERNEL", spy)
    loaded = ds.isel(frame=2).load()
    columns = list(index_mod.index_file(path).columns)
    assert len(seen) == 1
    colmap, stop = seen[0]
    converted = sorted(columns[j] for j in np.flatnonzero(colmap >= 0))
    assert converted == ["id", "radius", "x"]  # every other column is a -1: skipped
    assert stop == max(columns.index(c) for c in converted)  # the rest of a row is not read
    np.testing.assert_array_equal(loaded.radius.values, ds0.radius.values[2])


def test_column_projection_parses_only_requested(dump_path, parse_log):
    path, ds0 = dump_path
    ds = granxr.open_trajectory(path, columns=["x", "radius"])
    assert sorted(ds.data_vars) == ["box_hi", "box_lo", "radius", "x"]
    ds.load()
    parsed = {name for c in parse_log for name in c[2]}
    assert parsed == {"x", "radius", "id"}
    np.testing.assert_array_equal(ds.radius.values, ds0.radius.values)


def test_full_load_parses_each_frame_once(dump_path, parse_log):
    path, ds0 = dump_path
    ds = granxr.open_trajectory(path).load()
    assert sorted(c[1] for c in parse_log) == list(range(6))
    for name in ds0.data_vars:
        np.testing.assert_array_equal(ds[name].values, ds0[name].values)


@pytest.mark.parametrize("seed", [0, 1, 2])
@pytest.mark.parametrize("units", ["si", "micro"])
def test_a_dask_chunk_parses_each_frame_once_for_all_variables(tmp_path, parse_log, seed, units):
    """Computing every variable of a frame chunk parses each of its frames once (one read
    task per chunk, the variables index into it), with no frame cache to lean on; the
    values, dtypes, chunks, attributes and encodings are those of the lazy Dataset."""
    ds0 = make_trajectory(40, 5, seed=seed, insert_over_time=True)
    path = write_dump(ds0, tmp_path / "t.dump", shuffle=True)
    with granxr.set_options(cache_bytes=0):
        ds = granxr.open_trajectory(path, units=units, chunks={"frame": 2})
        assert len(ds.data_vars) > 5
        FRAMES.clear()
        parse_log.clear()
        part = ds.isel(frame=slice(0, 2)).compute(scheduler="threads")
        assert sorted(c[1] for c in parse_log) == [0, 1]  # once per frame, not per variable
        parse_log.clear()
        ds.isel(frame=4).compute(scheduler="synchronous")
        assert [c[1] for c in parse_log] == [4]  # frames not asked for are not read
        lazy = granxr.open_trajectory(path, units=units)
        for name, var in lazy.data_vars.items():
            if "particle" not in var.dims:
                continue
            assert ds[name].chunks == ((2, 2, 1), (40,))
            assert ds[name].dtype == var.dtype
            assert ds[name].attrs == var.attrs
            assert ds[name].encoding == var.encoding
            np.testing.assert_array_equal(part[name].values, var.values[:2])
            np.testing.assert_array_equal(ds[name].values, var.values)


def test_pickle_roundtrip_of_lazy_dataset(dump_path):
    path, ds0 = dump_path
    ds = granxr.open_trajectory(path)
    back = pickle.loads(pickle.dumps(ds))
    np.testing.assert_array_equal(back.vx.values, ds0.vx.values)


@pytest.mark.parametrize("scheduler", ["threads", "processes", "synchronous"])
def test_dask_schedulers(dump_path, scheduler):
    path, ds0 = dump_path
    ds = granxr.open_trajectory(path, chunks={"frame": 2})
    assert ds.x.chunks[0] == (2, 2, 2)
    assert ds.x.encoding["preferred_chunks"] == {"frame": 1}
    with dask.config.set(scheduler=scheduler, num_workers=2):
        mean = ds.z.mean("particle").compute()
    np.testing.assert_allclose(mean.values, ds0.z.mean("particle").values)


def test_dask_distributed_local_cluster(dump_path):
    distributed = pytest.importorskip("distributed")
    path, ds0 = dump_path
    with (
        distributed.LocalCluster(
            n_workers=1, threads_per_worker=2, processes=False, dashboard_address=":0"
        ) as cluster,
        distributed.Client(cluster),
    ):
        ds = xr.open_dataset(path, engine="liggghts", chunks={"frame": 3})
        total = ds.vx.sum().compute()
    np.testing.assert_allclose(float(total), float(ds0.vx.sum()))


def test_engine_guess_and_drop_variables(dump_path):
    path, _ = dump_path
    ds = xr.open_dataset(path, drop_variables=["fx", "fy"])  # engine guessed from content
    assert "fx" not in ds and "fz" in ds
    assert backend.LiggghtsBackendEntrypoint().guess_can_open(path)
    assert not backend.LiggghtsBackendEntrypoint().guess_can_open(__file__)


def test_align_id_and_row(dump_path):
    path, ds0 = dump_path
    by_id = granxr.open_trajectory(path)
    assert by_id.particle.attrs["cf_role"] == "trajectory_id"
    np.testing.assert_array_equal(by_id.particle.values, np.arange(1, 31))
    track = by_id.x.sel(particle=30)
    assert np.isnan(track.values[:5]).all() and not np.isnan(track.values[5])
    by_row = granxr.open_trajectory(path, align="row")
    assert by_row.sizes["particle"] == 30 and "id" in by_row.data_vars
    ids = by_row["id"].values[1]
    assert sorted(ids[ids > 0].tolist()) == list(range(1, 11))
    with pytest.raises(ValueError, match="align"):
        granxr.open_trajectory(path, align="nope")


def test_time_from_dt_and_from_log(tmp_path, data_dir):
    ds = make_trajectory(3, 2, seed=0)
    path = write_dump(ds, tmp_path / "t.dump")
    assert "time" not in granxr.open_trajectory(path).coords
    timed = granxr.open_trajectory(path, dt=2e-5)
    np.testing.assert_allclose(timed.time.values, [0.0, 0.02])
    assert timed.time.attrs["units"] == "s"
    stream = granxr.open_trajectory(data_dir / "traj/insert_stream/dump.stream")
    assert stream.time.values[0] == pytest.approx(5000 * 1e-5)  # timestep 0.00001 in the log


# ---------------------------------------------------------------------------
# sidecar index


def test_sidecar_reused_invalidated_and_refreshed(tmp_path, monkeypatch):
    ds = make_trajectory(5, 2, seed=3)
    path = write_dump(ds, tmp_path / "s.dump")
    side = sidecar.sidecar_path(path)
    index_mod._MEMORY.clear()
    scans = []
    real = dump_scan.scan_file
    monkeypatch.setattr(dump_scan, "scan_file", lambda *a: scans.append(1) or real(*a))
    granxr.open_trajectory(path)
    assert os.path.exists(side) and len(scans) == 1
    index_mod._MEMORY.clear()
    granxr.open_trajectory(path)
    assert len(scans) == 1  # from the sidecar
    with np.load(side, allow_pickle=False) as npz:
        assert "offsets" in npz.files
    write_dump(make_trajectory(5, 3, seed=3), path)  # the file changes: size/mtime differ
    index_mod._MEMORY.clear()
    assert granxr.open_trajectory(path).sizes["frame"] == 3 and len(scans) == 2
    granxr.open_trajectory(path, refresh_index=True)
    assert len(scans) == 3
    (tmp_path / os.path.basename(side)).write_bytes(b"not an npz")
    index_mod._MEMORY.clear()
    assert granxr.open_trajectory(path).sizes["frame"] == 3 and len(scans) == 4


@pytest.mark.skipif(os.geteuid() == 0, reason="root can write to read-only folders")
def test_read_only_folder_keeps_index_in_memory(tmp_path):
    folder = tmp_path / "ro"
    folder.mkdir()
    path = write_dump(make_trajectory(4, 2, seed=0), folder / "r.dump")
    folder.chmod(stat.S_IRUSR | stat.S_IXUSR)
    try:
        ds = granxr.open_trajectory(path)
        assert ds.sizes["frame"] == 2
        assert not os.path.exists(sidecar.sidecar_path(path))
    finally:
        folder.chmod(stat.S_IRWXU)


def test_save_failure_falls_back_to_memory(tmp_path, monkeypatch):
    # what a read-only folder does (also when running as root): mkstemp fails
    path = write_dump(make_trajectory(4, 2, seed=0), tmp_path / "m.dump")

    def refuse(*args, **kwargs):
        raise PermissionError("read-only")

    import granxr._atomic

    monkeypatch.setattr(granxr._atomic.tempfile, "mkstemp", refuse)
    index_mod._MEMORY.clear()
    ds = granxr.open_trajectory(path)
    assert ds.sizes["frame"] == 2 and not os.path.exists(sidecar.sidecar_path(path))
    assert granxr.open_trajectory(path).sizes["frame"] == 2  # in-memory index reused


def test_concurrent_index_builders(tmp_path):
    from concurrent.futures import ThreadPoolExecutor

    path = write_dump(make_trajectory(50, 5, seed=1), tmp_path / "c.dump")
    with ThreadPoolExecutor(4) as pool:
        results = list(
            pool.map(lambda _: index_mod.index_file(path, refresh=True).n_frames, range(8))
        )
    assert results == [5] * 8
    assert sidecar.load(path, os.stat(path)).n_frames == 5
    leftovers = [p for p in os.listdir(tmp_path) if p.endswith(".tmp")]
    assert leftovers == []
