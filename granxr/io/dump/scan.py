"""One pass over a text dump (plain, ``.gz``, ``.bz2``) that builds its :class:`FileIndex`.

The file is read in blocks (not memory-mapped), so a file that shrinks while it is indexed
gives a ``DumpFormatError``, not a crash; compressed files are decompressed once per process
(one file kept). :func:`scan_file` finds, per frame, the byte range of its rows, the number
of rows, the timestep, the box, and (with an ``id`` column) the running union of atom ids; a
truncated last frame is marked (``truncated``) and left out. :func:`frame_bytes` gives the
bytes of one frame back to the row parser, in a buffer each thread reuses.

Examples
--------
>>> import granxr, tempfile, os
>>> ds = granxr.testing.make_trajectory(n_particles=4, n_frames=2, seed=0)
>>> path = granxr.testing.write_dump(ds, os.path.join(tempfile.mkdtemp(), "t.dump"))
>>> idx = scan_file(path, compression_of(path), os.stat(path))
>>> idx.counts.tolist(), idx.ids.tolist()
([4, 4], [1, 2, 3, 4])
"""

from __future__ import annotations

import bz2
import contextlib
import dataclasses
import gzip
import os
import threading
import zlib

import numpy as np

from granxr.errors import DumpFormatError
from granxr.io.dump import text as dump_text
from granxr.io.dump.model import FileIndex, RunningUnion, frame_arrays

__all__ = ["NoFrameYet", "compression_of", "frame_bytes", "scan_file"]

_DECOMPRESSED: dict[tuple, bytes] = {}
_DECOMPRESSED_LOCK = threading.Lock()


def compression_of(path: str) -> str | None:
    with open(path, "rb") as fh:
        magic = fh.read(3)
    if magic[:2] == b"\x1f\x8b":
        return "gz"
    if magic == b"BZh":
        return "bz2"
    return None


def _decompress(path: str, kind: str) -> bytes:
    st = os.stat(path)
    key = (path, st.st_size, st.st_mtime_ns)
    with _DECOMPRESSED_LOCK:
        if key in _DECOMPRESSED:
            return _DECOMPRESSED[key]
    opener = gzip.open if kind == "gz" else bz2.open
    try:
        with opener(path, "rb") as fh:
            data = fh.read()
    except (OSError, EOFError, zlib.error, ValueError) as exc:
        raise DumpFormatError(f"corrupt {kind} file: {exc}", path=path) from None
    with _DECOMPRESSED_LOCK:
        _DECOMPRESSED.clear()  # keep one decompressed file per process
        _DECOMPRESSED[key] = data
    return data


# a thread keeps the buffer it reads frames into up to this size, so that a frame's bytes
# land in pages already mapped: fresh pages cost ~1-4 us each to fault in, ~10 ms for a 16 MB
# frame, and where the allocator hands every large block back (dask workers set
# MALLOC_TRIM_THRESHOLD_) each read faults in all of them again
_KEEP_BYTES = 32 << 20
_BUFFERS = threading.local()


@contextlib.contextmanager
def frame_bytes(index: FileIndex, start: int, stop: int):
    """The bytes ``[start, stop)`` of the indexed file, valid inside the ``with`` block only.

    Plain files are read into a buffer the calling thread reuses for its next read (up to
    32 MiB; larger ranges get their own); compressed files give a view of the file
    decompressed once per process.

    Examples
    --------
    >>> import granxr, tempfile, os
    >>> ds = granxr.testing.make_trajectory(n_particles=2, n_frames=1, seed=0)
    >>> path = granxr.testing.write_dump(ds, os.path.join(tempfile.mkdtemp(), "t.dump"))
    >>> with frame_bytes(scan_file(path, None, os.stat(path)), 6, 14) as data:
    ...     bytes(data)
    b'TIMESTEP'
    """
    n = stop - start
    if index.compression in ("gz", "bz2"):
        data = _decompress(index.path, index.compression)
        if len(data) < stop:
            raise DumpFormatError(
                "file is shorter than its index (changed while open?)", path=index.path
            )
        yield memoryview(data)[start:stop]
        return
    held = getattr(_BUFFERS, "buffer", None)
    own = n > _KEEP_BYTES or getattr(_BUFFERS, "busy", False)  # nested: a buffer of its own
    if own:
        buffer = bytearray(n)
    elif held is None or len(held) < n:  # headroom: the next frame is often a little longer
        buffer = _BUFFERS.buffer = bytearray(min(_KEEP_BYTES, n + n // 8 + 4096))
    else:
        buffer = held
    view = memoryview(buffer)[:n]
    got = 0
    with open(index.path, "rb") as fh:
        fh.seek(start)
        while got < n:  # readinto may return less than asked
            k = fh.readinto(view[got:])
            if not k:
                break
            got += k
    if got != n:
        raise DumpFormatError(
            "file is shorter than its index (changed while open?)", path=index.path
        )
    if own:
        yield view
        return
    _BUFFERS.busy = True
    try:
        yield view
    finally:
        _BUFFERS.busy = False


# ----------------------------------------------------------------------------
# building an index


class NoFrameYet(DumpFormatError):
    """A file with no complete frame because it stops early (empty, or inside the first header).

    The newest file of a one-file-per-frame series in this state is being written: it is left
    out of the series with a warning instead of failing the whole series.
    """


_BLOCK = 16 << 20  # bytes read at a time


class _Window:
    """A file read in blocks with ``readinto``, addressed with absolute byte offsets.

    Not a memory map: a file that shrinks while it is read makes a short read
    (a ``DumpFormatError``), where a map would kill the process with SIGBUS.
    ``buf[:length]`` holds the bytes from offset ``base``; those before ``keep``
    (frames already scanned) are given up when the buffer needs room, so it
    holds about one frame plus one block.
    """

    def __init__(self, fh, size: int, path: str):
        self.fh, self.size, self.path = fh, size, path
        self.buf = bytearray()
        self.base = self.length = self.keep = 0

    @property
    def stop(self) -> int:
        return self.base + self.length

    def fill(self, upto: int) -> None:
        """Hold the bytes up to ``upto`` (or the end of the file)."""
        upto = min(upto, self.size)
        if upto <= self.stop:
            return
        held = self.stop - self.keep
        if upto - self.keep > len(self.buf):  # grow (zeroed pages are free until written)
            new = bytearray(max(upto - self.keep + _BLOCK, len(self.buf) + len(self.buf) // 4))
            new[:held] = memoryview(self.buf)[self.keep - self.base : self.length]
            self.buf, self.base, self.length = new, self.keep, held
        elif upto - self.base > len(self.buf):  # room after moving the kept bytes down
            view = np.frombuffer(self.buf, np.uint8)
            view[:held] = view[self.keep - self.base : self.length]  # numpy handles overlap
            del view
            self.base, self.length = self.keep, held
        target = upto - self.base
        with memoryview(self.buf) as view:
            got = self.length
            while got < target:
                n = self.fh.readinto(view[got:target])
                if not n:
                    break
                got += n
        self.length = got
        if got < target:
            raise DumpFormatError("file changed while being read (it got shorter)", path=self.path)

    def drop(self, before: int) -> None:
        """The bytes before ``before`` are no longer needed."""
        self.keep = max(self.keep, before)

    def find(self, sub: bytes, start: int) -> int:
        """Absolute offset of ``sub`` at or after ``start``, reading on as needed; -1 if none."""
        while True:
            self.fill(start + 1)
            found = self.buf.find(sub, max(0, start - self.base), self.length)
            if found >= 0:
                return found + self.base
            if self.stop >= self.size:
                return -1
            start = max(start, self.stop - len(sub) + 1)
            self.fill(self.stop + _BLOCK)


class _Whole(_Window):
    """The same interface over content already in memory (a decompressed file)."""

    def __init__(self, data: bytes, path: str):
        self.size, self.path = len(data), path
        self.buf = data
        self.base = self.keep = 0
        self.length = len(data)

    def fill(self, upto: int) -> None:
        pass

    def drop(self, before: int) -> None:
        pass


def _header_at(win: _Window, pos: int, path: str, frame: int, line: int):
    """Parse the frame header at ``pos``; None when the file ends inside it."""
    want = pos + 65536
    while True:
        win.fill(want)
        rel = pos - win.base
        try:
            header = dump_text.parse_header(
                win.buf, rel, path=path, frame=frame, end=win.stop - win.base
            )
        except dump_text._Truncated:
            if win.stop >= win.size:
                return None
            want = win.stop + max(_BLOCK, want - pos)
            continue
        except DumpFormatError as exc:
            if exc.line is None or win.base == 0:
                raise
            # parse_header counts lines in what it was given: from the window start
            before = win.buf.count(b"\n", 0, rel)
            raise DumpFormatError(
                exc.message, path=path, frame=frame, line=line + exc.line - 1 - before
            ) from None
        return dataclasses.replace(header, data_offset=header.data_offset + win.base)


def _partial_header_tail(win: _Window, start: int, end: int) -> int:
    """Where a last line that is only the start of ``ITEM: TIMESTEP`` begins (or ``end``).

    A writer that flushed 1-13 bytes of the next frame must not hide the frame before it.
    """
    buf, base = win.buf, win.base
    if end <= start or buf[end - 1 - base] == 10:  # ends with a newline
        return end
    cut = buf.rfind(b"\n", start - base, end - base)
    cut = start if cut < 0 else cut + 1 + base
    tail = bytes(buf[cut - base : end - base])
    return cut if tail and dump_text.ITEM_TIMESTEP.startswith(tail) else end


def scan_file(path: str, compression: str | None, st: os.stat_result) -> FileIndex:
    if compression in ("gz", "bz2"):
        return _scan_window(_Whole(_decompress(path, compression), path), path, compression, st)
    with open(path, "rb", buffering=0) as fh:
        return _scan_window(_Window(fh, st.st_size, path), path, compression, st)


def _scan_window(win: _Window, path: str, compression, st: os.stat_result) -> FileIndex:
    offsets, ends, counts, steps, boxes, tilts, first_lines, headers = ([] for _ in range(8))
    ids = RunningUnion()
    columns = boundary = kind = label = None
    triclinic = False
    truncated = False
    if win.size == 0:
        raise NoFrameYet("empty file", path=path)
    pos = win.find(dump_text.ITEM_TIMESTEP, 0)
    if pos < 0:
        win.fill(win.size)
        text = bytes(win.buf[: win.length]).lstrip()
        if text and dump_text.ITEM_TIMESTEP.startswith(text):
            raise NoFrameYet("not a LIGGGHTS dump (no 'ITEM: TIMESTEP')", path=path, line=1)
        raise DumpFormatError("not a LIGGGHTS dump (no 'ITEM: TIMESTEP')", path=path, line=1)
    if bytes(win.buf[: pos - win.base]).strip():
        raise DumpFormatError(
            "unexpected text before the first 'ITEM: TIMESTEP'", path=path, line=1
        )
    line = 1 + win.buf.count(b"\n", 0, pos - win.base)
    frame = 0
    while pos >= 0:
        win.drop(pos)
        header = _header_at(win, pos, path, frame, line)
        if header is None:
            if win.find(dump_text.ITEM_TIMESTEP, pos + 1) < 0:
                truncated = True
                break
            raise DumpFormatError("incomplete frame header", path=path, frame=frame, line=line)
        nxt = win.find(dump_text.ITEM_TIMESTEP, header.data_offset)
        end = win.size if nxt < 0 else nxt
        partial_next = False
        if nxt < 0:
            cut = _partial_header_tail(win, header.data_offset, end)
            partial_next, end = cut < end, cut
        base = win.base
        header_lines = win.buf.count(b"\n", pos - base, header.data_offset - base)
        with memoryview(win.buf) as view:  # numpy counts faster than bytearray.count
            rows_view = np.frombuffer(view[header.data_offset - base : end - base], np.uint8)
            newlines = int(np.count_nonzero(rows_view == 10))
            del rows_view
        data_line = line + header_lines
        if columns is None:
            columns, boundary, kind, triclinic, label = (
                header.columns,
                header.boundary,
                header.kind,
                header.tilt is not None,
                header.label,
            )
        elif header.columns != columns or header.kind != kind:
            raise DumpFormatError(
                f"columns change from {' '.join(columns)!r} to {' '.join(header.columns)!r}",
                path=path,
                frame=frame,
                line=data_line - 1,
            )
        rows = newlines
        complete = end == 0 or win.buf[end - 1 - base] == 10
        arr = np.frombuffer(win.buf, dtype=np.uint8)
        try:
            if rows != header.count or not complete:
                rows = _count_rows(arr, header.data_offset - base, end - base)
            if nxt < 0 and (rows < header.count or not complete):
                truncated = True
                break
            if rows != header.count:
                raise DumpFormatError(
                    f"NUMBER OF {kind} is {header.count} but the frame has {rows} rows",
                    path=path,
                    frame=frame,
                    line=data_line - 6,
                )
            if kind == "ATOMS" and "id" in columns and header.count:
                data = arr[header.data_offset - base : end - base]
                values = dump_text.parse_rows(
                    data, header.count, columns, ["id"], path=path, frame=frame, line=data_line
                )["id"]
                del data
                ids.add_frame(values, path=path, frame=frame, line=data_line)
        finally:
            del arr  # the window may grow or shrink only without views on it
        headers.append(pos)
        offsets.append(header.data_offset)
        ends.append(end)
        counts.append(header.count)
        steps.append(header.timestep)
        boxes.append(header.box)
        tilts.append(header.tilt or (0.0, 0.0, 0.0))
        first_lines.append(data_line)
        line = data_line + newlines
        pos = nxt
        frame += 1
        if partial_next:
            truncated = True
    if columns is None:
        raise NoFrameYet("no complete frame (header only or truncated)", path=path)
    return FileIndex(
        path=path,
        size=st.st_size,
        mtime_ns=st.st_mtime_ns,
        compression=compression,
        kind=kind,
        columns=tuple(columns),
        boundary=boundary,
        triclinic=triclinic,
        label=label,
        truncated=truncated,
        **frame_arrays(offsets, ends, counts, steps, boxes, tilts),
        ids=ids.result(),
        first_lines=np.array(first_lines, np.int64),
        headers=np.array(headers if compression is None else [], np.int64),
    )


def _count_rows(arr: np.ndarray, start: int, stop: int) -> int:
    if dump_text._kernel() is not None:  # the C kernel is built (and not turned off)
        from granxr.io.dump._ckernel import count_lines

        return count_lines(arr, start, stop)
    return sum(1 for raw in arr[start:stop].tobytes().split(b"\n") if raw.strip())
