"""Frame index of text (and ``.bin``) dumps, cached in a sidecar file.

One pass over a dump finds, per frame: the byte range of its rows, the
number of rows, the timestep, the box, and (for particle dumps with an ``id``
column) the atom ids, whose union becomes the ``particle`` coordinate. The
result is a :class:`FileIndex`, cached next to the dump in
``.<name>.granxr-index.npz`` (read with ``allow_pickle=False``) and trusted
only when its structure and arrays are consistent, its digest matches, and
the file has the same size, modification time and content fingerprint (a
hash of its first and last 4 kB and of each frame header); anything else is
rebuilt, never an error (:mod:`granxr.io.dump.sidecar`). The scan itself is
:mod:`granxr.io.dump.scan`, the data model :mod:`granxr.io.dump.model`. When
the folder is not writable the index lives in memory for the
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

import glob
import json
import os
import warnings
from collections.abc import Sequence

import numpy as np

from granxr._cache import LRUCache
from granxr.errors import DumpFormatError
from granxr.io.dump import binary, scan, sidecar, text
from granxr.io.dump.model import FileIndex, SeriesIndex, TruncatedFrameWarning, union
from granxr.io.dump.sidecar import sidecar_path
from granxr.io.dump.text import Frame, LocalFrame
from granxr.options import get_options

__all__ = [
    "FileIndex",
    "SeriesIndex",
    "TruncatedFrameWarning",
    "index_file",
    "index_series",
    "expand_paths",
    "read_frame",
    "read_local",
    "read_piece",
    "read_series_frame",
    "sidecar_path",
]

# indexes already built or loaded in this process, keyed by (path, size, mtime, columns)
_MEMORY = LRUCache(max_bytes=256 << 20)


def _index_nbytes(index: FileIndex) -> int:
    return 1024 + sum(v.nbytes for v in vars(index).values() if isinstance(v, np.ndarray))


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
            index = sidecar.load(path, st)
        if index is not None and binary_columns and tuple(binary_columns) != index.columns:
            index = None  # a .bin indexed with other column names
    if index is None:
        if binary.looks_binary(path):
            index = binary.index_binary(path, st, columns=binary_columns)
        else:
            index = scan.scan_file(path, scan.compression_of(path) if st.st_size else None, st)
        if get_options()["index_cache"]:
            sidecar.save(index)
    _MEMORY.put(key, index, _index_nbytes(index))
    if index.truncated:
        warnings.warn(
            f"{path}: the last frame is incomplete (a run still writing?) and was left out; "
            f"{index.n_frames} complete frames",
            TruncatedFrameWarning,
            stacklevel=2,
        )
    return index


def read_piece(
    index: FileIndex, frame: int, names: Sequence[str], *, threads: int = 1
) -> dict[str, np.ndarray]:
    """Parse the named columns of one frame of one file (file order of rows).

    ``threads`` splits a large text frame's rows (:func:`granxr.io.dump.text.parse_rows`).

    Examples
    --------
    >>> import granxr, tempfile, os
    >>> ds = granxr.testing.make_trajectory(n_particles=3, n_frames=2, seed=0)
    >>> path = granxr.testing.write_dump(ds, os.path.join(tempfile.mkdtemp(), "a.dump"))
    >>> read_piece(index_file(path), 1, ["id"])["id"].tolist()
    [1.0, 2.0, 3.0]
    """
    if index.compression == "bin":
        return binary.read_bin_frame(index, frame, names)
    start, stop = int(index.offsets[frame]), int(index.ends[frame])
    with scan.frame_bytes(index, start, max(start, stop)) as data:  # parsed values are copies
        return text.parse_rows(
            data,
            int(index.counts[frame]),
            index.columns,
            names,
            path=index.path,
            frame=frame,
            line=int(index.first_lines[frame]),
            validate=False,  # row lengths were checked when the index was built
            threads=threads,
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
        from granxr.options import progress_bar as tqdm

        iterator = tqdm(files, desc="indexing", unit="file")
    indexes = []
    for number, name in enumerate(iterator):
        try:
            indexes.append(index_file(name, refresh=refresh, binary_columns=binary_columns))
        except scan.NoFrameYet:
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
    ids = union(id_arrays)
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
    series: SeriesIndex, frame: int, names: Sequence[str], *, threads: int = 1
) -> dict[str, np.ndarray]:
    """Parse the named columns of one series frame (per-processor pieces concatenated)."""
    parts = [
        read_piece(series.files[i], k, names, threads=threads) for i, k in series.pieces[frame]
    ]
    if len(parts) == 1:
        return parts[0]
    return {name: np.concatenate([p[name] for p in parts]) for name in names}


# ----------------------------------------------------------------------------
# reading frames through the index


def read_frame(
    path: str | os.PathLike, frame: int, *, columns: Sequence[str] | None = None
) -> Frame:
    """Read one frame of a text dump (``dump custom`` or ``dump local``).

    Parameters
    ----------
    path : path-like
        The dump file (plain, ``.gz`` or ``.bz2``).
    frame : int
        Zero-based frame number (negative counts from the end).
    columns : sequence of str, optional
        Columns to convert (default: all, duplicates read once).

    Returns
    -------
    Frame

    Examples
    --------
    >>> import granxr, tempfile, os
    >>> ds = granxr.testing.make_trajectory(n_particles=5, n_frames=3, seed=0)
    >>> path = granxr.testing.write_dump(ds, os.path.join(tempfile.mkdtemp(), "t.dump"))
    >>> f = read_frame(path, 1, columns=["x"])
    >>> f.timestep, f.count, sorted(f.values)
    (1000, 5, ['x'])
    """
    index = index_file(path)
    nframes = len(index.timesteps)
    if not -nframes <= frame < nframes:
        raise IndexError(f"frame {frame} out of range: {path} has {nframes} frames")
    frame %= nframes
    names = list(dict.fromkeys(index.columns)) if columns is None else list(columns)
    values = read_piece(index, frame, names, threads=get_options()["parse_threads"])
    return Frame(
        timestep=int(index.timesteps[frame]),
        count=int(index.counts[frame]),
        box_lo=index.box[frame, :, 0].copy(),
        box_hi=index.box[frame, :, 1].copy(),
        tilt=tuple(index.tilt[frame]) if index.triclinic else None,
        boundary=index.boundary,
        columns=index.columns,
        values=values,
    )


def read_local(
    path: str | os.PathLike,
    *,
    columns: Sequence[str] | None = None,
    frames: Sequence[int] | None = None,
) -> list[LocalFrame]:
    """Read the frames of a ``dump local`` file (contacts, wall contacts, clump bodies).

    Parameters
    ----------
    path : path-like
        A ``dump local`` text file (``ITEM: NUMBER OF ENTRIES``).
    columns : sequence of str, optional
        Columns to convert, in the order wanted (default: all, as written).
    frames : sequence of int, optional
        Frame numbers to read (default: all).

    Returns
    -------
    list of LocalFrame
        ``values`` has shape ``(n_entries, len(columns))``; frames with no
        entries give shape ``(0, len(columns))``.

    Examples
    --------
    >>> import granxr, tempfile, os
    >>> path = granxr.testing.write_local_dump(os.path.join(tempfile.mkdtemp(), "p.local"),
    ...                                        n_frames=3, seed=1)
    >>> [f.values.shape for f in read_local(path, columns=["c_pgl[13]", "c_pgl[14]"])]
    [(0, 2), (5, 2), (10, 2)]
    """
    index = index_file(path)
    names = list(dict.fromkeys(index.columns)) if columns is None else list(columns)
    selected = range(len(index.timesteps)) if frames is None else frames
    result = []
    for k in selected:
        values = read_piece(index, k, names)
        table = np.empty((int(index.counts[k]), len(names)))
        for j, name in enumerate(names):
            table[:, j] = values[name]
        result.append(
            LocalFrame(
                timestep=int(index.timesteps[k]),
                box_lo=index.box[k, :, 0].copy(),
                box_hi=index.box[k, :, 1].copy(),
                columns=tuple(names),
                values=table,
            )
        )
    return result
