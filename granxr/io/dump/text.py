"""LIGGGHTS/LAMMPS text dumps (``dump custom`` and ``dump local``): headers and rows.

This module knows the text layout and nothing else. The frame index
(:mod:`granxr.io.dump.index`) finds where frames start; this module parses one
frame header (:func:`parse_header`) and the rows of one frame
(:func:`parse_rows`), converting only the columns asked for. The header parser
(:func:`parse_header`, :class:`FrameHeader`, :func:`line_number`) lives in
``granxr/io/dump/_text_header.py`` and is re-exported here.

Public functions
----------------
``parse_header(buf, pos, *, path, frame) -> FrameHeader``
    One frame header (timestep, count, box, boundary, column names).
``parse_rows(data, nrows, columns, wanted, *, path, frame, line) -> dict``
    The row parser itself: the C kernel (``granxr/io/dump/_rows.c``, built at
    install and loaded with ctypes by ``_ckernel.py``), or ``bytes.split`` +
    ``float`` when it was not built (no compiler) or ``GRANXR_NO_C_PARSER`` is
    set; both give the same numbers and errors as the reference ``_python_parse``.

Reading whole frames goes through the frame index:
:func:`granxr.io.dump.read_frame` and :func:`granxr.io.dump.read_local`
(defined in :mod:`granxr.io.dump.index`).

Examples
--------
>>> buf = b"ITEM: TIMESTEP\\n100\\nITEM: NUMBER OF ATOMS\\n1\\nITEM: BOX BOUNDS pp pp ff\\n"
>>> buf += b"0 1\\n0 1\\n0 2\\nITEM: ATOMS id x\\n7 0.5\\n"
>>> header = parse_header(buf, 0, path="t.dump", frame=0)
>>> header.timestep, header.count, header.columns
(100, 1, ('id', 'x'))
>>> rows = parse_rows(buf[header.data_offset:], 1, header.columns, ["x"], path="t.dump",
...                   frame=0, line=10)
>>> rows["x"].tolist()
[0.5]
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from granxr.conventions import column_info
from granxr.errors import DumpFormatError
from granxr.io.dump._text_header import ITEM_TIMESTEP as ITEM_TIMESTEP
from granxr.io.dump._text_header import FrameHeader, line_number, parse_header
from granxr.io.dump._text_header import _Truncated as _Truncated
from granxr.io.dump._text_header import _unshift as _unshift

if TYPE_CHECKING:
    from collections.abc import Sequence

__all__ = [
    "Frame",
    "FrameHeader",
    "LocalFrame",
    "parse_header",
    "parse_rows",
    "row_chunks",
    "line_number",
]


@dataclass
class Frame:
    """One parsed frame: header facts and the requested columns.

    ``values`` maps a column name to a 1-D array with one value per row, in
    file order.
    """

    timestep: int
    count: int
    box_lo: np.ndarray
    box_hi: np.ndarray
    tilt: tuple[float, float, float] | None
    boundary: str
    columns: tuple[str, ...]
    values: dict[str, np.ndarray] = field(default_factory=dict)


@dataclass
class LocalFrame:
    """One frame of a ``dump local`` file.

    Attributes
    ----------
    timestep : int
    box_lo, box_hi : ndarray, shape (3,)
    columns : tuple of str
        Names of the columns of ``values`` (``c_pgl[1]`` ...).
    values : ndarray, shape (n_entries, n_columns), float64
    """

    timestep: int
    box_lo: np.ndarray
    box_hi: np.ndarray
    columns: tuple[str, ...]
    values: np.ndarray


# ----------------------------------------------------------------------------
# row parsing

# status codes shared by the C kernel (_rows.c) and the reference parser
OK, TOO_FEW_VALUES, TOO_MANY_VALUES, BAD_NUMBER, TOO_FEW_ROWS, TOO_MANY_ROWS = range(6)


def _python_parse(buf: np.ndarray, nrows: int, colmap: np.ndarray, nout: int):
    """Reference parser: plain Python/NumPy, exact (uses ``float()``).

    Returns ``(status, row, col, found, out)`` like the C kernel.
    """
    ncols = len(colmap)
    out = np.empty((nout, nrows))  # one contiguous row per column
    data = buf.tobytes()
    row = 0
    for raw in data.split(b"\n"):
        tokens = raw.split()
        if not tokens:
            continue
        if row >= nrows:
            return TOO_MANY_ROWS, row, 0, 0, out
        if len(tokens) < ncols:
            return TOO_FEW_VALUES, row, len(tokens), len(tokens), out
        if len(tokens) > ncols:
            return TOO_MANY_VALUES, row, ncols, len(tokens), out
        for col in range(ncols):
            oc = colmap[col]
            if oc < 0:
                continue
            value = _python_number(tokens[col])
            if value is None:
                return BAD_NUMBER, row, col, 0, out
            out[oc, row] = value
        row += 1
    if row < nrows:
        return TOO_FEW_ROWS, row, 0, 0, out
    return OK, row, 0, 0, out


def _python_number(token: bytes) -> float | None:
    # the same grammar as the kernel: [+-]digits[.digits][(e|E)[+-]digits]; no nan/inf
    text = token.decode("ascii", errors="replace")
    body = text.lstrip("+-")
    if not body or not (body[0].isdigit() or (body[0] == "." and body[1:2].isdigit())):
        return None
    if any(c not in "0123456789.eE+-" for c in body):
        return None
    try:
        return float(text)
    except ValueError:
        return None


_KERNEL = None
_NUMBER_BYTES = b"0123456789.eE+-"
_BLANK_BYTES = b" \t\r\n"


def _plain_parse(buf: np.ndarray, nrows: int, colmap: np.ndarray, nout: int, validate: bool):
    """Rows by ``bytes.split`` and ``float()`` (the plain path; exact, as ``float`` is).

    Used when the C kernel is not built. Returns the ``(nout, nrows)`` values, or
    None when the frame holds anything but numbers and blanks or a row or token is
    malformed: the caller then parses with the reference, which names the problem. Over
    these bytes ``float()`` accepts exactly the kernel's grammar.
    """
    data = buf.tobytes()
    if data.translate(None, _NUMBER_BYTES + _BLANK_BYTES):
        return None
    ncols = len(colmap)
    tokens = data.split()
    if len(tokens) != nrows * ncols:
        return None
    if validate and nrows:  # every non-blank line holds ncols tokens
        newline = buf == 10
        blank = np.ones(len(buf) + 1, dtype=bool)  # blank[k + 1]: byte k is a blank
        blank[1:] = (buf == 32) | (buf == 9) | (buf == 13) | newline
        starts = ~blank[1:] & blank[:-1]  # first bytes of tokens
        per_line = np.bincount(np.cumsum(newline)[starts])
        per_line = per_line[per_line > 0]
        if len(per_line) != nrows or (per_line != ncols).any():
            return None
    out = np.empty((nout, nrows))
    try:
        for j in np.flatnonzero(colmap >= 0).tolist():
            out[colmap[j]] = np.fromiter(map(float, tokens[j::ncols]), np.float64, nrows)
    except ValueError:
        return None
    return out


def _kernel():
    """The C row parser (``_ckernel.parse_block``), or None when it is not built.

    ``GRANXR_NO_C_PARSER`` set to anything but ``""`` or ``"0"`` when it is first
    asked for turns it off for the process (the plain parser is then used).
    """
    global _KERNEL
    if _KERNEL is None:
        from granxr.io.dump import _ckernel

        off = os.environ.get("GRANXR_NO_C_PARSER", "") not in ("", "0")
        _KERNEL = False if off or _ckernel.load() is None else _ckernel.parse_block
    return _KERNEL or None


def _describe(buf: np.ndarray, status: int, row: int, col: int, found: int, columns, nrows):
    """Human message for a parser status, and the byte offset of the bad row."""
    # locate the start of the row'th non-empty line
    data = buf.tobytes()
    offset, seen = 0, 0
    for raw in data.split(b"\n"):
        if raw.strip():
            if seen == row:
                break
            seen += 1
        offset += len(raw) + 1
    stop = data.find(b"\n", offset)
    line = data[offset : stop if stop >= 0 else None]
    ncols = len(columns)
    if status in (TOO_FEW_VALUES, TOO_MANY_VALUES):
        msg = f"expected {ncols} values, found {len(line.split())}"
    elif status == BAD_NUMBER:
        token = line.split()[col].decode(errors="replace") if col < len(line.split()) else "?"
        lowered = token.lower().lstrip("+-")
        if lowered.startswith(("nan", "inf")):
            msg = f"non-finite value {token!r} in column {columns[col]!r}"
        else:
            msg = f"cannot read {token[:40]!r} as a number (column {columns[col]!r})"
    elif status == TOO_FEW_ROWS:
        msg = f"NUMBER OF ATOMS/ENTRIES is {nrows} but the frame has {row} rows"
    else:
        msg = f"NUMBER OF ATOMS/ENTRIES is {nrows} but the frame has more rows"
    return msg, offset


def parse_rows(
    data,
    nrows: int,
    columns: Sequence[str],
    wanted: Sequence[str],
    *,
    path: str = "<dump>",
    frame: int | None = None,
    line: int | None = None,
    engine: str | None = None,
    validate: bool = True,
    threads: int = 1,
) -> dict[str, np.ndarray]:
    """Parse the rows of one frame, converting only the ``wanted`` columns.

    Parameters
    ----------
    data : bytes-like
        The frame's rows (from the first row to the next ``ITEM: TIMESTEP``).
    nrows : int
        Rows announced by the header.
    columns : sequence of str
        All column names of the frame, in file order (duplicates allowed).
    wanted : sequence of str
        Names to convert; for duplicate names the first occurrence is used.
    path, frame, line : optional
        File name, frame number and line number of the first row, for errors.
    engine : {"c", "plain", "python"}, optional
        Force a parser: the C kernel (a ``RuntimeError`` when it is not built),
        ``bytes.split`` + ``float``, or the reference (default: the C kernel when
        built, else plain). Errors are always reported by the kernel or the
        reference, so they do not depend on the engine.
    validate : bool
        Check the number of values of every row. The frame index does this once
        when it is built, so later reads skip the rest of a row after the last
        wanted column.
    threads : int
        Threads for the C kernel: a frame of at least ``2 x`` 1 MiB is cut
        at line ends into up to ``threads`` chunks of at least 1 MiB, parsed side
        by side (the kernel releases the GIL). The values are the same for any
        number of threads; errors are those of one thread.

    Returns
    -------
    dict of str to ndarray
        float64 arrays of length ``nrows`` (string columns: arrays of str).

    Raises
    ------
    DumpFormatError
        Wrong number of values in a row, a token that is not a finite number,
        or a row count that disagrees with the header.

    Examples
    --------
    >>> parse_rows(b"1 0.5 \\n2 0.25 \\n", 2, ["id", "x"], ["x"])["x"]
    array([0.5 , 0.25])
    >>> import pytest
    >>> with pytest.raises(DumpFormatError) as info:
    ...     _ = parse_rows(b"1 0.5\\n2\\n", 2, ["id", "x"], ["x"], path="t.dump", frame=0, line=10)
    >>> str(info.value)
    't.dump frame 0 (line 11): expected 2 values, found 1'
    """
    buf = np.frombuffer(data, dtype=np.uint8)
    buf.flags.writeable = False  # one kernel specialisation for bytes and bytearray
    columns = list(columns)
    wanted = list(dict.fromkeys(wanted))
    colmap = np.full(len(columns), -1, dtype=np.int64)
    string_cols = []
    for k, name in enumerate(wanted):
        try:
            j = columns.index(name)
        except ValueError:
            raise KeyError(f"column {name!r} is not in the dump ({' '.join(columns)})") from None
        colmap[j] = k
        if column_info(name).dtype == "str":
            string_cols.append((k, j))
    kernel_map = colmap.copy()
    for _, j in string_cols:
        kernel_map[j] = -1  # strings are validated as tokens, converted below
    stop = (
        len(columns) if validate or string_cols else int(np.flatnonzero(colmap >= 0).max(initial=0))
    )
    out = _run(
        buf, nrows, kernel_map, len(wanted), columns, path, frame, line, engine, stop, threads
    )
    result = {name: out[k] for k, name in enumerate(wanted)}
    if string_cols:
        strings = _strings(buf, nrows, [j for _, j in string_cols])
        for (k, _), values in zip(string_cols, strings, strict=True):
            result[wanted[k]] = values
    return result


def _strings(buf: np.ndarray, nrows: int, cols: list[int]) -> list[np.ndarray]:
    lines = [raw.split() for raw in buf.tobytes().split(b"\n") if raw.strip()]
    return [np.array([ln[j].decode() for ln in lines[:nrows]], dtype=str) for j in cols]


def _run(buf, nrows, colmap, nout, columns, path, frame, line, engine, stop, threads=1):
    if engine not in (None, "c", "plain", "python"):
        raise ValueError(f"engine must be 'c', 'plain' or 'python', got {engine!r}")
    kernel = _kernel() if engine in (None, "c") else None
    if engine == "c" and kernel is None:
        raise RuntimeError(
            "engine='c': the C row parser granxr.io.dump._rows is not built (no C compiler "
            "at install time) or GRANXR_NO_C_PARSER is set"
        )
    if kernel is not None:
        out = np.empty((nout, nrows))  # one contiguous row per column
        chunks = row_chunks(buf, threads)
        if len(chunks) > 1 and _parse_chunks(kernel, buf, chunks, nrows, colmap, out, stop):
            status = OK
        else:  # one thread (also for a frame the chunks found wrong: its error, as always)
            status, row, col, found = kernel(buf, nrows, colmap, out, stop, 0)
        if status == OK:
            _fix_slow_tokens(buf, colmap, out)
            return out
    else:
        if engine != "python":  # no C kernel: the plain path, the reference for errors
            out = _plain_parse(buf, nrows, colmap, nout, stop >= len(colmap))
            if out is not None:
                return out
        status, row, col, found, out = _python_parse(buf, nrows, colmap, nout)
        if status == OK:
            return out
    msg, offset = _describe(buf, status, row, col, found, columns, nrows)
    where = None if line is None else line + line_number(buf, offset) - 1
    raise DumpFormatError(msg, path=path, frame=frame, line=where)


# a chunk of a frame parsed on its own thread holds at least this many bytes
_CHUNK_MIN_BYTES = 1 << 20


def row_chunks(buf: np.ndarray, threads: int) -> list[tuple[int, int]]:
    """Cut a frame's bytes at line ends into up to ``threads`` chunks of similar size.

    Each chunk but the last ends just after a ``\\n``; none is shorter than
    ``_CHUNK_MIN_BYTES`` (1 MiB) unless it is the only one. The chunks cover
    ``buf`` exactly, in order.

    Examples
    --------
    >>> import numpy as np
    >>> buf = np.frombuffer(b"1 2\\n3 4\\n5 6\\n", dtype=np.uint8)
    >>> row_chunks(buf, 2)  # 12 bytes: too small to split
    [(0, 12)]
    """
    size = len(buf)
    n = max(1, min(int(threads), size // _CHUNK_MIN_BYTES))
    bounds = [0]
    for k in range(1, n):
        cut = _line_end_after(buf, max(k * size // n, bounds[-1] + 1))
        if cut >= size:
            break
        bounds.append(cut)
    bounds.append(size)
    return list(zip(bounds[:-1], bounds[1:], strict=True))


def _line_end_after(buf: np.ndarray, target: int) -> int:
    """The offset just after the ``\\n`` that ends the line holding byte ``target - 1``
    (``len(buf)`` if that line has no ``\\n``)."""
    size, width = len(buf), 256
    while True:  # the window grows on every pass and stops at the end of buf
        hits = np.flatnonzero(buf[target - 1 : target - 1 + width] == 10)
        if len(hits):
            return target + int(hits[0])
        if target - 1 + width >= size:
            return size
        width *= 4


def _parse_chunks(kernel, buf, chunks, nrows, colmap, out, stop) -> bool:
    """Parse ``chunks`` of ``buf`` side by side into ``out``; False if any is not clean.

    Two passes on the ``"rows"`` pool, the calling thread taking the first chunk
    (the C kernel runs without the GIL, so the chunks parse at the same time):
    count the rows of each chunk (their offsets in ``out``), then parse each into
    its rows. A chunk's rows are counted as its line ends (LIGGGHTS writes no blank
    lines inside a frame); each chunk is then parsed with exactly that many rows, so
    a wrong count (a blank line) shows as a chunk with too few or too many rows.
    False when the counts do not add up to ``nrows`` or a chunk reports any problem:
    the caller then parses the frame on one thread, which names the problem exactly
    as always (and parses a frame with blank lines).
    """
    from granxr._threads import thread_pool
    from granxr.options import get_options

    pool = thread_pool("rows", get_options()["parse_threads"])

    def side_by_side(task):
        rest = [pool.submit(task, k) for k in range(1, len(chunks))]
        return [task(0), *(f.result() for f in rest)]

    from granxr.io.dump._ckernel import count_newlines  # the kernel is built: no GIL, no temporary

    def count(k):
        start, end = chunks[k]
        if k == len(chunks) - 1:  # trailing blanks are not rows; a last line without \\n is
            while end > start and buf[end - 1] in _BLANK_BYTES:
                end -= 1  # one byte per pass, down to start at most
            return count_newlines(buf, start, end) + (end > start)
        return count_newlines(buf, start, end)  # ends with \\n

    counts = side_by_side(count)
    if sum(counts) != nrows:
        return False
    row0 = np.concatenate([[0], np.cumsum(counts)[:-1]]).tolist()

    def parse(k):
        start, stop_byte = chunks[k]
        return kernel(buf[start:stop_byte], counts[k], colmap, out, stop, row0[k])[0]

    return all(status == OK for status in side_by_side(parse))


def _fix_slow_tokens(buf, colmap, out):
    """Re-parse with ``float()`` the values the kernel flagged as not exactly representable.

    The kernel's fast path is exact for up to 15 significant digits and
    moderate exponents (LIGGGHTS writes 6); longer tokens (``%.17g``) are
    marked with a NaN payload and parsed exactly here.
    """
    bad = np.isnan(out)
    if not bad.any():
        return
    from granxr.io.dump import _ckernel

    outs, rows = np.nonzero(bad)
    order = np.lexsort((outs, rows))  # token_spans walks the rows in order
    outs, rows = outs[order], rows[order]
    inverse = np.full(out.shape[0], -1, dtype=np.int64)
    for j, k in enumerate(colmap):
        if k >= 0:
            inverse[k] = j
    starts, ends = _ckernel.token_spans(buf, rows, inverse[outs])
    if (starts < 0).any():  # the kernel marked a token it then cannot find: a bug
        raise RuntimeError("the C row parser lost a token it marked for re-parsing")
    data = buf.tobytes()
    out[outs, rows] = [
        float(data[s:e]) for s, e in zip(starts.tolist(), ends.tolist(), strict=True)
    ]
