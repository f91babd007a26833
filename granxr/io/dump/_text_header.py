"""The header of one frame of a LIGGGHTS/LAMMPS text dump (``dump custom`` or ``dump local``).

:func:`parse_header` reads the lines from ``ITEM: TIMESTEP`` to the ``ITEM: ATOMS`` (or
``ITEM: ENTRIES``) column line into a :class:`FrameHeader`: timestep, count, box (triclinic
bounding boxes converted back to the true box), boundary letters and column names.
:func:`line_number` turns a byte offset into the line number errors name. The rows are
parsed in :mod:`granxr.io.dump.text`, which re-exports these names (import them from there or
from :mod:`granxr.io.dump`).

Examples
--------
>>> buf = b"ITEM: TIMESTEP\\n100\\nITEM: NUMBER OF ATOMS\\n1\\nITEM: BOX BOUNDS pp pp ff\\n"
>>> buf += b"0 1\\n0 1\\n0 2\\nITEM: ATOMS id x\\n7 0.5\\n"
>>> header = parse_header(buf, 0, path="t.dump", frame=0)
>>> header.timestep, header.count, header.box.tolist()
(100, 1, [[0.0, 1.0], [0.0, 1.0], [0.0, 2.0]])
>>> line_number(buf, header.data_offset)
10
"""

from __future__ import annotations

import decimal
import math
from dataclasses import dataclass

import numpy as np

from granxr.errors import DumpFormatError

__all__ = ["FrameHeader", "parse_header", "line_number"]

ITEM_TIMESTEP = b"ITEM: TIMESTEP"
_BOUNDARY_LETTERS = set("pfsm")


@dataclass(frozen=True)
class FrameHeader:
    """The header of one frame, as found in the file.

    Attributes
    ----------
    timestep : int
    count : int
        ``NUMBER OF ATOMS`` (or ``NUMBER OF ENTRIES`` for ``dump local``).
    kind : {"ATOMS", "ENTRIES"}
    box : ndarray, shape (3, 2)
        ``lo, hi`` per dimension (the true box; for triclinic boxes the
        bounding-box lines are converted back the way LAMMPS does).
    tilt : tuple of 3 floats or None
        ``xy, xz, yz`` for triclinic boxes.
    boundary : str
        Boundary letters as written (``"pp pp fm"``).
    columns : tuple of str
        Column names exactly as written (duplicates kept).
    label : str or None
        The optional ``ITEM: LABEL`` text.
    data_offset : int
        Byte offset of the first row.
    """

    timestep: int
    count: int
    kind: str
    box: np.ndarray
    tilt: tuple[float, float, float] | None
    boundary: str
    columns: tuple[str, ...]
    label: str | None
    data_offset: int


def line_number(buf, offset: int) -> int:
    """One-based line number of byte ``offset`` in ``buf`` (counted only when reporting)."""
    view = np.frombuffer(buf, dtype=np.uint8, count=min(offset, len(buf)))
    return int(np.count_nonzero(view == 10)) + 1


def _unshift(token: bytes, bound: float, shift: float) -> float:
    """``bound - shift``; exact for a bound written with more than 17 digits.

    granxr's writer gives such a bound (the exact decimal of ``lo + shift``) when no float64
    bound gives ``lo`` back by the float subtraction below.
    """
    if shift == 0.0:
        return bound
    if len(token) > 25:
        with decimal.localcontext() as ctx:
            ctx.prec = 2000
            try:
                return float(decimal.Decimal(token.decode()) - decimal.Decimal(shift))
            except (decimal.InvalidOperation, UnicodeDecodeError):
                pass
    return bound - shift


def _readline(buf, pos: int, end: int) -> tuple[bytes, int]:
    nl = buf.find(b"\n", pos, end)
    if nl < 0:
        return bytes(buf[pos:end]), end
    return bytes(buf[pos:nl]), nl + 1


class _Truncated(Exception):
    """The header ends before it is complete (a run still writing)."""


def parse_header(buf, pos: int, *, path: str, frame: int, end: int | None = None) -> FrameHeader:
    """Parse the frame header that starts at ``pos`` (the ``ITEM: TIMESTEP`` line).

    Parameters
    ----------
    buf : bytes, mmap or bytearray
        Whole (decompressed) file content.
    pos : int
        Byte offset of ``ITEM: TIMESTEP``.
    path : str
        File name for error messages.
    frame : int
        Frame number for error messages.
    end : int, optional
        Stop looking at this offset (defaults to the end of ``buf``).

    Returns
    -------
    FrameHeader

    Raises
    ------
    DumpFormatError
        The header is malformed; the message names file, frame and line.

    Examples
    --------
    >>> text = (b"ITEM: TIMESTEP\\n5\\nITEM: NUMBER OF ATOMS\\n1\\nITEM: BOX BOUNDS pp pp fm\\n"
    ...         b"0 1\\n0 1\\n0 2\\nITEM: ATOMS id x \\n1 0.5 \\n")
    >>> h = parse_header(text, 0, path="t.dump", frame=0)
    >>> h.timestep, h.count, h.boundary, h.columns
    (5, 1, 'pp pp fm', ('id', 'x'))
    """
    end = len(buf) if end is None else end
    start = pos

    def fail(message: str, at: int) -> DumpFormatError:
        return DumpFormatError(message, path=path, frame=frame, line=line_number(buf, at))

    def next_line() -> tuple[bytes, int]:
        nonlocal pos
        if pos >= end:
            raise _Truncated
        at = pos
        text, pos = _readline(buf, pos, end)
        if pos >= end and not bytes(buf[pos - 1 : pos]) == b"\n":
            raise _Truncated
        return text.strip(), at

    try:
        text, at = next_line()
        if text != ITEM_TIMESTEP:
            raise fail(f"expected 'ITEM: TIMESTEP', found {text[:60]!r}", at)
        text, at = next_line()
        try:
            timestep = int(text)
        except ValueError:
            raise fail(f"timestep is not an integer: {text[:60]!r}", at) from None
        label = None
        text, at = next_line()
        # optional one-value blocks between TIMESTEP and NUMBER OF (LABEL, TIME, UNITS)
        while text.startswith(b"ITEM:") and not text.startswith(b"ITEM: NUMBER OF"):
            item = text[5:].strip()
            if item not in (b"LABEL", b"TIME", b"UNITS"):
                raise fail(f"unexpected {text[:60].decode(errors='replace')!r}", at)
            value, _ = next_line()
            if item == b"LABEL":
                label = value.decode(errors="replace")
            text, at = next_line()
        if text == b"ITEM: NUMBER OF ATOMS":
            kind = "ATOMS"
        elif text == b"ITEM: NUMBER OF ENTRIES":
            kind = "ENTRIES"
        else:
            raise fail(f"expected 'ITEM: NUMBER OF ATOMS', found {text[:60]!r}", at)
        text, at = next_line()
        try:
            count = int(text)
        except ValueError:
            raise fail(f"number of {kind.lower()} is not an integer: {text[:60]!r}", at) from None
        if count < 0:
            raise fail(f"negative number of {kind.lower()}: {count}", at)
        text, at = next_line()
        if not text.startswith(b"ITEM: BOX BOUNDS"):
            raise fail(f"expected 'ITEM: BOX BOUNDS', found {text[:60]!r}", at)
        words = text[len(b"ITEM: BOX BOUNDS") :].split()
        triclinic = words[:3] == [b"xy", b"xz", b"yz"]
        letters = words[3:] if triclinic else words
        letters = [w.decode(errors="replace") for w in letters]
        if not letters:
            letters = ["pp", "pp", "pp"]  # very old LAMMPS wrote no letters
        if len(letters) != 3 or any(len(w) != 2 or set(w) - _BOUNDARY_LETTERS for w in letters):
            raise fail(f"bad boundary letters in {text.decode(errors='replace')!r}", at)
        bounds = np.empty((3, 3))
        box_tokens = []
        for d in range(3):
            text, at = next_line()
            parts = text.split()
            box_tokens.append(parts)
            want = 3 if triclinic else 2
            if len(parts) != want:
                raise fail(f"box line {d + 1} needs {want} numbers, found {len(parts)}", at)
            try:
                values = [float(p) for p in parts]
            except ValueError:
                raise fail(f"box line {d + 1} is not numeric: {text[:60]!r}", at) from None
            if not all(math.isfinite(v) for v in values):
                raise fail(f"box line {d + 1} has a non-finite value: {text[:60]!r}", at)
            bounds[d, : len(values)] = values
        tilt = None
        box = bounds[:, :2].copy()
        if triclinic:
            xy, xz, yz = (float(bounds[0, 2]), float(bounds[1, 2]), float(bounds[2, 2]))
            tilt = (xy, xz, yz)
            # bounding box -> true box (LAMMPS read_dump convention)
            shifts = (
                (min(0.0, xy, xz, xy + xz), max(0.0, xy, xz, xy + xz)),
                (min(0.0, yz), max(0.0, yz)),
            )
            for d in range(2):
                for side in range(2):
                    box[d, side] = _unshift(box_tokens[d][side], box[d, side], shifts[d][side])
        text, at = next_line()
        head = b"ITEM: " + kind.encode()
        if not text.startswith(head):
            raise fail(f"expected {head.decode()!r}, found {text[:60]!r}", at)
        columns = tuple(w.decode(errors="replace") for w in text[len(head) :].split())
        if not columns:
            raise fail(f"'{head.decode()}' names no columns", at)
    except _Truncated:
        raise _Truncated(start) from None
    return FrameHeader(
        timestep=timestep,
        count=count,
        kind=kind,
        box=box,
        tilt=tilt,
        boundary=" ".join(letters),
        columns=columns,
        label=label,
        data_offset=pos,
    )
