"""numba byte parser for dump rows (imported only when a frame is parsed).

The grammar and status codes are those of ``granxr.io.dump.text._python_parse``,
which is the reference this kernel is tested against. Numbers with a mantissa
below 2**53 and a decimal exponent within +-22 are converted exactly here
(Clinger's fast path: one correctly rounded multiply or divide); anything
else (e.g. 17-digit ``%.17g`` output) is marked NaN and re-parsed exactly with
``float()`` by the caller. NaN cannot come from the file: ``nan`` text is
rejected as a bad number.
"""

from __future__ import annotations

import numpy as np
from numba import njit

_POW10 = np.array([10.0**k for k in range(23)])
_TWO53 = 1 << 53

OK, TOO_FEW_VALUES, TOO_MANY_VALUES, BAD_NUMBER, TOO_FEW_ROWS, TOO_MANY_ROWS = range(6)


@njit(cache=True, nogil=True, inline="always")
def _is_space(c):
    return c == 32 or c == 9 or c == 13


@njit(cache=True, nogil=True, inline="always")
def _number(buf, pos, end, pow10):
    """Parse one number at buf[pos]; return (value, new_pos, ok)."""
    neg = False
    c = buf[pos]
    if c == 45 or c == 43:  # - +
        neg = c == 45
        pos += 1
    mant = np.uint64(0)
    ndig = 0  # significant digits accumulated
    dropped = 0  # digits beyond 19 (scale the exponent)
    exp10 = 0
    any_digit = False
    exact = True
    while pos < end:
        c = buf[pos]
        if c < 48 or c > 57:
            break
        any_digit = True
        if ndig < 19:
            if mant != 0 or c != 48:
                mant = mant * np.uint64(10) + np.uint64(c - 48)
                ndig += 1
        else:
            dropped += 1
            exact = False
        pos += 1
    if pos < end and buf[pos] == 46:  # .
        pos += 1
        while pos < end:
            c = buf[pos]
            if c < 48 or c > 57:
                break
            any_digit = True
            if ndig < 19:
                if mant != 0 or c != 48:
                    mant = mant * np.uint64(10) + np.uint64(c - 48)
                    ndig += 1
                exp10 -= 1
            elif c != 48:
                exact = False
            pos += 1
    if not any_digit:
        return 0.0, pos, False
    if pos < end and (buf[pos] == 101 or buf[pos] == 69):  # e E
        pos += 1
        eneg = False
        if pos < end and (buf[pos] == 45 or buf[pos] == 43):
            eneg = buf[pos] == 45
            pos += 1
        e = 0
        edig = 0
        while pos < end:
            c = buf[pos]
            if c < 48 or c > 57:
                break
            if e < 100000:
                e = e * 10 + (c - 48)
            edig += 1
            pos += 1
        if edig == 0:
            return 0.0, pos, False
        exp10 += -e if eneg else e
    # the token must end here
    if pos < end and not (_is_space(buf[pos]) or buf[pos] == 10):
        return 0.0, pos, False
    exp10 += dropped
    if mant == 0:
        value = 0.0
    elif exact and mant < np.uint64(_TWO53) and -22 <= exp10 <= 22:
        value = float(mant)
        if exp10 >= 0:
            value = value * pow10[exp10]
        else:
            value = value / pow10[-exp10]
    else:
        value = np.nan  # exact re-parse by the caller
        return value, pos, True
    return (-value if neg else value), pos, True


@njit(cache=True, nogil=True)
def parse_block(buf, nrows, colmap, out, stop_col, row0):
    """Parse ``nrows`` rows of ``len(colmap)`` tokens into ``out[colmap[j], row0 + row]``.

    ``colmap[j] = -1`` skips column ``j``. After column ``stop_col`` the rest of
    a row is skipped without counting its values (pass ``len(colmap)`` to check
    every row's length). ``row0`` places the rows of one chunk of a frame into
    the frame's ``out``. Returns ``(status, row, col, found)``.
    """
    pow10 = _POW10
    end = buf.shape[0]
    ncols = colmap.shape[0]
    pos = 0
    row = 0
    while pos < end:
        # skip leading blanks; empty lines are ignored
        while pos < end and _is_space(buf[pos]):
            pos += 1
        if pos >= end:
            break
        if buf[pos] == 10:
            pos += 1
            continue
        if row >= nrows:
            return TOO_MANY_ROWS, row, 0, 0
        col = 0
        while True:
            while pos < end and _is_space(buf[pos]):
                pos += 1
            if pos >= end or buf[pos] == 10:
                break
            if col >= ncols:
                return TOO_MANY_VALUES, row, col, col + 1
            if col > stop_col:  # nothing more wanted in this row
                while pos < end and buf[pos] != 10:
                    pos += 1
                col = ncols
                break
            oc = colmap[col]
            if oc < 0:
                while pos < end and not (_is_space(buf[pos]) or buf[pos] == 10):
                    pos += 1
            else:
                value, pos, ok = _number(buf, pos, end, pow10)
                if not ok:
                    return BAD_NUMBER, row, col, 0
                out[oc, row0 + row] = value
            col += 1
        if col < ncols:
            return TOO_FEW_VALUES, row, col, col
        row += 1
        pos += 1
    if row < nrows:
        return TOO_FEW_ROWS, row, 0, 0
    return OK, row, 0, 0


@njit(cache=True, nogil=True)
def token_spans(buf, rows, cols):
    """Byte spans of the tokens at (rows[k], cols[k]); ``rows`` must be ascending."""
    n = rows.shape[0]
    starts = np.empty(n, dtype=np.int64)
    ends = np.empty(n, dtype=np.int64)
    end = buf.shape[0]
    pos = 0
    row = 0
    k = 0
    while k < n and pos < end:
        while pos < end and _is_space(buf[pos]):
            pos += 1
        if pos < end and buf[pos] == 10:
            pos += 1
            continue
        line_start = pos
        while k < n and rows[k] == row:
            p = line_start
            col = 0
            while True:
                while p < end and _is_space(buf[p]):
                    p += 1
                s = p
                while p < end and not (_is_space(buf[p]) or buf[p] == 10):
                    p += 1
                if col == cols[k]:
                    starts[k] = s
                    ends[k] = p
                    break
                col += 1
            k += 1
        while pos < end and buf[pos] != 10:
            pos += 1
        pos += 1
        row += 1
    return starts, ends


@njit(cache=True, nogil=True)
def count_lines(buf, start, stop):
    """Number of non-blank lines in buf[start:stop]."""
    n = 0
    blank = True
    for i in range(start, stop):
        c = buf[i]
        if c == 10:
            if not blank:
                n += 1
            blank = True
        elif not _is_space(c):
            blank = False
    if not blank:
        n += 1
    return n
