"""The frame index data model: what one pass over a dump finds, shared by the text scanner,
the binary reader and the sidecar.

:class:`FileIndex` (one file), :class:`SeriesIndex` (one or many files, per-processor pieces
merged), :class:`TruncatedFrameWarning`, and the running union of sorted atom ids
(:class:`RunningUnion`, :func:`union`, :func:`sorted_unique`) that becomes the ``particle``
coordinate.

Examples
--------
>>> import numpy as np
>>> union([np.array([1, 2]), np.array([2, 5]), np.array([1])]).tolist()
[1, 2, 5]
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

__all__ = [
    "FileIndex",
    "RunningUnion",
    "SeriesIndex",
    "TruncatedFrameWarning",
    "sorted_unique",
    "union",
]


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


def frame_arrays(offsets, ends, counts, steps, boxes, tilts) -> dict[str, np.ndarray]:
    """The per-frame lists of one pass over a file as the arrays of a :class:`FileIndex`.

    Examples
    --------
    >>> arrays = frame_arrays([0], [9], [2], [100], [[(0, 1)] * 3], [(0.0, 0.0, 0.0)])
    >>> arrays["box"].shape, arrays["timesteps"].dtype.name
    ((1, 3, 2), 'int64')
    """
    return {
        "offsets": np.array(offsets, np.int64),
        "ends": np.array(ends, np.int64),
        "counts": np.array(counts, np.int64),
        "timesteps": np.array(steps, np.int64),
        "box": np.array(boxes, float).reshape(-1, 3, 2),
        "tilt": np.array(tilts, float).reshape(-1, 3),
    }


def sorted_unique(values: np.ndarray) -> np.ndarray:
    """Sorted distinct values (much faster than ``np.unique`` on ids).

    Integer ids in a range at most a few times their number (LIGGGHTS' usual 1..N, in any
    order) are marked in a table of that range, O(N); anything else is sorted and masked.

    Examples
    --------
    >>> sorted_unique(np.array([5, 3, 5, 4])).tolist(), sorted_unique(np.array([9, 1])).tolist()
    ([3, 4, 5], [1, 9])
    """
    values = np.asarray(values)
    if values.dtype.kind in "iu" and len(values) > 1:
        lo, hi = int(values.min()), int(values.max())
        if hi - lo < 4 * len(values):
            present = np.zeros(hi - lo + 1, bool)
            present[values - lo] = True
            return (np.flatnonzero(present) + lo).astype(values.dtype, copy=False)
    ordered = np.sort(values, kind="stable")
    if len(ordered) < 2:
        return ordered
    keep = np.empty(len(ordered), bool)
    keep[0] = True
    np.not_equal(ordered[1:], ordered[:-1], out=keep[1:])
    return ordered[keep]


class RunningUnion:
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

    def add_frame(self, values: np.ndarray, *, path: str, frame: int, line: int | None = None):
        """Fold in the ids of one frame as read (floats from the parser): checked to be
        integers and distinct within the frame (:class:`DumpFormatError` naming file, frame
        and line otherwise), so the text and the binary index accept the same frames.

        Examples
        --------
        >>> running = RunningUnion()
        >>> running.add_frame(np.array([3.0, 1.0]), path="d", frame=0)
        >>> running.add_frame(np.array([2.0, 2.0]), path="d", frame=1)
        Traceback (most recent call last):
        ...
        granxr.errors.DumpFormatError: d frame 1: duplicate atom ids in one frame
        """
        from granxr.errors import DumpFormatError

        ids = values.astype(np.int64)
        if not np.array_equal(ids, values):
            raise DumpFormatError("atom ids are not integers", path=path, frame=frame, line=line)
        unique = sorted_unique(ids)
        if len(unique) != len(ids):
            raise DumpFormatError(
                "duplicate atom ids in one frame", path=path, frame=frame, line=line
            )
        self.add(unique)  # folded in now: memory O(particles), not O(particles x frames)

    def result(self) -> np.ndarray:
        return self.union.astype(np.int64, copy=False)


def union(sets: list[np.ndarray]) -> np.ndarray:
    """Union of sorted id arrays; frames with the same ids as the union so far cost a compare."""
    running = RunningUnion()
    for ids in sets:
        running.add(np.asarray(ids, np.int64))
    return running.result()
