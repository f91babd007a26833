"""Frame index of text (and ``.bin``) dumps, cached in a sidecar file.

One pass over a dump finds, per frame: the byte range of its rows, the
number of rows, the timestep, the box, and (for particle dumps with an ``id``
column) the atom ids, whose union becomes the ``particle`` coordinate. The
result is a :class:`FileIndex`, cached next to the dump in
``.<name>.granxr-index.npz`` (read with ``allow_pickle=False``) and trusted
only when its structure and arrays are consistent, its digest matches, and
the file has the same size, modification time and content fingerprint (a
hash of its first and last 4 kB and of each frame header); anything else is
rebuilt, never an error. The file is read in blocks (not memory-mapped), so
a file that shrinks while it is indexed gives a ``DumpFormatError``, not a
crash. When the folder is not writable the index lives in memory for the
session. Sidecars are written to a temporary file and
moved into place with ``os.replace``, so concurrent builders never see a
half-written index (they write the same content; the last one wins).

A truncated last frame (a run still writing) is left out with a warning; open
the file again later to see the new frames.

Many files (one per frame, ``*``; or one per processor, ``%``) make a
:class:`SeriesIndex`: one index, not one Dataset per file.

Examples
--------
>>> import granxr, tempfile, os
>>> ds = granxr.testing.make_trajectory(n_particles=6, n_frames=4, seed=0, insert_over_time=True)
>>> path = granxr.testing.write_dump(ds, os.path.join(tempfile.mkdtemp(), "t.dump"))
>>> idx = index_file(path)
>>> idx.counts.tolist(), idx.timesteps.tolist()
([2, 3, 4, 6], [0, 1000, 2000, 3000])
>>> os.path.exists(sidecar_path(path))
True
"""

from __future__ import annotations

import bz2
import dataclasses
import glob
import gzip
import hashlib
import json
import os
import threading
import warnings
import zlib
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from granxr._atomic import atomic_path
from granxr._cache import LRUCache
from granxr.errors import DumpFormatError
from granxr.io.dump import text as dump
from granxr.options import get_options

__all__ = [
    "FileIndex",
    "SeriesIndex",
    "TruncatedFrameWarning",
    "index_file",
    "index_series",
    "expand_paths",
    "read_piece",
    "sidecar_path",
]

INDEX_VERSION = 2
_ARRAYS = (
    "offsets",
    "ends",
    "counts",
    "timesteps",
    "box",
    "tilt",
    "ids",
    "first_lines",
    "headers",
)
_INT_ARRAYS = ("offsets", "ends", "counts", "timesteps", "ids", "first_lines", "headers")


class TruncatedFrameWarning(UserWarning):
    """The last frame of a dump is incomplete and was left out."""


@dataclass
class FileIndex:
    """Index of one dump file (all arrays have one entry per complete frame)."""

    path: str
    size: int
    mtime_ns: int
    compression: str | None  # None, "gz", "bz2" or "bin"
    kind: str  # "ATOMS" or "ENTRIES"
    columns: tuple[str, ...]
    boundary: str
    triclinic: bool
    label: str | None
    truncated: bool
    offsets: np.ndarray  # byte offset of the first row (decompressed stream)
    ends: np.ndarray  # byte offset after the last row
    counts: np.ndarray  # rows per frame
    timesteps: np.ndarray
    box: np.ndarray  # (F, 3, 2) lo/hi
    tilt: np.ndarray  # (F, 3) xy xz yz (zeros when orthogonal)
    ids: np.ndarray  # sorted union of atom ids (empty without an id column)
    first_lines: np.ndarray  # 1-based line number of each frame's first row
    # byte offset of each frame's ``ITEM: TIMESTEP`` (text dumps; empty otherwise)
    headers: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))

    @property
    def n_frames(self) -> int:
        return len(self.timesteps)


def sidecar_path(path: str | os.PathLike) -> str:
    """Where the index of ``path`` is cached: ``.<name>.granxr-index.npz`` beside it.

    Examples
    --------
    >>> sidecar_path("post/dump.chute")
    'post/.dump.chute.granxr-index.npz'
    """
    folder, name = os.path.split(os.fspath(path))
    return os.path.join(folder, f".{name}.granxr-index.npz")


# ----------------------------------------------------------------------------
# reading file content

_DECOMPRESSED: dict[tuple, bytes] = {}
_DECOMPRESSED_LOCK = threading.Lock()


def _compression(path: str) -> str | None:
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


def _read_range(index: FileIndex, start: int, stop: int) -> bytes:
    if index.compression in ("gz", "bz2"):
        return _decompress(index.path, index.compression)[start:stop]
    with open(index.path, "rb") as fh:
        fh.seek(start)
        data = fh.read(stop - start)
    if len(data) != stop - start:
        raise DumpFormatError(
            "file is shorter than its index (changed while open?)", path=index.path
        )
    return data


# ----------------------------------------------------------------------------
# building an index


class _NoFrameYet(DumpFormatError):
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
            header = dump.parse_header(
                win.buf, rel, path=path, frame=frame, end=win.stop - win.base
            )
        except dump._Truncated:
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
    return cut if tail and dump.ITEM_TIMESTEP.startswith(tail) else end


def _scan(path: str, compression: str | None, st: os.stat_result) -> FileIndex:
    if compression in ("gz", "bz2"):
        return _scan_window(_Whole(_decompress(path, compression), path), path, compression, st)
    with open(path, "rb", buffering=0) as fh:
        return _scan_window(_Window(fh, st.st_size, path), path, compression, st)


def _scan_window(win: _Window, path: str, compression, st: os.stat_result) -> FileIndex:
    offsets, ends, counts, steps, boxes, tilts, first_lines, headers = ([] for _ in range(8))
    ids = _RunningUnion()
    columns = boundary = kind = label = None
    triclinic = False
    truncated = False
    if win.size == 0:
        raise _NoFrameYet("empty file", path=path)
    pos = win.find(dump.ITEM_TIMESTEP, 0)
    if pos < 0:
        win.fill(win.size)
        text = bytes(win.buf[: win.length]).lstrip()
        if text and dump.ITEM_TIMESTEP.startswith(text):
            raise _NoFrameYet("not a LIGGGHTS dump (no 'ITEM: TIMESTEP')", path=path, line=1)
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
            if win.find(dump.ITEM_TIMESTEP, pos + 1) < 0:
                truncated = True
                break
            raise DumpFormatError("incomplete frame header", path=path, frame=frame, line=line)
        nxt = win.find(dump.ITEM_TIMESTEP, header.data_offset)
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
                values = dump.parse_rows(
                    data, header.count, columns, ["id"], path=path, frame=frame, line=data_line
                )["id"]
                del data
                int_ids = values.astype(np.int64)
                if not np.array_equal(int_ids, values):
                    raise DumpFormatError(
                        "atom ids are not integers", path=path, frame=frame, line=data_line
                    )
                unique = sorted_unique(int_ids)
                if len(unique) != len(int_ids):
                    raise DumpFormatError(
                        "duplicate atom ids in one frame", path=path, frame=frame, line=data_line
                    )
                ids.add(unique)  # folded in now: memory O(particles), not O(particles x frames)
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
        raise _NoFrameYet("no complete frame (header only or truncated)", path=path)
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
        offsets=np.array(offsets, np.int64),
        ends=np.array(ends, np.int64),
        counts=np.array(counts, np.int64),
        timesteps=np.array(steps, np.int64),
        box=np.array(boxes, float).reshape(-1, 3, 2),
        tilt=np.array(tilts, float).reshape(-1, 3),
        ids=ids.result(),
        first_lines=np.array(first_lines, np.int64),
        headers=np.array(headers if compression is None else [], np.int64),
    )


def sorted_unique(values: np.ndarray) -> np.ndarray:
    """Sorted distinct values (a sort and a mask: much faster than ``np.unique`` on ids)."""
    ordered = np.sort(values, kind="stable")
    if len(ordered) < 2:
        return ordered
    keep = np.empty(len(ordered), bool)
    keep[0] = True
    np.not_equal(ordered[1:], ordered[:-1], out=keep[1:])
    return ordered[keep]


class _RunningUnion:
    """Sorted union of sorted id arrays, folded one at a time (holds only the union)."""

    def __init__(self):
        self.union = np.zeros(0, np.int64)

    def add(self, ids: np.ndarray) -> None:
        union = self.union
        if np.array_equal(ids, union):
            return  # the usual case: the same particles as before
        if len(ids) <= len(union) and len(union):
            at = np.searchsorted(union, ids).clip(max=len(union) - 1)
            if np.array_equal(union[at], ids):
                return  # a subset (particles left)
        # two sorted runs: the stable sort (timsort) merges them in linear time
        self.union = sorted_unique(np.concatenate([union, ids]))

    def result(self) -> np.ndarray:
        return self.union.astype(np.int64, copy=False)


def _union(sets: list[np.ndarray]) -> np.ndarray:
    """Union of sorted id arrays; frames with the same ids as the union so far cost a compare."""
    running = _RunningUnion()
    for ids in sets:
        running.add(np.asarray(ids, np.int64))
    return running.result()


def _count_rows(arr: np.ndarray, start: int, stop: int) -> int:
    kernel = dump._kernel()
    if kernel is not None:
        from granxr.io.dump._numba import count_lines

        return int(count_lines(arr, start, stop))
    return sum(1 for raw in arr[start:stop].tobytes().split(b"\n") if raw.strip())


# ----------------------------------------------------------------------------
# sidecar cache

# indexes already built or loaded in this process, keyed by (path, size, mtime, columns)
_MEMORY = LRUCache(max_bytes=256 << 20)


def _index_nbytes(index: FileIndex) -> int:
    return 1024 + sum(v.nbytes for v in vars(index).values() if isinstance(v, np.ndarray))


_EDGE = 4096  # bytes of the start and the end of a file in its fingerprint
_AT_HEADER = 64  # bytes of each frame header in the fingerprint


def _fingerprint(path: str, headers: np.ndarray) -> str:
    """A cheap hash of a file's content: its first and last 4 kB and each frame header.

    Size and mtime alone trust a file replaced by one of the same size and
    time (``touch -r``, some copy tools); these bytes hold the timesteps and
    boxes, so such a file is seen as changed. Short reads (a file shrinking)
    just give another hash.
    """
    digest = hashlib.blake2b(digest_size=16)
    with open(path, "rb") as fh:
        size = os.fstat(fh.fileno()).st_size
        digest.update(fh.read(_EDGE))
        fh.seek(max(0, size - _EDGE))
        digest.update(fh.read(_EDGE))
        for pos in headers.tolist():
            fh.seek(pos)
            digest.update(fh.read(_AT_HEADER))
    return digest.hexdigest()


def _arrays_digest(arrays: dict[str, np.ndarray]) -> str:
    """Hash of the index arrays (dtype, shape and bytes): a sidecar edited or damaged is seen."""
    digest = hashlib.blake2b(digest_size=16)
    for name in _ARRAYS:
        a = np.ascontiguousarray(arrays[name])
        digest.update(f"{name}:{a.dtype.str}:{a.shape};".encode())
        digest.update(a.tobytes())
    return digest.hexdigest()


def _save(index: FileIndex, fingerprint: str | None = None) -> bool:
    target = sidecar_path(index.path)
    arrays = {name: getattr(index, name) for name in _ARRAYS}
    if fingerprint is None:
        try:
            fingerprint = _fingerprint(index.path, index.headers)
        except OSError:
            return False
    meta = {
        "version": INDEX_VERSION,
        "size": index.size,
        "mtime_ns": index.mtime_ns,
        "compression": index.compression,
        "kind": index.kind,
        "columns": list(index.columns),
        "boundary": index.boundary,
        "triclinic": index.triclinic,
        "label": index.label,
        "truncated": index.truncated,
        "fingerprint": fingerprint,
        "digest": _arrays_digest(arrays),
    }
    try:
        with atomic_path(target, overwrite=True) as tmp, open(tmp, "wb") as fh:
            np.savez(fh, meta=np.array(json.dumps(meta)), **arrays)
    except OSError:
        return False  # read-only folder or full disk: the in-memory index is enough
    return True


_META_TYPES = {
    "version": int,
    "size": int,
    "mtime_ns": int,
    "compression": (str, type(None)),
    "kind": str,
    "columns": list,
    "boundary": str,
    "triclinic": bool,
    "label": (str, type(None)),
    "truncated": bool,
    "fingerprint": str,
    "digest": str,
}


def _valid_meta(meta, st: os.stat_result) -> bool:
    if not isinstance(meta, dict) or set(meta) != set(_META_TYPES):
        return False
    for key, kind in _META_TYPES.items():
        value = meta[key]
        if not isinstance(value, kind) or (kind is int and isinstance(value, bool)):
            return False
    return (
        meta["version"] == INDEX_VERSION
        and meta["size"] == st.st_size
        and meta["mtime_ns"] == st.st_mtime_ns
        and meta["compression"] in (None, "gz", "bz2", "bin")
        and meta["kind"] in ("ATOMS", "ENTRIES")
        and len(meta["columns"]) > 0
        and all(isinstance(c, str) and c for c in meta["columns"])
    )


def _valid_arrays(a: dict[str, np.ndarray], meta: dict, size: int) -> bool:
    """Shapes, dtypes and consistency of the index arrays (cheap: O(frames + ids))."""
    for name in _INT_ARRAYS:
        if a[name].dtype != np.int64 or a[name].ndim != 1:
            return False
    n = len(a["timesteps"])
    if a["box"].dtype != np.float64 or a["box"].shape != (n, 3, 2):
        return False
    if a["tilt"].dtype != np.float64 or a["tilt"].shape != (n, 3):
        return False
    if not all(len(a[k]) == n for k in ("offsets", "ends", "counts", "first_lines")):
        return False
    if not (np.isfinite(a["box"]).all() and np.isfinite(a["tilt"]).all()):
        return False
    offsets, ends, counts = a["offsets"], a["ends"], a["counts"]
    if n and (offsets[0] < 0 or (counts < 0).any() or (ends < offsets).any()):
        return False
    if n and (np.diff(offsets) <= 0).any():
        return False
    compressed = meta["compression"] in ("gz", "bz2")
    if n and not compressed and ends[-1] > size:
        return False
    if meta["compression"] != "bin":
        # a row is at least one character and one separator per column
        need = np.where(counts > 0, counts * 2 * len(meta["columns"]) - 1, 0)
        if ((ends - offsets) < need).any() or (n and (np.diff(a["first_lines"]) <= 0).any()):
            return False
        if n and (ends[:-1] > offsets[1:]).any():
            return False
    if meta["compression"] is None:
        headers = a["headers"]
        if len(headers) != n or (n and ((headers >= offsets).any() or headers[0] < 0)):
            return False
        if n and (headers[1:] < ends[:-1]).any():
            return False
    ids = a["ids"]
    if len(ids) > 1 and (np.diff(ids) <= 0).any():
        return False
    if meta["kind"] == "ATOMS" and "id" in meta["columns"] and n:
        return len(ids) >= int(counts.max())
    return True


def _load(path: str, st: os.stat_result) -> FileIndex | None:
    """The cached index of ``path``, or None when there is none or it cannot be trusted.

    Anything unreadable, inconsistent or stale means "rebuild": this never raises.
    """
    try:
        return _load_checked(path, st)
    except Exception:  # a damaged sidecar (zip, npy, JSON, ...) is never an error
        return None


def _load_checked(path: str, st: os.stat_result) -> FileIndex | None:
    target = sidecar_path(path)
    if not os.path.isfile(target):
        return None
    # our own handle: np.load leaks its file when the zip is damaged
    with open(target, "rb") as fh, np.load(fh, allow_pickle=False) as npz:
        if not isinstance(npz, np.lib.npyio.NpzFile) or set(npz.files) != {"meta", *_ARRAYS}:
            return None
        raw = npz["meta"]
        if raw.shape != () or raw.dtype.kind != "U":
            return None
        meta = json.loads(str(raw))
        if not _valid_meta(meta, st):
            return None
        arrays = {name: npz[name] for name in _ARRAYS}
    if not _valid_arrays(arrays, meta, st.st_size):
        return None
    if _arrays_digest(arrays) != meta["digest"]:
        return None
    if _fingerprint(path, arrays["headers"]) != meta["fingerprint"]:
        return None
    return FileIndex(
        path=path,
        size=st.st_size,
        mtime_ns=st.st_mtime_ns,
        compression=meta["compression"],
        kind=meta["kind"],
        columns=tuple(meta["columns"]),
        boundary=meta["boundary"],
        triclinic=meta["triclinic"],
        label=meta["label"],
        truncated=meta["truncated"],
        **arrays,
    )


def index_file(
    path: str | os.PathLike,
    *,
    refresh: bool = False,
    binary_columns: Sequence[str] | None = None,
) -> FileIndex:
    """Index one dump file, using (and refreshing) its sidecar cache.

    Parameters
    ----------
    path : path-like
        A text dump (plain, ``.gz``, ``.bz2``; found by content) or a ``.bin``
        binary dump.
    refresh : bool
        Rebuild even when a valid cached index exists.
    binary_columns : sequence of str, optional
        Column names of a ``.bin`` dump (which does not store them). Default:
        taken from the LIGGGHTS deck beside the file.

    Returns
    -------
    FileIndex

    Raises
    ------
    DumpFormatError
        The file is not a dump or is malformed (names file, frame and line).

    Examples
    --------
    >>> import granxr, tempfile, os
    >>> folder = tempfile.mkdtemp()
    >>> ds = granxr.testing.make_trajectory(n_particles=3, n_frames=2, seed=0)
    >>> path = granxr.testing.write_dump(ds, os.path.join(folder, "a.dump"))
    >>> index_file(path).n_frames
    2
    """
    path = os.fspath(path)
    try:
        st = os.stat(path)
    except FileNotFoundError:
        raise FileNotFoundError(f"no such dump file: {path}") from None
    path = os.path.abspath(path)  # workers in other folders must find the file too
    key = (path, st.st_size, st.st_mtime_ns, tuple(binary_columns or ()))
    index = None
    if not refresh:
        index = _MEMORY.get(key)
        if index is None and get_options()["index_cache"]:
            index = _load(path, st)
        if index is not None and binary_columns and tuple(binary_columns) != index.columns:
            index = None  # a .bin indexed with other column names
    if index is None:
        from granxr.io.dump import binary

        if binary.looks_binary(path):
            index = binary.index_binary(path, st, columns=binary_columns)
        else:
            index = _scan(path, _compression(path) if st.st_size else None, st)
        if get_options()["index_cache"]:
            _save(index)
    _MEMORY.put(key, index, _index_nbytes(index))
    if index.truncated:
        warnings.warn(
            f"{path}: the last frame is incomplete (a run still writing?) and was left out; "
            f"{index.n_frames} complete frames",
            TruncatedFrameWarning,
            stacklevel=2,
        )
    return index


def read_piece(index: FileIndex, frame: int, names: Sequence[str]) -> dict[str, np.ndarray]:
    """Parse the named columns of one frame of one file (file order of rows).

    Examples
    --------
    >>> import granxr, tempfile, os
    >>> ds = granxr.testing.make_trajectory(n_particles=3, n_frames=2, seed=0)
    >>> path = granxr.testing.write_dump(ds, os.path.join(tempfile.mkdtemp(), "a.dump"))
    >>> read_piece(index_file(path), 1, ["id"])["id"].tolist()
    [1.0, 2.0, 3.0]
    """
    if index.compression == "bin":
        from granxr.io.dump import binary

        return binary.read_bin_frame(index, frame, names)
    start, stop = int(index.offsets[frame]), int(index.ends[frame])
    data = _read_range(index, start, stop) if stop > start else b""
    return dump.parse_rows(
        data,
        int(index.counts[frame]),
        index.columns,
        names,
        path=index.path,
        frame=frame,
        line=int(index.first_lines[frame]),
        validate=False,  # row lengths were checked when the index was built
    )


# ----------------------------------------------------------------------------
# many files


def expand_paths(paths) -> tuple[list[str], bool]:
    """Expand a path, glob, ``%`` pattern, folder or list into sorted files.

    A thin view of :func:`granxr.io.paths.expand` (the one expander, with its
    one sort rule): returns the files and whether they are per-processor
    pieces to merge by timestep (a ``%`` pattern, or a glob whose names are
    recognised as per-processor output).

    Examples
    --------
    >>> expand_paths(["b.dump", "a.dump"])
    (['b.dump', 'a.dump'], False)
    """
    if not isinstance(paths, (str, os.PathLike)):
        files = [os.fspath(p) for p in paths]
        if not files:
            raise ValueError("no paths given")
        if all(os.path.isfile(f) or not glob.has_magic(f) for f in files):
            return files, False  # a list of files: read as given (missing ones fail when read)
    from granxr.io.paths import expand

    found = expand(paths, what="dump file")
    return found.files, found.merge


@dataclass
class SeriesIndex:
    """One index over one or many dump files (frames in order, pieces merged).

    ``pieces[k]`` lists the ``(file number, frame in file)`` pairs of frame
    ``k``; there is more than one only for per-processor (``%``) files.
    """

    files: list[FileIndex]
    pieces: list[list[tuple[int, int]]]
    timesteps: np.ndarray
    counts: np.ndarray
    box: np.ndarray
    tilt: np.ndarray | None
    ids: np.ndarray
    columns: tuple[str, ...]
    boundary: str
    kind: str
    label: str | None = None
    token: str = field(default="")

    @property
    def n_frames(self) -> int:
        return len(self.timesteps)

    @property
    def paths(self) -> list[str]:
        return [f.path for f in self.files]


def index_series(
    paths,
    *,
    refresh: bool = False,
    binary_columns: Sequence[str] | None = None,
    progress: bool | None = None,
) -> SeriesIndex:
    """Index one dump or many (a list, a glob, or a ``%`` per-processor pattern).

    Parameters
    ----------
    paths : path-like, str pattern or sequence of path-like
        Files; ``*``/``?`` patterns are globbed and sorted naturally, a ``%``
        in the name marks per-processor files whose frames with the same
        timestep are merged into one frame.
    refresh : bool
        Rebuild every file's index.
    binary_columns : sequence of str, optional
        Column names for ``.bin`` dumps.
    progress : bool, optional
        Progress bar over files (default: the ``progress`` option, shown only
        for more than 20 files).

    Returns
    -------
    SeriesIndex

    Examples
    --------
    >>> import granxr, tempfile, os
    >>> folder = tempfile.mkdtemp()
    >>> ds = granxr.testing.make_trajectory(n_particles=4, n_frames=3, seed=0)
    >>> files = granxr.testing.write_dump_per_frame(ds, os.path.join(folder, "dump.*.txt"))
    >>> index_series(os.path.join(folder, "dump.*.txt")).timesteps.tolist()
    [0, 1000, 2000]
    """
    from granxr.options import progress_enabled

    files, merge = expand_paths(paths)
    iterator = files
    if progress_enabled(progress) and len(files) > 20 and progress is not False:
        from tqdm.auto import tqdm

        iterator = tqdm(files, desc="indexing", unit="file")
    indexes = []
    for number, name in enumerate(iterator):
        try:
            indexes.append(index_file(name, refresh=refresh, binary_columns=binary_columns))
        except _NoFrameYet:
            # only the newest file of a one-file-per-frame series may still be being written
            if merge or number != len(files) - 1 or number == 0:
                raise
            warnings.warn(
                f"{name}: no complete frame yet (a run still writing?); the file was left out",
                TruncatedFrameWarning,
                stacklevel=2,
            )
    first = indexes[0]
    for idx in indexes[1:]:
        if idx.columns != first.columns or idx.kind != first.kind:
            raise DumpFormatError(
                f"columns {' '.join(idx.columns)!r} differ from {' '.join(first.columns)!r} "
                f"of {first.path}",
                path=idx.path,
            )
    entries = [
        (int(idx.timesteps[k]), i, k) for i, idx in enumerate(indexes) for k in range(idx.n_frames)
    ]
    if not merge and len(indexes) > 1:
        _refuse_pieces(indexes)
    if merge:
        by_step: dict[int, list[tuple[int, int]]] = {}
        for step, i, k in sorted(entries, key=lambda e: (e[0], e[1])):
            by_step.setdefault(step, []).append((i, k))
        pieces = [by_step[s] for s in sorted(by_step)]
    else:
        pieces = [[(i, k)] for _, i, k in entries]
    timesteps = np.array([indexes[p[0][0]].timesteps[p[0][1]] for p in pieces], np.int64)
    counts = np.array([sum(int(indexes[i].counts[k]) for i, k in p) for p in pieces], np.int64)
    box = np.array([indexes[p[0][0]].box[p[0][1]] for p in pieces], float).reshape(-1, 3, 2)
    triclinic = any(idx.triclinic for idx in indexes)
    tilt = (
        np.array([indexes[p[0][0]].tilt[p[0][1]] for p in pieces], float).reshape(-1, 3)
        if triclinic
        else None
    )
    id_arrays = [idx.ids for idx in indexes if len(idx.ids)]
    ids = _union(id_arrays)
    token = json.dumps([[idx.path, idx.size, idx.mtime_ns] for idx in indexes])
    return SeriesIndex(
        files=indexes,
        pieces=pieces,
        timesteps=timesteps,
        counts=counts,
        box=box,
        tilt=tilt,
        ids=ids,
        columns=first.columns,
        boundary=first.boundary,
        kind=first.kind,
        label=first.label,
        token=token,
    )


def _refuse_pieces(indexes: list[FileIndex]) -> None:
    """Refuse files that are pieces of the same frames (per-processor output read as a series).

    Restarts of one run may repeat the one timestep where they meet (same
    particles); files that share more timesteps, or share one with disjoint
    particle ids, are per-processor pieces (or copies): reading them one after
    the other would give every timestep several times.
    """
    owners: dict[int, list[int]] = {}
    for i, idx in enumerate(indexes):
        for step in {int(t) for t in idx.timesteps}:
            owners.setdefault(step, []).append(i)
    shared: dict[tuple[int, int], list[int]] = {}
    for step, where in owners.items():
        for k, j in enumerate(where):
            for i in where[k + 1 :]:
                shared.setdefault((j, i), []).append(step)
    for (j, i), steps in shared.items():
        idx, other = indexes[i], indexes[j]
        disjoint = bool(len(idx.ids) and len(other.ids)) and not np.isin(idx.ids, other.ids).any()
        if len(steps) > 1 or disjoint:
            raise DumpFormatError(
                f"holds {len(steps)} timestep(s) (from {min(steps)}) that {other.path} "
                "holds too: per-processor files (or copies) read as a series would give "
                "each timestep twice; for per-processor files put '%' where the rank is "
                "in the name (e.g. 'dump.%.*.txt'), else give the files of one run only",
                path=idx.path,
            )


def read_series_frame(
    series: SeriesIndex, frame: int, names: Sequence[str]
) -> dict[str, np.ndarray]:
    """Parse the named columns of one series frame (per-processor pieces concatenated)."""
    parts = [read_piece(series.files[i], k, names) for i, k in series.pieces[frame]]
    if len(parts) == 1:
        return parts[0]
    return {name: np.concatenate([p[name] for p in parts]) for name in names}
