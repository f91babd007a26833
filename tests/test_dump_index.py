"""Regression tests of the dump frame index and its sidecar (docs/reliability.md known issues).

Each test failed before its fix: damaged or inconsistent sidecars, a partial next header, a file
shrinking while it is indexed, index memory, the newest file of a series, the exact triclinic
round trip, CF string coordinates and the NetCDF ``overwrite`` default.
"""

from __future__ import annotations

import json
import os
import tracemalloc
import warnings
from pathlib import Path

import numpy as np
import pytest
import xarray as xr

import granxr
from granxr.errors import DumpFormatError
from granxr.io.dump import index as gindex
from granxr.io.dump import model as dump_model
from granxr.io.dump import scan as dump_scan
from granxr.io.dump import sidecar
from granxr.io.dump.index import TruncatedFrameWarning, index_file, sidecar_path
from granxr.testing import make_trajectory, write_dump


def _forget():
    gindex._MEMORY.clear()


@pytest.fixture
def dump(tmp_path) -> Path:
    ds = make_trajectory(n_particles=20, n_frames=4, seed=5, insert_over_time=True)
    path = tmp_path / "t.dump"
    ds.gran.to_dump(path)
    return path


def _rebuilt(path: Path, monkeypatch) -> gindex.FileIndex:
    """Index ``path`` again from its sidecar, counting scans: it must be rebuilt, not raise."""
    _forget()
    scans = []
    real = dump_scan.scan_file
    monkeypatch.setattr(dump_scan, "scan_file", lambda *a: scans.append(1) or real(*a))
    idx = index_file(path)
    assert scans == [1], "the damaged sidecar was trusted"
    return idx


def _rewrite_sidecar(path: Path, **changes) -> None:
    side = sidecar_path(path)
    with np.load(side, allow_pickle=False) as npz:
        content = {name: npz[name] for name in npz.files}
    content.update(changes)
    with open(side, "wb") as fh:
        np.savez(fh, **content)


# --- 1. truncated sidecar ----------------------------------------------------------------------


@pytest.mark.parametrize("size", [0, 22, 200, -100])
def test_truncated_sidecar_is_rebuilt(dump, monkeypatch, size):
    expected = index_file(dump)
    side = Path(sidecar_path(dump))
    data = side.read_bytes()
    side.write_bytes(data[:size] if size >= 0 else data[:size])
    idx = _rebuilt(dump, monkeypatch)
    np.testing.assert_array_equal(idx.offsets, expected.offsets)
    _forget()
    assert sidecar.load(str(dump), dump.stat()) is not None  # and it was written again


# --- 2. metadata of the wrong structure --------------------------------------------------------


def _meta(path: Path) -> dict:
    with np.load(sidecar_path(path), allow_pickle=False) as npz:
        return json.loads(str(npz["meta"]))


@pytest.mark.parametrize(
    "meta",
    [
        [1, 2],
        5,
        "text",
        None,
        "drop:compression",
        "drop:kind",
        "set:columns=7",
        "set:kind=ROWS",
        "set:version=true",
        "set:size=1.5",
    ],
)
def test_sidecar_meta_of_the_wrong_structure_is_rebuilt(dump, monkeypatch, meta):
    index_file(dump)
    if isinstance(meta, str) and meta.startswith(("drop:", "set:")):
        good = _meta(dump)
        action, _, what = meta.partition(":")
        if action == "drop":
            del good[what]
        else:
            key, _, value = what.partition("=")
            good[key] = json.loads(value) if value not in ("ROWS",) else value
        meta = good
    _rewrite_sidecar(dump, meta=np.array(json.dumps(meta)))
    assert _rebuilt(dump, monkeypatch).n_frames == 4


# --- 3. arrays that do not belong to the file ---------------------------------------------------


def test_sidecar_with_other_ids_is_not_trusted(dump, monkeypatch):
    expected = index_file(dump)
    _rewrite_sidecar(dump, ids=np.arange(100, 120, dtype=np.int64))
    idx = _rebuilt(dump, monkeypatch)
    np.testing.assert_array_equal(idx.ids, expected.ids)
    _forget()
    ds = granxr.open_trajectory(dump, dt=1e-5)
    np.testing.assert_array_equal(ds.particle.values, np.arange(1, 21))


@pytest.mark.parametrize(
    "name, bad",
    [
        ("counts", lambda a: a + 1),
        ("counts", lambda a: -a),
        ("offsets", lambda a: a[::-1].copy()),
        ("offsets", lambda a: a + 10**9),
        ("ends", lambda a: a + 10**9),
        ("ids", lambda a: a[::-1].copy()),
        ("ids", lambda a: np.repeat(a, 2)),
        ("ids", lambda a: a.astype(np.float64)),
        ("timesteps", lambda a: a[:-1]),
        ("box", lambda a: a.reshape(-1)),
        ("box", lambda a: np.full_like(a, np.nan)),
        ("first_lines", lambda a: a.astype(np.int32)),
        ("headers", lambda a: a + 3),
        ("timesteps", lambda a: a + 5),  # consistent shapes: only the digest sees it
    ],
)
def test_sidecar_with_inconsistent_arrays_is_rebuilt(dump, monkeypatch, name, bad):
    expected = index_file(dump)
    _rewrite_sidecar(dump, **{name: bad(getattr(expected, name))})
    idx = _rebuilt(dump, monkeypatch)
    for field in sidecar.ARRAYS:
        np.testing.assert_array_equal(getattr(idx, field), getattr(expected, field))


def test_same_size_and_mtime_other_content_is_detected(dump, monkeypatch):
    index_file(dump)
    st = dump.stat()
    data = dump.read_bytes()
    other = data.replace(b"ITEM: TIMESTEP\n1000\n", b"ITEM: TIMESTEP\n7777\n")
    assert len(other) == len(data) and other != data
    dump.write_bytes(other)
    os.utime(dump, ns=(st.st_atime_ns, st.st_mtime_ns))
    assert (dump.stat().st_size, dump.stat().st_mtime_ns) == (st.st_size, st.st_mtime_ns)
    assert _rebuilt(dump, monkeypatch).timesteps[1] == 7777


# --- 4. partial next header ---------------------------------------------------------------------


@pytest.mark.parametrize("cut", range(1, 14))
def test_partial_next_header_keeps_the_complete_frames(tmp_path, cut):
    ds = make_trajectory(n_particles=5, n_frames=2, seed=1)
    path = tmp_path / "p.dump"
    ds.gran.to_dump(path)
    with open(path, "ab") as fh:
        fh.write(b"ITEM: TIMESTEP"[:cut])
    with granxr.set_options(index_cache=False):
        with pytest.warns(TruncatedFrameWarning, match="incomplete"):
            idx = index_file(path)
    assert idx.n_frames == 2
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", TruncatedFrameWarning)
        back = granxr.open_trajectory(path, dt=1e-5).load()
    np.testing.assert_array_equal(back.x.values, ds.x.values)


# --- 5. a file shrinking while it is indexed ----------------------------------------------------


class _Shrinking:
    """A file object whose file is cut to 1000 bytes after its first read."""

    def __init__(self, fh, path):
        self.fh, self.path, self.reads = fh, path, 0

    def readinto(self, view):
        self.reads += 1
        if self.reads == 2:
            os.truncate(self.path, 1000)
        return self.fh.readinto(view)


def test_file_shrinking_while_indexed_is_an_error_not_a_crash(tmp_path, monkeypatch):
    ds = make_trajectory(n_particles=2000, n_frames=6, seed=2)
    path = tmp_path / "s.dump"
    ds.gran.to_dump(path)
    real = dump_scan._Window.__init__
    monkeypatch.setattr(dump_scan, "_BLOCK", 4096)

    def shrinking(self, fh, size, name):
        real(self, _Shrinking(fh, name), size, name)

    monkeypatch.setattr(dump_scan._Window, "__init__", shrinking)
    with pytest.raises(DumpFormatError, match="changed while being read"):
        index_file(path, refresh=True)


@pytest.mark.timeout(120)
def test_concurrent_truncation_in_a_subprocess_does_not_kill_python(tmp_path):
    """The reproducer with a real thread truncating the file (was SIGBUS with mmap)."""
    import subprocess
    import sys

    script = f"""
import os, threading, time, warnings
import granxr
from granxr.errors import DumpFormatError
from granxr.io.dump.index import index_file
from granxr.testing import make_trajectory, write_dump
path = {str(tmp_path / "big.dump")!r}
make_trajectory(n_particles=20000, n_frames=40, seed=3).gran.to_dump(path)
threading.Thread(target=lambda: (time.sleep(0.05), os.truncate(path, 1000))).start()
try:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        with granxr.set_options(index_cache=False):
            index_file(path)
    print("indexed")
except DumpFormatError as exc:
    print("error", exc)
"""
    proc = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True)
    assert proc.returncode == 0, (proc.returncode, proc.stderr[-2000:])
    assert proc.stdout.split()[0] in ("indexed", "error")


# --- 6. index memory ----------------------------------------------------------------------------


def test_index_memory_does_not_grow_with_frames(tmp_path, monkeypatch):
    """The union of ids is folded frame by frame: peak memory is about one frame, not all."""
    monkeypatch.setattr(dump_scan, "_BLOCK", 1 << 16)  # read blocks smaller than these files
    n = 20000
    peaks = {}
    for frames in (4, 40):
        ds = make_trajectory(n_particles=n, n_frames=frames, seed=0, columns=["x"])
        path = tmp_path / f"m{frames}.dump"
        ds.gran.to_dump(path, fmt="%g")
        with granxr.set_options(index_cache=False):
            tracemalloc.start()
            idx = index_file(path)
            peaks[frames] = tracemalloc.get_traced_memory()[1]
            tracemalloc.stop()
        assert idx.n_frames == frames and len(idx.ids) == n
    # 36 more frames of ids kept would be 36 * 8 * n = 5.8 MB more
    assert peaks[40] - peaks[4] < 8 * n * 6, peaks


@pytest.mark.parametrize("seed", range(5))
def test_running_union_equals_the_sorted_union(seed):
    rng = np.random.default_rng(seed)
    sets = [np.unique(rng.integers(0, 500, rng.integers(0, 300))) for _ in range(30)]
    expected = np.unique(np.concatenate(sets))
    np.testing.assert_array_equal(dump_model.union(sets), expected)
    assert dump_model.union(sets).dtype == np.int64


# --- 7. newest file of a series -----------------------------------------------------------------


@pytest.mark.parametrize(
    "newest", [b"", b"ITEM: TIM", b"ITEM: TIMESTEP\n", b"ITEM: TIMESTEP\n4000\nITEM: NUMB"]
)
def test_newest_file_of_a_series_without_a_frame_is_left_out(tmp_path, newest):
    ds = make_trajectory(n_particles=4, n_frames=3, seed=0)
    granxr.testing.write_dump_per_frame(ds, str(tmp_path / "dump.*.liggghts"))
    (tmp_path / "dump.4000.liggghts").write_bytes(newest)
    with pytest.warns(TruncatedFrameWarning, match="dump.4000.liggghts"):
        back = granxr.open_trajectory(str(tmp_path / "dump.*.liggghts"), dt=1e-5)
    assert back.timestep.values.tolist() == [0, 1000, 2000]
    np.testing.assert_array_equal(back.x.values, ds.x.values)


@pytest.mark.parametrize("content", [b"", b"ITEM: TIM"])
def test_empty_middle_file_of_a_series_is_still_an_error(tmp_path, content):
    ds = make_trajectory(n_particles=4, n_frames=3, seed=0)
    files = granxr.testing.write_dump_per_frame(ds, str(tmp_path / "dump.*.liggghts"))
    Path(files[1]).write_bytes(content)
    with pytest.raises(DumpFormatError, match=Path(files[1]).name):
        granxr.open_trajectory(str(tmp_path / "dump.*.liggghts"), dt=1e-5)


def test_a_single_empty_file_is_still_an_error(tmp_path):
    path = tmp_path / "e.dump"
    path.write_bytes(b"")
    with pytest.raises(DumpFormatError, match="empty file"):
        granxr.open_trajectory(path)


# --- 10. NetCDF writers refuse an existing file unless asked ------------------------------------


@pytest.mark.parametrize("convention", ["cf", "amber"])
def test_to_netcdf_refuses_an_existing_file_by_default(tmp_path, convention):
    from granxr.io.export.netcdf import to_netcdf

    ds = make_trajectory(n_particles=3, n_frames=2, seed=0)
    path = tmp_path / "a.nc"
    path.write_bytes(b"precious")
    kwargs = {"progress": False} if convention == "amber" else {}
    with pytest.raises(FileExistsError, match="overwrite=True"):
        to_netcdf(ds, path, convention=convention, **kwargs)
    assert path.read_bytes() == b"precious"
    to_netcdf(ds, path, convention=convention, overwrite=True, **kwargs)
    assert path.read_bytes()[:4] == b"\x89HDF" or path.read_bytes()[:3] == b"CDF"


def test_convert_refuses_an_existing_file_by_default(tmp_path):
    from granxr.io.export.netcdf import convert

    src = write_dump(make_trajectory(n_particles=3, n_frames=2, seed=0), tmp_path / "a.dump")
    out = tmp_path / "a.nc"
    out.write_bytes(b"precious")
    with pytest.raises(FileExistsError):
        convert(src, out, progress=False)
    assert out.read_bytes() == b"precious"
    convert(src, out, progress=False, overwrite=True)
    with xr.open_dataset(out) as back:
        assert back.sizes["frame"] == 2


def test_cli_convert_needs_overwrite_to_replace(tmp_path, capsys):
    from granxr.cli import main

    src = write_dump(make_trajectory(n_particles=3, n_frames=2, seed=0), tmp_path / "a.dump")
    out = tmp_path / "a.nc"
    assert main(["convert", str(src), str(out), "-q"]) == 0
    before = out.read_bytes()
    capsys.readouterr()
    assert main(["convert", str(src), str(out), "-q"]) == 1
    err = capsys.readouterr().err
    assert "exists" in err and "--overwrite" in err
    assert out.read_bytes() == before
    assert main(["convert", str(src), str(out), "-q", "--overwrite"]) == 0


# --- 9. CF NetCDF: label coordinates as fixed-length char arrays ------------------------------


def test_cf_netcdf_label_coordinates_are_char_arrays(tmp_path):
    import netCDF4

    from granxr.io.export.netcdf import to_netcdf

    ds = make_trajectory(n_particles=5, n_frames=3, seed=2, tilt=(1e-3, -2e-4, 5e-4))
    path = tmp_path / "c.nc"
    to_netcdf(ds, path)
    with netCDF4.Dataset(path) as nc:
        for name in ("spatial", "tilt"):
            var = nc.variables[name]
            assert var.dtype == np.dtype("S1"), (name, var.dtype)  # not vlen str (CF 2.2)
            assert var.dimensions[0] == name and var.dimensions[1].startswith("string")
            assert var._Encoding == "utf-8"
    with xr.open_dataset(path) as back:
        xr.testing.assert_identical(back.load(), ds)
        assert back.spatial.values.tolist() == ["x", "y", "z"]
    # and written again from what was read
    with xr.open_dataset(path) as back:
        to_netcdf(back, tmp_path / "again.nc")
    with xr.open_dataset(tmp_path / "again.nc") as again:
        xr.testing.assert_identical(again.load(), ds)


# --- 8. exact triclinic round trip --------------------------------------------------------------


@pytest.mark.parametrize(
    "tilt, hi",
    [
        ((5e-4, 1e-12, 0.0), 0.01),  # no float64 bound gives 0.01 back: exact decimal written
        ((-3e-3, 2e-3, 1e-3), 0.01),
        ((2.9e-3, 2.9e-3, -2.9e-3), 0.0155),  # the bound crosses into the next binade
        ((1e-3, 0.0, 0.0), 0.01),
    ],
)
def test_triclinic_box_round_trip_is_exact(tmp_path, tilt, hi):
    ds = make_trajectory(n_particles=3, n_frames=2, seed=4, tilt=tilt)
    ds["box_hi"] = xr.full_like(ds.box_hi, hi)
    ds["box_lo"] = xr.full_like(ds.box_lo, -hi / 3)
    path = tmp_path / "tri.dump"
    ds.gran.to_dump(path)
    back = granxr.open_trajectory(path, dt=1e-5)
    for name in ("box_lo", "box_hi", "box_tilt"):
        np.testing.assert_array_equal(back[name].values, ds[name].values, err_msg=name)


def test_exact_bound_reader_and_writer_agree():
    from granxr.io.dump.text import _unshift
    from granxr.io.dump.write import _bound_text

    rng = np.random.default_rng(1)
    for _ in range(2000):
        value = float(rng.uniform(-0.02, 0.02))
        shift = float(rng.uniform(-3e-3, 3e-3)) * float(rng.integers(0, 2))
        text = _bound_text(value, shift, "%.17g")
        assert _unshift(text.encode(), float(text), shift) == value, (value, shift, text)
