"""Text/binary dump quirks (liggghts-formats §4.1) and bad input, on synthetic files."""

from __future__ import annotations

import bz2
import gzip
import warnings
from pathlib import Path

import numpy as np
import pytest
import xarray as xr

import granxr
from granxr.errors import DumpFormatError
from granxr.io.dump import read_frame, read_local
from granxr.io.dump import text as dump
from granxr.io.dump.index import TruncatedFrameWarning, index_file
from granxr.io.export.netcdf import to_netcdf
from granxr.testing import (
    INT_FILL,
    make_trajectory,
    write_bin_dump,
    write_dump,
    write_dump_per_frame,
    write_dump_per_proc,
    write_local_dump,
)

HEADER = (
    "ITEM: TIMESTEP\n{step}\nITEM: NUMBER OF ATOMS\n{n}\nITEM: BOX BOUNDS ff ff ff\n"
    "0 1\n0 1\n0 1\nITEM: ATOMS {cols} \n"
)


def _text(frames, cols="id type x y z"):
    out = []
    for step, rows in frames:
        out.append(HEADER.format(step=step, n=len(rows), cols=cols))
        out.extend(r + " \n" for r in rows)
    return "".join(out)


def _write(tmp_path, text, name="t.dump"):
    path = tmp_path / name
    path.write_text(text)
    return path


# ---------------------------------------------------------------------------
# the parser against its reference


@pytest.mark.parametrize("seed", range(4))
def test_c_kernel_matches_python_reference(seed):
    _needs_kernel()
    rng = np.random.default_rng(seed)
    values = rng.normal(0, 10.0 ** rng.integers(-12, 12, (50, 6)), (50, 6))
    values[0, 0] = -0.0
    fmts = ["%g", "%.17g", "%.12e", "%.3f", "%d", "%+.5E"]
    lines = []
    for row in values:
        lines.append(
            " ".join(f % v if f != "%d" else str(int(v)) for f, v in zip(fmts, row, strict=True))
            + " "
        )
    data = ("\n".join(lines) + "\n").encode()
    cols = [f"c{k}" for k in range(6)]
    fast = dump.parse_rows(data, 50, cols, cols[::2], engine="c")
    slow = dump.parse_rows(data, 50, cols, cols[::2], engine="python")
    for name in cols[::2]:
        np.testing.assert_array_equal(fast[name], slow[name])
        assert np.array_equal(np.signbit(fast[name]), np.signbit(slow[name]))
    exact = [float(t) for t in data.split()[1::6]]  # %.17g column parsed by float()
    np.testing.assert_array_equal(dump.parse_rows(data, 50, cols, ["c1"])["c1"], exact)


def _random_rows(seed, nrows=50, blank=True):
    rng = np.random.default_rng(seed)
    values = rng.normal(0, 10.0 ** rng.integers(-12, 12, (nrows, 6)), (nrows, 6))
    values[0, 0] = -0.0
    fmts = ["%g", "%.17g", "%.12e", "%.3f", "%d", "%+.5E"]
    lines = [
        " ".join(f % v if f != "%d" else str(int(v)) for f, v in zip(fmts, row, strict=True))
        + " \t\r"
        for row in values
    ]
    if blank:
        lines.insert(nrows // 2, "   ")  # blank lines are ignored by every engine
    return ("\n".join(lines) + "\n\n").encode()


@pytest.mark.parametrize("validate", [True, False])
@pytest.mark.parametrize("seed", range(4))
def test_plain_engine_matches_python_reference(seed, validate):
    data = _random_rows(seed)
    cols = [f"c{k}" for k in range(6)]
    for wanted in (cols, cols[1::2], ["c0"]):
        plain = dump.parse_rows(data, 50, cols, wanted, engine="plain", validate=validate)
        slow = dump.parse_rows(data, 50, cols, wanted, engine="python")
        for name in wanted:
            np.testing.assert_array_equal(plain[name], slow[name])
            assert np.array_equal(np.signbit(plain[name]), np.signbit(slow[name]))
    with pytest.raises(ValueError, match="engine"):
        dump.parse_rows(data, 50, cols, cols, engine="fast")


BAD_BLOCKS = [
    (b"1 2 3\n4 5\n", "expected 3 values, found 2"),
    (b"1 2 3\n4 5 6 7\n", "expected 3 values, found 4"),
    (b"1 2 3 4\n5 6\n", "expected 3 values, found 4"),  # right total, wrong rows
    (b"1 2 3\n4 5 1e\n", "cannot read '1e'"),
    (b"1 2 3\n4 5 1_0\n", "cannot read '1_0'"),
    (b"1 2 3\n4 5 --1\n", "cannot read '--1'"),
    (b"1 2 3\n4 5 1.2.3\n", "cannot read '1.2.3'"),
    (b"1 2 3\n4 5 nan\n", "non-finite value 'nan'"),
    (b"1 2 3\n4 5 Infinity\n", "non-finite value 'Infinity'"),
    (b"1 2 3\n", "NUMBER OF ATOMS/ENTRIES is 2 but the frame has 1 rows"),
    (b"1 2 3\n4 5 6\n7 8 9\n", "more rows"),
]


@pytest.mark.parametrize(("block", "match"), BAD_BLOCKS)
def test_every_engine_reports_the_same_error(block, match):
    engines = ["plain", "python", None] + (["c"] if dump._kernel() is not None else [])
    messages = set()
    for engine in engines:
        with pytest.raises(DumpFormatError, match=match) as info:
            dump.parse_rows(
                block,
                2,
                ["a", "b", "c"],
                ["a", "c"],
                path="t.dump",
                frame=3,
                line=10,
                engine=engine,
            )
        messages.add(str(info.value))
    assert len(messages) == 1


def test_a_small_dump_reads_its_first_frame_without_numba(tmp_path):
    import subprocess
    import sys

    ds = make_trajectory(200, 3, seed=2)
    path = write_dump(ds, tmp_path / "small.dump")
    code = (
        "import sys, granxr; ds = granxr.open_trajectory(sys.argv[1]); "
        "v = ds.isel(frame=-1).load(); "
        "print('numba' in sys.modules, float(v.x.sum()))"
    )
    out = subprocess.run(
        [sys.executable, "-c", code, str(path)], capture_output=True, text=True, check=True
    )
    loaded, total = out.stdout.split()
    assert loaded == "False"
    assert float(total) == float(ds.x.isel(frame=-1).sum())


# ---------------------------------------------------------------------------
# §4.1 quirks


def test_label_duplicates_and_compute_fix_variable_columns(tmp_path):
    text = (
        "ITEM: TIMESTEP\n1000\nITEM: LABEL\nmy run\nITEM: NUMBER OF ATOMS\n2\n"
        "ITEM: BOX BOUNDS pp pp fm\n-0.5 0.1\n-0.2 0.2\n-0.4 0.15\n"
        "ITEM: ATOMS id type type x c_str[1] f_avgv[2] f_Temp[0] v_e element \n"
        "2 1 1 0.5 1e-3 -2 300 7 Glass \n1 2 2 0.25 2e-3 -3 301 8 Steel \n"
    )
    path = _write(tmp_path, text)
    ds = granxr.open_trajectory(path)
    assert list(ds.data_vars)[:7] == [
        "type",
        "x",
        "c_str[1]",
        "f_avgv[2]",
        "f_Temp[0]",
        "v_e",
        "element",
    ]
    assert ds.attrs["label"] == "my run" and ds.attrs["boundary"] == "pp pp fm"
    assert ds.type.dtype == np.int32 and ds.type.sel(particle=1).item() == 2
    assert ds["f_avgv[2]"].sel(particle=2).item() == -2.0
    assert ds["element"].sel(particle=[1, 2]).values.tolist() == [["Steel", "Glass"]]
    assert "units" not in ds["c_str[1]"].attrs and ds.x.attrs["units"] == "m"
    np.testing.assert_array_equal(ds.box_lo.values[0], [-0.5, -0.2, -0.4])


@pytest.mark.parametrize("boundary", ["pp pp pp", "ff ff ff", "mm mm mm", "pp pp fm", "ss fs mp"])
def test_boundary_letters(tmp_path, boundary):
    ds = make_trajectory(5, 2, seed=1, boundary=boundary)
    path = write_dump(ds, tmp_path / "b.dump")
    back = granxr.open_trajectory(path)
    assert back.attrs["boundary"] == boundary


def test_triclinic_and_periodic(tmp_path):
    ds = make_trajectory(8, 3, seed=2, boundary="pp pp ff", tilt=(0.002, -0.001, 0.0005))
    path = write_dump(ds, tmp_path / "tri.dump")
    with open(path) as fh:
        assert fh.read().splitlines()[4] == "ITEM: BOX BOUNDS xy xz yz pp pp ff"
    back = granxr.open_trajectory(path)
    np.testing.assert_allclose(back.box_tilt.values, ds.box_tilt.values, rtol=0, atol=0)
    np.testing.assert_allclose(back.box_lo.values, ds.box_lo.values, rtol=0, atol=1e-17)
    np.testing.assert_allclose(back.box_hi.values, ds.box_hi.values, rtol=0, atol=1e-17)
    assert back.box_tilt.dims == ("frame", "tilt")
    np.testing.assert_array_equal(back.ix.values, ds.ix.values)
    assert "box_tilt" not in granxr.open_trajectory(
        write_dump(make_trajectory(3, 1), tmp_path / "o")
    )


def test_unsorted_rows_and_changing_n_including_zero_and_decrease(tmp_path):
    text = _text(
        [
            (0, []),
            (100, ["3 1 0.3 0 0", "1 1 0.1 0 0"]),
            (200, ["2 2 0.2 0 0", "1 1 0.11 0 0", "3 1 0.33 0 0"]),
            (300, ["3 1 0.333 0 0"]),
        ]
    )
    ds = granxr.open_trajectory(_write(tmp_path, text))
    assert ds.natoms.values.tolist() == [0, 2, 3, 1]
    assert ds.particle.values.tolist() == [1, 2, 3]
    np.testing.assert_array_equal(ds.x.sel(particle=3).values, [np.nan, 0.3, 0.33, 0.333])
    assert ds.type.values[0].tolist() == [INT_FILL] * 3
    assert ds.type.encoding["_FillValue"] == INT_FILL
    row = granxr.open_trajectory(_write(tmp_path, text, "r.dump"), align="row")
    assert row.sizes["particle"] == 3
    assert row["id"].values[2].tolist() == [2, 1, 3] and row["id"].values[3, 1] == INT_FILL
    assert row.x.values[3].tolist()[0] == 0.333 and np.isnan(row.x.values[3, 1])


def test_shuffled_synthetic_matches_original(tmp_path):
    ds = make_trajectory(40, 4, seed=3, insert_over_time=True, boundary="pp pp fm")
    path = write_dump(ds, tmp_path / "s.dump", shuffle=True)
    back = granxr.open_trajectory(path, dt=1e-5).load()
    for name in ds.data_vars:
        np.testing.assert_array_equal(back[name].values, ds[name].values)
    np.testing.assert_array_equal(back.natoms.values, ds.natoms.values)


@pytest.mark.parametrize("pad", [0, 6])
def test_one_file_per_frame_natural_sort(tmp_path, pad):
    ds = make_trajectory(6, 12, seed=4, steps_per_frame=500)
    write_dump_per_frame(ds, tmp_path / "dump.*.liggghts", pad=pad)
    back = granxr.open_trajectory(str(tmp_path / "dump.*.liggghts"))
    assert back.timestep.values.tolist() == list(range(0, 6000, 500))  # 500 before 1000
    np.testing.assert_array_equal(back.x.values, ds.x.values)


def test_one_file_per_processor_merged(tmp_path):
    ds = make_trajectory(30, 2, seed=5)
    files = write_dump_per_proc(ds, tmp_path / "dump.%.*.txt", n_procs=2, empty_proc=True)
    assert len(files) == 6  # 3 ranks (one owns nothing and still writes N=0) x 2 frames
    back = granxr.open_trajectory(str(tmp_path / "dump.%.*.txt"))
    assert back.sizes["frame"] == 2 and back.natoms.values.tolist() == [30, 30]
    np.testing.assert_array_equal(back.y.values, ds.y.values)


@pytest.mark.parametrize("suffix", [".gz", ".bz2"])
def test_compressed_input(tmp_path, suffix):
    ds = make_trajectory(10, 3, seed=6)
    path = write_dump(ds, tmp_path / f"c.dump{suffix}", shuffle=True)
    with open(path, "rb") as fh:
        assert fh.read(2) in (b"\x1f\x8b", b"BZ")
    back = granxr.open_trajectory(path)
    np.testing.assert_array_equal(back.vz.values, ds.vz.values)
    assert xr.open_dataset(path, engine="liggghts").sizes["frame"] == 3


def test_binary_dump_with_columns_from_caller_or_deck(tmp_path, data_dir):
    ds = make_trajectory(12, 3, seed=7, tilt=(0.001, 0, 0), boundary="pp ff mm")
    cols = ["id", "type", "x", "y", "z", "radius"]
    path = write_bin_dump(ds, tmp_path / "d.bin", columns=cols, n_chunks=2)
    back = granxr.open_trajectory(path, columns=cols)
    np.testing.assert_array_equal(back.z.values, ds.z.values)
    np.testing.assert_array_equal(back.type.values, ds.type.values)
    assert back.attrs["boundary"] == "pp ff mm" and "box_tilt" in back
    fresh = write_bin_dump(ds, tmp_path / "e.bin", columns=cols)
    with pytest.raises(DumpFormatError, match="column names"):
        granxr.open_trajectory(fresh)
    # the corpus .bin: names from the deck beside it (dump dbin ... id type x y z radius)
    real = granxr.open_trajectory(data_dir / "traj/insert_stream/dump.stream.bin")
    text = granxr.open_trajectory(data_dir / "traj/insert_stream/dump.stream")
    assert real.timestep.values.tolist() == [50000, 100000]
    assert real.natoms.values.tolist() == [600, 1200]
    np.testing.assert_allclose(real.box_lo.values[1], [-1.0, -1.0, -4.583759], atol=1e-6)
    last = text.isel(frame=-1)
    np.testing.assert_allclose(real.x.isel(frame=1).values, last.x.values, rtol=1e-5, atol=1e-6)


def test_binary_and_text_index_check_ids_the_same_way(tmp_path):
    # was: a .bin frame with the same id twice was indexed without a word (text: refused)
    ds = make_trajectory(3, 2, seed=1).assign_coords(particle=[4, 4, 9])
    cols = ["id", "x", "y", "z"]
    path = write_bin_dump(ds, tmp_path / "dup.bin", columns=cols)
    with pytest.raises(DumpFormatError, match="dup.bin frame 0.*duplicate atom ids"):
        granxr.open_trajectory(path, columns=cols)


def test_local_dump_machinery(tmp_path, data_dir):
    path = write_local_dump(tmp_path / "p.local", n_frames=3, seed=2)
    frames = read_local(path)
    assert [f.values.shape for f in frames] == [(0, 32), (5, 32), (10, 32)]
    assert frames[2].columns[12] == "c_pgl[13]" and frames[1].timestep == 5000
    real = read_local(
        data_dir / "traj/contactModels/pairs.local", columns=["c_pgl[13]", "c_pgl[14]"]
    )
    assert [len(f.values) for f in real] == [0, 159, 750]  # MANIFEST: 0:0, 5000:159, 10000:750
    ids = real[2].values
    assert (ids == np.round(ids)).all() and ids.min() >= 1
    with pytest.raises(ValueError, match="dump local"):
        granxr.open_trajectory(path)


def test_read_frame_projection(tmp_path):
    ds = make_trajectory(5, 3, seed=8)
    path = write_dump(ds, tmp_path / "f.dump")
    frame = read_frame(path, -1, columns=["radius"])
    assert frame.timestep == 2000 and list(frame.values) == ["radius"]
    np.testing.assert_array_equal(frame.values["radius"], ds.radius.values[-1])


# ---------------------------------------------------------------------------
# truncated last frame (a run still writing)


def test_truncated_last_frame_warns_and_is_dropped(tmp_path):
    ds = make_trajectory(20, 3, seed=9)
    path = write_dump(ds, tmp_path / "live.dump", fmt="%g")
    with open(path) as fh:
        full = fh.read()
    cut = full[: full.rfind("\n", 0, len(full) - 30)]  # mid-row of the last frame
    (tmp_path / "live.dump").write_text(cut)
    with pytest.warns(TruncatedFrameWarning, match="incomplete"):
        live = granxr.open_trajectory(path)
    assert live.sizes["frame"] == 2
    (tmp_path / "live.dump").write_text(full)  # the run wrote the rest
    assert granxr.open_trajectory(path).sizes["frame"] == 3
    (tmp_path / "live.dump").write_text(full + "ITEM: TIMESTEP\n30")  # header still being written
    with pytest.warns(TruncatedFrameWarning):
        assert granxr.open_trajectory(path).sizes["frame"] == 3


# ---------------------------------------------------------------------------
# bad input -> DumpFormatError naming file, frame and line

GOOD = ["1 1 0.1 0.2 0.3", "2 1 0.4 0.5 0.6"]


@pytest.mark.parametrize(
    ("rows", "line", "match"),
    [
        (["1 1 0.1 0.2", GOOD[1]], 21, "expected 5 values, found 4"),
        ([GOOD[0], "2 1 0.4 0.5 0.6 0.7"], 22, "expected 5 values, found 6"),
        ([GOOD[0], "2 1 nan 0.5 0.6"], 22, "non-finite value 'nan'"),
        ([GOOD[0], "2 1 0.4 inf 0.6"], 22, "non-finite value 'inf'"),
        ([GOOD[0], "2 1 0.4 0.5 x0.6"], 22, "cannot read 'x0.6'"),
        ([GOOD[0], "2 1 0.4 0.5 0.6abc"], 22, "cannot read"),
    ],
)
def test_bad_rows(tmp_path, rows, line, match):
    text = _text([(0, GOOD), (10, rows)])
    path = _write(tmp_path, text)
    # row lengths are checked when the index is built, values when they are read
    with pytest.raises(DumpFormatError, match=match) as info:
        ds = granxr.open_trajectory(path)
        ds.x.values, ds.y.values, ds.z.values  # noqa: B018
    err = info.value
    assert err.path == str(path) and err.frame == 1 and err.line == line


def test_bad_row_count_detected_on_open(tmp_path):
    text = _text([(0, GOOD), (10, GOOD)]).replace("NUMBER OF ATOMS\n2", "NUMBER OF ATOMS\n3", 1)
    with pytest.raises(DumpFormatError, match="NUMBER OF ATOMS is 3 but the frame has 2 rows") as e:
        granxr.open_trajectory(_write(tmp_path, text))
    assert e.value.frame == 0 and e.value.line == 4


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ("", "empty file"),
        ("hello world\n", "not a LIGGGHTS dump"),
        ("junk\nITEM: TIMESTEP\n0\n", "unexpected text"),
        ("ITEM: TIMESTEP\nabc\nITEM: NUMBER OF ATOMS\n0\n", "timestep is not an integer"),
        (
            HEADER.format(step=0, n=0, cols="id x").replace("0 1\n0 1\n0 1", "0 1\n0\n0 1"),
            "box line 2",
        ),
        (HEADER.format(step=0, n=0, cols="id x").replace("ff ff ff", "fx ff ff"), "boundary"),
        (
            HEADER.format(step=0, n=0, cols="id x").replace("NUMBER OF ATOMS", "NUMBER OF CATS"),
            "NUMBER OF ATOMS",
        ),
    ],
)
def test_bad_files(tmp_path, text, match):
    path = _write(tmp_path, text)
    with pytest.raises(DumpFormatError, match=match) as info:
        granxr.open_trajectory(path)
    assert str(path) in str(info.value)


def test_header_only_file_is_an_error(tmp_path):
    path = _write(tmp_path, "ITEM: TIMESTEP\n0\nITEM: NUMBER OF ATOMS\n")
    with pytest.raises(DumpFormatError, match="no complete"):
        index_file(path)


def test_garbage_ids_and_duplicates(tmp_path):
    text = _text([(0, ["1 1 0 0 0", "1 1 0 0 0"])])
    with pytest.raises(DumpFormatError, match="duplicate atom ids"):
        granxr.open_trajectory(_write(tmp_path, text, "dup.dump"))
    text = _text([(0, ["1 1 0 0 0", "two 1 0 0 0"])])
    with pytest.raises(DumpFormatError, match="cannot read 'two'") as info:
        granxr.open_trajectory(_write(tmp_path, text, "ids.dump"))
    assert info.value.line == 11


@pytest.mark.parametrize("kind", ["gz", "bz2"])
def test_corrupt_compressed(tmp_path, kind):
    data = _text([(0, GOOD)]).encode() * 50
    packed = gzip.compress(data) if kind == "gz" else bz2.compress(data)
    path = tmp_path / f"c.dump.{kind}"
    path.write_bytes(packed[: len(packed) // 2] + b"\x00garbage" * 3)
    with pytest.raises(DumpFormatError, match=f"corrupt {kind}"):
        granxr.open_trajectory(path)


def test_nothing_half_written_on_error(tmp_path, monkeypatch):
    ds = make_trajectory(3, 2, seed=0)
    target = tmp_path / "out.nc"

    def half_then_fail(self, path, *args, **kwargs):
        with open(path, "wb") as fh:
            fh.write(b"CDF half a file")
        raise OSError("disk full")

    monkeypatch.setattr(xr.Dataset, "to_netcdf", half_then_fail)
    with pytest.raises(OSError, match="disk full"):
        to_netcdf(ds, target)
    assert [p.name for p in tmp_path.iterdir()] == []  # no target, no temporary file
    monkeypatch.undo()
    path = write_dump(ds, tmp_path / "ok.dump")
    before = (tmp_path / "ok.dump").read_bytes()
    with pytest.raises(FileExistsError):
        ds.gran.to_dump(path)
    assert (tmp_path / "ok.dump").read_bytes() == before


def test_no_warning_on_clean_open(tmp_path):
    path = write_dump(make_trajectory(4, 2, seed=1), tmp_path / "ok.dump")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        granxr.open_trajectory(path).load()


# ---------------------------------------------------------------------------
# one large frame's rows parsed on several threads


def _needs_kernel():
    # CI builds the C kernel (tests/test_dump_kernel.py fails there when it does not load)
    if dump._kernel() is None:
        pytest.skip("the C row parser is not built (or GRANXR_NO_C_PARSER is set)")


@pytest.mark.parametrize("seed", range(3))
def test_row_chunks_cover_the_frame_and_end_at_line_ends(seed, monkeypatch):
    monkeypatch.setattr(dump, "_CHUNK_MIN_BYTES", 1)
    buf = np.frombuffer(_random_rows(seed, nrows=20), dtype=np.uint8)
    for threads in (1, 2, 3, 4, 7):
        chunks = dump.row_chunks(buf, threads)
        assert 1 <= len(chunks) <= threads
        assert chunks[0][0] == 0 and chunks[-1][1] == len(buf)
        for (a, b), (c, _) in zip(chunks[:-1], chunks[1:], strict=True):
            assert a < b == c and buf[b - 1] == 10
    assert len(dump.row_chunks(buf, 2)) == 2
    monkeypatch.setattr(dump, "_CHUNK_MIN_BYTES", len(buf))
    assert dump.row_chunks(buf, 4) == [(0, len(buf))]  # below 2 x 1 MiB: one thread


@pytest.mark.parametrize("validate", [True, False])
@pytest.mark.parametrize("seed", range(3))
def test_a_split_at_every_byte_gives_the_one_thread_values(seed, validate):
    # every place a chunk boundary can be asked for (inside a number, on a blank, a
    # blank line, \r before \n, the last line without \n): the values of one thread
    _needs_kernel()
    data = _random_rows(seed, nrows=12, blank=False).rstrip(b"\n")  # last row without its \n
    buf = np.frombuffer(data, dtype=np.uint8)
    buf.flags.writeable = False
    cols = [f"c{k}" for k in range(6)]
    wanted = ["c3", "c1", "c5"]
    colmap = np.full(6, -1, dtype=np.int64)
    colmap[[3, 1, 5]] = [0, 1, 2]
    stop = 6 if validate else 5
    oracle = dump.parse_rows(data, 12, cols, wanted, engine="python")
    one = dump.parse_rows(data, 12, cols, wanted, engine="c", validate=validate)
    kernel = dump._kernel()
    for target in range(1, len(buf) + 1):
        cut = dump._line_end_after(buf, target)
        assert cut == len(buf) or buf[cut - 1] == 10
        assert 10 not in buf[target - 1 : cut - 1]  # the first line end at or after target-1
        chunks = [(0, cut), (cut, len(buf))] if cut < len(buf) else [(0, len(buf))]
        out = np.full((3, 12), -7.0)
        assert dump._parse_chunks(kernel, buf, chunks, 12, colmap, out, stop)
        dump._fix_slow_tokens(buf, colmap, out)
        for k, name in enumerate(wanted):
            np.testing.assert_array_equal(out[k], one[name])
            np.testing.assert_array_equal(out[k], oracle[name])
            assert np.array_equal(np.signbit(out[k]), np.signbit(oracle[name]))


@pytest.mark.parametrize("threads", [2, 3, 4])
@pytest.mark.parametrize("seed", range(2))
def test_parse_rows_on_threads_matches_one_thread_and_the_reference(seed, threads, monkeypatch):
    # without blank lines the chunks are parsed side by side; a blank line (LIGGGHTS
    # writes none) shows as a chunk with a row too few, and the frame is parsed on one thread
    _needs_kernel()
    monkeypatch.setattr(dump, "_CHUNK_MIN_BYTES", 64)
    cols = [f"c{k}" for k in range(6)]
    for blank in (False, True):
        data = _random_rows(seed, nrows=300, blank=blank)
        oracle = dump.parse_rows(data, 300, cols, cols, engine="python")
        buf = np.frombuffer(data, np.uint8)
        chunks = dump.row_chunks(buf, threads)
        assert len(chunks) == threads
        out = np.empty((6, 300))
        side_by_side = dump._parse_chunks(dump._kernel(), buf, chunks, 300, np.arange(6), out, 6)
        assert side_by_side is not blank
        for validate in (True, False):
            split = dump.parse_rows(
                data, 300, cols, cols[::-1], engine="c", validate=validate, threads=threads
            )
            for name in cols:
                np.testing.assert_array_equal(split[name], oracle[name])


@pytest.mark.parametrize(("block", "match"), BAD_BLOCKS)
def test_errors_on_threads_are_those_of_one_thread(block, match, monkeypatch):
    _needs_kernel()
    good = b"".join(b"%d %d %d\n" % (k, k, k) for k in range(40))
    data = good + block  # the bad rows in the last chunk
    nrows = 40 + 2
    kwargs = {"path": "t.dump", "frame": 3, "line": 10, "engine": "c"}
    with pytest.raises(DumpFormatError, match=match.split(" is ")[0]) as one:
        dump.parse_rows(data, nrows, ["a", "b", "c"], ["a", "c"], **kwargs)
    monkeypatch.setattr(dump, "_CHUNK_MIN_BYTES", 16)
    with pytest.raises(DumpFormatError) as split:
        dump.parse_rows(data, nrows, ["a", "b", "c"], ["a", "c"], threads=3, **kwargs)
    assert str(split.value) == str(one.value)


def test_two_threads_parse_two_chunks_at_the_same_time(monkeypatch):
    # each chunk's kernel call waits at a barrier for the other: run one after the
    # other, they would time out
    import threading

    _needs_kernel()
    kernel = dump._kernel()
    barrier = threading.Barrier(2, timeout=20)
    seen = []

    def meeting(buf, nrows, colmap, out, stop, row0):
        seen.append((threading.get_ident(), row0, nrows))
        barrier.wait()
        return kernel(buf, nrows, colmap, out, stop, row0)

    data = b"".join(b"%04d %04d.5\n" % (k, k) for k in range(1000))  # rows of one length
    monkeypatch.setattr(dump, "_CHUNK_MIN_BYTES", len(data) // 2)
    monkeypatch.setattr(dump, "_KERNEL", meeting)
    with granxr.set_options(parse_threads=2):
        values = dump.parse_rows(data, 1000, ["id", "x"], ["x"], engine="c", threads=2)
    np.testing.assert_array_equal(values["x"], np.arange(1000) + 0.5)
    assert len({ident for ident, _, _ in seen}) == 2
    assert sorted((row0, n) for _, row0, n in seen) == [(0, 500), (500, 500)]


@pytest.mark.parametrize("align", ["id", "row"])
def test_one_frame_read_on_two_threads_is_the_one_thread_read(tmp_path, align, monkeypatch):
    _needs_kernel()
    ds = make_trajectory(400, 3, seed=5)
    path = write_dump(ds, tmp_path / "t.dump", shuffle=True, seed=1)
    monkeypatch.setattr(dump, "_CHUNK_MIN_BYTES", 256)
    results = []
    for threads in (1, 2):
        with granxr.set_options(parse_threads=threads, cache_bytes=0):
            opened = granxr.open_trajectory(path, align=align)
            results.append(opened.isel(frame=1).load())  # one frame: its rows split
            results.append(opened.load())  # all frames side by side
    assert results[0].identical(results[2]) and results[1].identical(results[3])
    np.testing.assert_array_equal(results[2].x.values, results[3].x.values[1])
    if align == "id":  # and the values written (%.17g round-trips)
        np.testing.assert_array_equal(results[3].x.values, ds.x.values)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_a_shuffled_dump_of_a_particle_subset_round_trips(tmp_path, seed):
    # the shuffle permutes the rows present, not the stale natoms of the whole Dataset
    from granxr.testing import make_trajectory, write_dump

    ds = make_trajectory(n_particles=12, n_frames=3, seed=seed)
    sub = ds.isel(particle=[1, 4, 5, 9])
    path = write_dump(sub, tmp_path / "sub.dump", shuffle=True, seed=seed)
    back = granxr.open_trajectory(path).load()
    assert back.sizes["particle"] == 4
    np.testing.assert_array_equal(back.particle.values, sub.particle.values)
    np.testing.assert_allclose(back.x.values, sub.x.values, rtol=1e-15)
    rows = [int(line.split()[0]) for line in Path(path).read_text().splitlines()[9:13]]
    assert sorted(rows) == sub.particle.values.tolist()
