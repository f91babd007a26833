"""The C dump row parser (``granxr/io/dump/_rows.c``), loaded with ctypes.

The extension module ``granxr.io.dump._rows`` is built at install time
(``setup.py``, optional: without a compiler the plain Python/NumPy parser of
:mod:`granxr.io.dump.text` is used). Its file is loaded with :class:`ctypes.CDLL`,
whose calls release the GIL, so chunks of one frame parse on threads side by side.

The grammar and status codes are those of ``granxr.io.dump.text._python_parse``,
the reference these functions are tested against. Numbers with at most 19
digits, a mantissa below 2**53 and a decimal exponent within +-22 are converted
exactly in C (Clinger's fast path); anything else (e.g. 17-digit ``%.17g``
output) is marked NaN and re-parsed exactly with ``float()`` by the caller. NaN
cannot come from the file: ``nan`` text is rejected as a bad number.

Every argument is checked here (dtype, contiguity, shape, bounds) before its
pointer reaches C, and the C code checks again that it never writes outside
``out``.
"""

from __future__ import annotations

import ctypes

import numpy as np

from granxr._clib import open_extension

__all__ = ["count_lines", "count_newlines", "load", "parse_block", "token_spans"]

_LIB: list = []  # [CDLL or None] once load() has run


def load():
    """The loaded C library, or None when the extension was not built (no compiler).

    Examples
    --------
    >>> lib = load()
    >>> lib is None or callable(lib.granxr_parse_block)
    True
    """
    if not _LIB:
        _LIB.append(_open())
    return _LIB[0]


def _open():
    lib = open_extension("granxr.io.dump._rows")
    if lib is None:
        return None
    i64, ptr = ctypes.c_int64, ctypes.c_void_p
    lib.granxr_parse_block.restype = i64
    lib.granxr_parse_block.argtypes = [ptr, i64, i64, ptr, i64, ptr, i64, i64, i64, i64, ptr]
    lib.granxr_token_spans.restype = None
    lib.granxr_token_spans.argtypes = [ptr, i64, ptr, ptr, i64, ptr, ptr]
    lib.granxr_count_lines.restype = i64
    lib.granxr_count_lines.argtypes = [ptr, i64, i64]
    lib.granxr_count_newlines.restype = i64
    lib.granxr_count_newlines.argtypes = [ptr, i64, i64]
    return lib


def _bytes(buf) -> np.ndarray:
    arr = np.asarray(buf)
    if arr.dtype != np.uint8 or arr.ndim != 1:
        raise TypeError(f"buf must be a 1-D uint8 array, got {arr.dtype} with shape {arr.shape}")
    return np.ascontiguousarray(arr)


def parse_block(buf, nrows, colmap, out, stop_col, row0):
    """Parse ``nrows`` rows of ``len(colmap)`` tokens into ``out[colmap[j], row0 + row]``.

    ``colmap[j] = -1`` skips column ``j`` (its bytes are stepped over, not
    converted). After column ``stop_col`` the rest of a row is skipped without
    counting its values (pass ``len(colmap)`` to check every row's length).
    ``row0`` places the rows of one chunk of a frame into the frame's ``out``
    (a C-contiguous float64 array of shape ``(nout, frame rows)``).

    Returns
    -------
    tuple of int
        ``(status, row, col, found)``, the status codes of
        ``granxr.io.dump.text`` (``OK`` is 0).

    Examples
    --------
    >>> import numpy as np
    >>> if load() is not None:
    ...     out = np.zeros((1, 2))
    ...     buf = np.frombuffer(b"1 0.5\\n2 -2.5e-1\\n", np.uint8)
    ...     status = parse_block(buf, 2, np.array([-1, 0]), out, 2, 0)
    ...     assert status == (0, 2, 0, 0) and out.tolist() == [[0.5, -0.25]]
    """
    lib = load()
    if lib is None:
        raise RuntimeError("the C row parser granxr.io.dump._rows is not built")
    buf = _bytes(buf)
    colmap = np.ascontiguousarray(colmap, dtype=np.int64)
    if not (
        isinstance(out, np.ndarray)
        and out.dtype == np.float64
        and out.ndim == 2
        and out.flags.c_contiguous
        and out.flags.writeable
    ):
        raise TypeError("out must be a writeable C-contiguous 2-D float64 array")
    nrows, stop_col, row0 = int(nrows), int(stop_col), int(row0)
    nout, out_cols = out.shape
    if colmap.ndim != 1 or (len(colmap) and int(colmap.max()) >= nout):
        raise ValueError(f"colmap must be 1-D with values below {nout} (out's rows)")
    if nrows < 0 or row0 < 0 or row0 + nrows > out_cols:
        raise ValueError(f"rows {row0}..{row0 + nrows} do not fit out's {out_cols} columns")
    result = np.zeros(4, dtype=np.int64)
    status = lib.granxr_parse_block(
        buf.ctypes.data,
        len(buf),
        nrows,
        colmap.ctypes.data,
        len(colmap),
        out.ctypes.data,
        nout,
        out_cols,
        stop_col,
        row0,
        result.ctypes.data,
    )
    if status == -2:
        raise MemoryError("the C row parser could not allocate the last line's copy")
    if status < 0:  # the checks above make this unreachable
        raise ValueError("the C row parser refused its arguments")
    return tuple(result.tolist())


def token_spans(buf, rows, cols):
    """Byte spans of the tokens at (rows[k], cols[k]); ``rows`` must be ascending.

    Rows count the non-blank lines of ``buf``. A token that is not there gets the
    span ``(-1, -1)``.

    Examples
    --------
    >>> import numpy as np
    >>> if load() is not None:
    ...     buf = np.frombuffer(b"1 22\\n\\n3 44\\n", np.uint8)
    ...     starts, ends = token_spans(buf, np.array([0, 1]), np.array([1, 1]))
    ...     assert starts.tolist() == [2, 8] and ends.tolist() == [4, 10]
    """
    lib = load()
    if lib is None:
        raise RuntimeError("the C row parser granxr.io.dump._rows is not built")
    buf = _bytes(buf)
    rows = np.ascontiguousarray(rows, dtype=np.int64)
    cols = np.ascontiguousarray(cols, dtype=np.int64)
    if rows.shape != cols.shape or rows.ndim != 1:
        raise ValueError("rows and cols must be 1-D arrays of one length")
    starts = np.empty(len(rows), dtype=np.int64)
    ends = np.empty(len(rows), dtype=np.int64)
    lib.granxr_token_spans(
        buf.ctypes.data,
        len(buf),
        rows.ctypes.data,
        cols.ctypes.data,
        len(rows),
        starts.ctypes.data,
        ends.ctypes.data,
    )
    return starts, ends


def count_lines(buf, start, stop):
    """Number of non-blank lines in ``buf[start:stop]`` (blanks: space, tab, CR).

    Examples
    --------
    >>> import numpy as np
    >>> if load() is not None:
    ...     assert count_lines(np.frombuffer(b"1 2\\n \\t\\n3", np.uint8), 0, 9) == 2
    """
    return _count("granxr_count_lines", buf, start, stop)


def count_newlines(buf, start, stop):
    """Number of ``\\n`` bytes in ``buf[start:stop]`` (blank lines count too).

    Equals ``np.count_nonzero(buf[start:stop] == 10)`` without its temporary
    array, and runs without the GIL.

    Examples
    --------
    >>> import numpy as np
    >>> if load() is not None:
    ...     assert count_newlines(np.frombuffer(b"1 2\\n\\n3\\n", np.uint8), 0, 7) == 3
    """
    return _count("granxr_count_newlines", buf, start, stop)


def _count(name, buf, start, stop) -> int:
    """Call the C counter ``name`` on ``buf[start:stop]`` (clipped to ``buf``)."""
    lib = load()
    if lib is None:
        raise RuntimeError("the C row parser granxr.io.dump._rows is not built")
    buf = _bytes(buf)
    start, stop = max(0, int(start)), min(len(buf), int(stop))
    if stop <= start:
        return 0
    return int(getattr(lib, name)(buf.ctypes.data, start, stop))
