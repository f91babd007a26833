"""LAMMPS/LIGGGHTS binary ``dump custom`` files (``.bin``).

The old LAMMPS layout has no magic string and no column names. Per frame,
little-endian: ``int64 ntimestep, int64 natoms, int32 triclinic,
int32 boundary[6]`` (0=p 1=f 2=s 3=m), ``double xlo xhi ylo yhi zlo zhi``,
``[double xy xz yz]`` when triclinic, ``int32 size_one, int32 nchunks``; then
per chunk (one per processor) ``int32 n, double[n]`` (``n / size_one`` rows,
ids stored as doubles).

Column names come from the caller (``columns=``) or from the ``dump ... custom``
line of the LIGGGHTS deck (``in.*``) in the file's folder or its parents.

Examples
--------
>>> import granxr, tempfile, os
>>> ds = granxr.testing.make_trajectory(n_particles=4, n_frames=2, seed=0)
>>> path = granxr.testing.write_bin_dump(ds, os.path.join(tempfile.mkdtemp(), "d.bin"),
...                                     columns=["id", "type", "x", "y", "z"])
>>> looks_binary(path)
True
"""

from __future__ import annotations

import glob
import os
import re
import struct
from collections.abc import Sequence

import numpy as np

from granxr.errors import DumpFormatError

__all__ = ["looks_binary", "index_binary", "read_bin_frame", "columns_from_deck"]

_HEAD = struct.Struct("<qqi6i")  # ntimestep natoms triclinic boundary[6]
_LETTERS = "pfsm"


def _header(buf: memoryview | bytes, pos: int):
    """Parse a frame header at ``pos``; return a dict or None if it does not fit."""
    if pos + _HEAD.size + 48 + 8 > len(buf):
        return None
    step, natoms, tri, *bnd = _HEAD.unpack_from(buf, pos)
    p = pos + _HEAD.size
    if tri not in (0, 1) or natoms < 0 or any(b not in (0, 1, 2, 3) for b in bnd):
        return False
    box = np.frombuffer(buf, "<f8", 6, p).reshape(3, 2).copy()
    p += 48
    tilt = None
    if tri:
        if p + 24 + 8 > len(buf):
            return None
        tilt = tuple(float(v) for v in np.frombuffer(buf, "<f8", 3, p))
        p += 24
    size_one, nchunks = struct.unpack_from("<ii", buf, p)
    p += 8
    if size_one < 1 or size_one > 10000 or nchunks < 0 or nchunks > 1_000_000:
        return False
    boundary = " ".join(_LETTERS[bnd[2 * d]] + _LETTERS[bnd[2 * d + 1]] for d in range(3))
    return dict(
        step=step,
        natoms=natoms,
        box=box,
        tilt=tilt,
        size_one=size_one,
        nchunks=nchunks,
        boundary=boundary,
        data=p,
    )


def looks_binary(path: str | os.PathLike) -> bool:
    """Whether the file starts like a binary dump frame (plausible header fields).

    Examples
    --------
    >>> import tempfile, os, pathlib
    >>> p = os.path.join(tempfile.mkdtemp(), "x.txt")
    >>> _ = pathlib.Path(p).write_text("ITEM: TIMESTEP\\n")
    >>> looks_binary(p)
    False
    """
    with open(path, "rb") as fh:
        head = fh.read(200)
    if head.startswith(b"ITEM") or len(head) < _HEAD.size + 56:
        return False
    h = _header(head, 0)
    return bool(h and 0 <= h["step"] < 2**62 and h["nchunks"] >= 1 and np.isfinite(h["box"]).all())


def columns_from_deck(path: str | os.PathLike) -> list[str] | None:
    """Column names of a dump, from the ``dump ... custom`` line of a deck beside it.

    Looks at ``in.*`` files in the dump's folder and up to two parents.
    """
    path = os.path.abspath(os.fspath(path))
    name = os.path.basename(path)
    folder = os.path.dirname(path)
    for _ in range(3):
        for deck in sorted(glob.glob(os.path.join(folder, "in.*"))):
            try:
                with open(deck, errors="replace") as fh:
                    text = fh.read()
            except OSError:
                continue
            text = text.replace("&\n", " ")
            for raw in text.splitlines():
                words = raw.split("#", 1)[0].split()
                if len(words) > 6 and words[0] == "dump" and words[3] == "custom":
                    pattern = os.path.basename(words[5]).replace("*", "\\d+").replace("%", "\\d+")
                    dotted = re.escape(os.path.basename(words[5])).replace("\\*", r"\d+")
                    dotted = dotted.replace("%", r"\d+")
                    if re.fullmatch(dotted, name) or pattern == name:
                        return words[6:]
        folder = os.path.dirname(folder)
    return None


def index_binary(path: str, st: os.stat_result, *, columns: Sequence[str] | None = None):
    """Index a ``.bin`` dump (see :func:`granxr.io.dump.index.index_file`)."""
    from granxr.io.dump.model import FileIndex, RunningUnion, frame_arrays

    if columns is None:
        columns = columns_from_deck(path)
        if columns is None:
            raise DumpFormatError(
                "binary dump without column names: pass columns=[...] (no LIGGGHTS deck with a "
                "matching 'dump ... custom' line was found beside it)",
                path=path,
            )
    columns = tuple(columns)
    with open(path, "rb") as fh:
        buf = fh.read()
    offsets, ends, counts, steps, boxes, tilts = [], [], [], [], [], []
    id_union = RunningUnion()  # memory O(particles), not O(particles x frames)
    pos = 0
    boundary, triclinic, truncated = None, False, False
    frame = 0
    id_col = columns.index("id") if "id" in columns else None
    while pos < len(buf):
        h = _header(buf, pos)
        if h is None:
            truncated = True
            break
        if h is False:
            raise DumpFormatError(f"bad binary frame header at byte {pos}", path=path, frame=frame)
        if h["size_one"] != len(columns):
            raise DumpFormatError(
                f"{h['size_one']} values per atom but {len(columns)} column names given "
                f"({' '.join(columns)})",
                path=path,
                frame=frame,
            )
        p = h["data"]
        rows = []
        ok = True
        for _ in range(h["nchunks"]):
            if p + 4 > len(buf):
                ok = False
                break
            (n,) = struct.unpack_from("<i", buf, p)
            p += 4
            if n < 0 or n % h["size_one"]:
                raise DumpFormatError(f"bad chunk length {n}", path=path, frame=frame)
            if p + 8 * n > len(buf):
                ok = False
                break
            if id_col is not None:
                rows.append(np.frombuffer(buf, "<f8", n, p).reshape(-1, h["size_one"])[:, id_col])
            p += 8 * n
        if not ok:
            truncated = True
            break
        total = sum(len(r) for r in rows) if id_col is not None else None
        if id_col is not None:
            if total != h["natoms"]:
                raise DumpFormatError(
                    f"natoms is {h['natoms']} but the chunks hold {total} rows",
                    path=path,
                    frame=frame,
                )
            id_union.add_frame(
                np.concatenate(rows) if rows else np.zeros(0), path=path, frame=frame
            )
        boundary = boundary or h["boundary"]
        triclinic = triclinic or h["tilt"] is not None
        offsets.append(h["data"])
        ends.append(p)
        counts.append(h["natoms"])
        steps.append(h["step"])
        box = h["box"]
        tilt = h["tilt"] or (0.0, 0.0, 0.0)
        boxes.append(box)
        tilts.append(tilt)
        pos = p
        frame += 1
    if not offsets:
        raise DumpFormatError("no complete frame in binary dump", path=path)
    return FileIndex(
        path=path,
        size=st.st_size,
        mtime_ns=st.st_mtime_ns,
        compression="bin",
        kind="ATOMS",
        columns=columns,
        boundary=boundary,
        triclinic=triclinic,
        label=None,
        truncated=truncated,
        **frame_arrays(offsets, ends, counts, steps, boxes, tilts),
        ids=id_union.result(),
        first_lines=np.zeros(len(offsets), np.int64),
    )


def read_bin_frame(index, frame: int, names: Sequence[str]) -> dict[str, np.ndarray]:
    """The named columns of one ``.bin`` frame (chunks concatenated in processor order)."""
    start, stop = int(index.offsets[frame]), int(index.ends[frame])
    with open(index.path, "rb") as fh:
        fh.seek(start)
        buf = fh.read(stop - start)
    size_one = len(index.columns)
    blocks, p = [], 0
    while p < len(buf):
        n = struct.unpack_from("<i", buf, p)[0] if p + 4 <= len(buf) else -1
        p += 4
        if n < 0 or n % size_one or p + 8 * n > len(buf):  # n < 0 would step backwards
            raise DumpFormatError(
                "bad chunk length in binary frame (file changed since it was indexed?)",
                path=index.path,
                frame=frame,
            )
        blocks.append(np.frombuffer(buf, "<f8", n, p).reshape(-1, size_one))
        p += 8 * n
    table = np.concatenate(blocks) if blocks else np.zeros((0, size_one))
    cols = list(index.columns)
    out = {}
    for name in names:
        if name not in cols:
            raise KeyError(f"column {name!r} is not in the dump ({' '.join(cols)})")
        out[name] = np.ascontiguousarray(table[:, cols.index(name)])
    if not np.isfinite(table).all():
        raise DumpFormatError("non-finite value in binary frame", path=index.path, frame=frame)
    return out
