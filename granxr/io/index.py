"""Frame index of text (and ``.bin``) dumps, cached in a sidecar file.

One pass over a dump finds, per frame: the byte range of its rows, the
number of rows, the timestep, the box, and (for particle dumps with an ``id``
column) the atom ids, whose union becomes the ``particle`` coordinate. The
result is a :class:`FileIndex`, cached next to the dump in
``.<name>.granxr-index.npz`` (read with ``allow_pickle=False``) and validated
by file size and modification time. When the folder is not writable the index
lives in memory for the session. Sidecars are written to a temporary file and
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
import contextlib
import glob
import gzip
import json
import mmap
import os
import re
import tempfile
import threading
import warnings
import zlib
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from granxr.errors import DumpFormatError
from granxr.io import dump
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

INDEX_VERSION = 1
_ARRAYS = ("offsets", "ends", "counts", "timesteps", "box", "tilt", "ids", "first_lines")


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


@contextlib.contextmanager
def _content(path: str, compression: str | None):
    """The whole (decompressed) content as a bytes-like object supporting ``find``."""
    if compression in ("gz", "bz2"):
        yield _decompress(path, compression)
        return
    with open(path, "rb") as fh:
        size = os.fstat(fh.fileno()).st_size
        if size == 0:
            yield b""
            return
        mm = mmap.mmap(fh.fileno(), 0, access=mmap.ACCESS_READ)
        try:
            yield mm
        finally:
            try:
                mm.close()
            except BufferError:  # a view still exists; the GC closes it later
                pass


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


def _scan(path: str, compression: str | None, st: os.stat_result) -> FileIndex:
    offsets, ends, counts, steps, boxes, tilts, first_lines, id_sets = (
        [],
        [],
        [],
        [],
        [],
        [],
        [],
        [],
    )
    columns = boundary = kind = label = None
    triclinic = False
    truncated = False
    with _content(path, compression) as buf:
        arr = np.frombuffer(buf, dtype=np.uint8) if len(buf) else np.zeros(0, np.uint8)
        if len(buf) == 0:
            raise DumpFormatError("empty file", path=path)
        pos = buf.find(dump.ITEM_TIMESTEP)
        if pos < 0:
            raise DumpFormatError("not a LIGGGHTS dump (no 'ITEM: TIMESTEP')", path=path, line=1)
        if bytes(buf[:pos]).strip():
            raise DumpFormatError(
                "unexpected text before the first 'ITEM: TIMESTEP'", path=path, line=1
            )
        line = 1 + int(np.count_nonzero(arr[:pos] == 10))
        frame = 0
        released = 0
        while pos >= 0:
            try:
                header = dump.parse_header(buf, pos, path=path, frame=frame)
            except dump._Truncated:
                if buf.find(dump.ITEM_TIMESTEP, pos + 1) < 0:
                    truncated = True
                    break
                raise DumpFormatError(
                    "incomplete frame header", path=path, frame=frame, line=line
                ) from None
            nxt = buf.find(dump.ITEM_TIMESTEP, header.data_offset)
            end = len(buf) if nxt < 0 else nxt
            header_lines = int(np.count_nonzero(arr[pos : header.data_offset] == 10))
            newlines = int(np.count_nonzero(arr[header.data_offset : end] == 10))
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
            complete = end == 0 or buf[end - 1 : end] == b"\n"
            if rows != header.count or not complete:
                rows = _count_rows(arr, header.data_offset, end)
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
                data = arr[header.data_offset : end]
                ids = dump.parse_rows(
                    data, header.count, columns, ["id"], path=path, frame=frame, line=data_line
                )["id"]
                int_ids = ids.astype(np.int64)
                if not np.array_equal(int_ids, ids):
                    raise DumpFormatError(
                        "atom ids are not integers", path=path, frame=frame, line=data_line
                    )
                unique = sorted_unique(int_ids)
                if len(unique) != len(int_ids):
                    raise DumpFormatError(
                        "duplicate atom ids in one frame", path=path, frame=frame, line=data_line
                    )
                id_sets.append(unique)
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
            released = _release(buf, released, end)
        del arr
    if columns is None:
        raise DumpFormatError("no complete frame (header only or truncated)", path=path)
    ids = _union(id_sets)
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
        ids=ids.astype(np.int64),
        first_lines=np.array(first_lines, np.int64),
    )


_PAGE = mmap.PAGESIZE


def _release(buf, start: int, stop: int) -> int:
    """Drop scanned pages of a memory map from our resident set (memory stays flat)."""
    if not isinstance(buf, mmap.mmap) or not hasattr(buf, "madvise"):
        return start
    stop = stop // _PAGE * _PAGE
    if stop - start >= 64 * _PAGE:
        with contextlib.suppress(OSError, ValueError):
            buf.madvise(mmap.MADV_DONTNEED, start, stop - start)
        return stop
    return start


def sorted_unique(values: np.ndarray) -> np.ndarray:
    """Sorted distinct values (a sort and a mask: much faster than ``np.unique`` on ids)."""
    ordered = np.sort(values, kind="stable")
    if len(ordered) < 2:
        return ordered
    keep = np.empty(len(ordered), bool)
    keep[0] = True
    np.not_equal(ordered[1:], ordered[:-1], out=keep[1:])
    return ordered[keep]


def _union(sets: list[np.ndarray]) -> np.ndarray:
    """Union of sorted id arrays; frames with the same ids as the union so far cost a compare."""
    if not sets:
        return np.zeros(0, np.int64)
    union = sets[0]
    extra = [s for s in sets[1:] if not np.array_equal(s, union)]
    if extra:
        union = sorted_unique(np.concatenate([union, *extra]))
    return union


def _count_rows(arr: np.ndarray, start: int, stop: int) -> int:
    kernel = dump._kernel()
    if kernel is not None:
        from granxr.io._dump_numba import count_lines

        return int(count_lines(arr, start, stop))
    return sum(1 for raw in arr[start:stop].tobytes().split(b"\n") if raw.strip())


# ----------------------------------------------------------------------------
# sidecar cache

_MEMORY: dict[tuple, FileIndex] = {}
_MEMORY_LOCK = threading.Lock()


def _save(index: FileIndex) -> bool:
    target = sidecar_path(index.path)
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
    }
    arrays = {name: getattr(index, name) for name in _ARRAYS}
    try:
        fd, tmp = tempfile.mkstemp(
            dir=os.path.dirname(target) or ".", prefix=".granxr-", suffix=".tmp"
        )
    except OSError:
        return False  # read-only folder: the in-memory index is enough
    try:
        with os.fdopen(fd, "wb") as fh:
            np.savez(fh, meta=np.array(json.dumps(meta)), **arrays)
        os.replace(tmp, target)
    except OSError:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        return False
    return True


def _load(path: str, st: os.stat_result) -> FileIndex | None:
    target = sidecar_path(path)
    try:
        with np.load(target, allow_pickle=False) as npz:
            meta = json.loads(str(npz["meta"]))
            if (
                meta.get("version") != INDEX_VERSION
                or meta.get("size") != st.st_size
                or meta.get("mtime_ns") != st.st_mtime_ns
            ):
                return None
            arrays = {name: npz[name] for name in _ARRAYS}
    except (OSError, ValueError, KeyError, json.JSONDecodeError, zlib.error, EOFError):
        return None  # missing, stale or unreadable: rebuild
    return FileIndex(
        path=path,
        size=st.st_size,
        mtime_ns=st.st_mtime_ns,
        compression=meta["compression"],
        kind=meta["kind"],
        columns=tuple(meta["columns"]),
        boundary=meta["boundary"],
        triclinic=bool(meta["triclinic"]),
        label=meta["label"],
        truncated=bool(meta["truncated"]),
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
        with _MEMORY_LOCK:
            index = _MEMORY.get(key)
        if index is None and get_options()["index_cache"]:
            index = _load(path, st)
        if index is not None and binary_columns and tuple(binary_columns) != index.columns:
            index = None  # a .bin indexed with other column names
    if index is None:
        from granxr.io import binary

        if binary.looks_binary(path):
            index = binary.index_binary(path, st, columns=binary_columns)
        else:
            index = _scan(path, _compression(path) if st.st_size else None, st)
        if get_options()["index_cache"]:
            _save(index)
    with _MEMORY_LOCK:
        _MEMORY[key] = index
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
        from granxr.io import binary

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


def _natural_key(path: str):
    return [int(t) if t.isdigit() else t for t in re.split(r"(\d+)", path)]


def expand_paths(paths) -> tuple[list[str], bool]:
    """Expand a path, glob, ``%`` pattern or list into sorted files.

    Returns the files (natural sort: ``dump.5000`` before ``dump.10000``) and
    whether they are per-processor pieces to merge by timestep (``%``).

    Examples
    --------
    >>> expand_paths(["b.dump", "a.dump"])
    (['b.dump', 'a.dump'], False)
    """
    if isinstance(paths, (str, os.PathLike)):
        text = os.fspath(paths)
        merge = "%" in os.path.basename(text)
        pattern = text.replace("%", "*") if merge else text
        if os.path.exists(text) and not merge:
            return [text], False
        if any(ch in pattern for ch in "*?["):
            found = sorted(glob.glob(pattern), key=_natural_key)
            found = [f for f in found if not os.path.basename(f).startswith(".")]
            if not found:
                raise FileNotFoundError(f"no files match {text!r}")
            return found, merge
        raise FileNotFoundError(f"no such dump file: {text}")
    files = [os.fspath(p) for p in paths]
    if not files:
        raise ValueError("no paths given")
    return files, False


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
    indexes = [index_file(f, refresh=refresh, binary_columns=binary_columns) for f in iterator]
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


def read_series_frame(
    series: SeriesIndex, frame: int, names: Sequence[str]
) -> dict[str, np.ndarray]:
    """Parse the named columns of one series frame (per-processor pieces concatenated)."""
    parts = [read_piece(series.files[i], k, names) for i, k in series.pieces[frame]]
    if len(parts) == 1:
        return parts[0]
    return {name: np.concatenate([p[name] for p in parts]) for name in names}
