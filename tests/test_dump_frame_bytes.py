"""The per-thread buffer frames are read into (granxr.io.dump.scan.frame_bytes).

Frames of different lengths read one after the other into the reused buffer must give each
frame's own bytes and values, never a longer earlier frame's tail.
"""

import gzip
import os
import threading

import numpy as np
import pytest

import granxr
from granxr.io.dump import index as dump_index
from granxr.io.dump import scan
from granxr.testing import make_trajectory, write_dump


@pytest.fixture(params=[0, 1, 2])
def growing(request, tmp_path):
    ds = make_trajectory(n_particles=120, n_frames=4, seed=request.param, insert_over_time=True)
    path = write_dump(ds, tmp_path / "grow.dump")
    return path, dump_index.index_file(path)


def _raw(path, start, stop):
    with open(path, "rb") as fh:
        fh.seek(start)
        return fh.read(stop - start)


def test_each_frame_gets_its_own_bytes_in_any_order(growing):
    path, index = growing
    order = [3, 0, 2, 0, 1, 3, 0]  # long, short, long again: a stale tail would show
    for k in order:
        start, stop = int(index.offsets[k]), int(index.ends[k])
        with scan.frame_bytes(index, start, stop) as data:
            assert bytes(data) == _raw(path, start, stop)


def test_values_equal_a_fresh_parse_in_any_order(growing):
    path, index = growing
    names = ["id", "x", "radius"]
    fresh = {}
    for k in range(index.n_frames):
        raw = _raw(path, int(index.offsets[k]), int(index.ends[k]))
        fresh[k] = granxr.io.dump.text.parse_rows(raw, int(index.counts[k]), index.columns, names)
    for k in [3, 0, 3, 1, 2, 0]:
        got = dump_index.read_piece(index, k, names)
        for name in names:
            assert np.array_equal(got[name], fresh[k][name]), (k, name)


def test_the_buffer_is_reused_and_nested_reads_get_their_own(growing):
    _, index = growing
    spans = [(int(index.offsets[k]), int(index.ends[k])) for k in range(index.n_frames)]
    with scan.frame_bytes(index, *spans[3]):
        first = scan._BUFFERS.buffer
        with scan.frame_bytes(index, *spans[2]) as inner:  # the outer view stays intact
            inner_bytes = bytes(inner)
        assert scan._BUFFERS.buffer is first
    with scan.frame_bytes(index, *spans[1]):
        assert scan._BUFFERS.buffer is first  # a shorter frame: no new buffer
    assert inner_bytes == _raw(index.path, *spans[2])


def test_threads_have_buffers_of_their_own(growing):
    path, index = growing
    spans = [(int(index.offsets[k]), int(index.ends[k])) for k in range(index.n_frames)]
    errors = []

    def reader(k):
        for _ in range(20):
            with scan.frame_bytes(index, *spans[k]) as data:
                if bytes(data) != _raw(path, *spans[k]):
                    errors.append(k)

    threads = [threading.Thread(target=reader, args=(k,)) for k in range(index.n_frames)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert errors == []


def test_a_range_past_the_end_of_the_file_is_an_error(growing, tmp_path):
    path, index = growing
    with pytest.raises(granxr.errors.DumpFormatError, match="shorter than its index"):
        with scan.frame_bytes(index, 0, os.path.getsize(path) + 10):
            pass


def test_compressed_files_give_a_view_of_the_decompressed_bytes(growing, tmp_path):
    path, _ = growing
    packed = tmp_path / "grow.dump.gz"
    packed.write_bytes(gzip.compress(_raw(path, 0, os.path.getsize(path))))
    index = dump_index.index_file(packed)
    k = index.n_frames - 1
    start, stop = int(index.offsets[k]), int(index.ends[k])
    with scan.frame_bytes(index, start, stop) as data:
        assert bytes(data) == _raw(path, start, stop)
