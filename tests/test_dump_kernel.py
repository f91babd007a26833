"""The C dump row kernel (granxr/io/dump/_rows.c through _ckernel.py) against the reference.

The reference is ``granxr.io.dump.text._python_parse`` (``float()`` on ``bytes.split``
tokens). Generated blocks cover blank lines, leading/trailing blanks, tabs, CRLF, ``+``
signs, exponents, 17- to 25-digit tokens (re-parsed exactly), ints, huge and tiny
exponents, skipped columns, ``stop_col``, ``row0`` offsets and every status code.
"""

from __future__ import annotations

import os
import subprocess
import sys

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from granxr.io.dump import _ckernel
from granxr.io.dump import text as dump


def _needs_kernel():
    if dump._kernel() is None:
        pytest.skip("the C row parser is not built (or GRANXR_NO_C_PARSER is set)")


def test_the_c_kernel_is_built_and_used():
    # CI must run the compiled kernel: a silently broken build fails here
    if _ckernel.load() is None and not os.environ.get("CI"):
        pytest.skip("the C row parser is not built (no compiler) and CI is unset")
    assert _ckernel.load() is not None
    if os.environ.get("GRANXR_NO_C_PARSER", "") in ("", "0"):
        assert dump._kernel() is _ckernel.parse_block


def test_the_switch_turns_the_c_kernel_off():
    code = (
        "from granxr.io.dump import text; "
        "print(text._kernel() is None, text.parse_rows(b'1 2.5\\n', 1, ['a', 'b'], ['b'])['b'])"
    )
    env = dict(os.environ, GRANXR_NO_C_PARSER="1")
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True, env=env
    )
    assert out.stdout.split() == ["True", "[2.5]"]


_NUMBERS = st.one_of(
    st.from_regex(
        r"[+-]?([0-9]{1,25}(\.[0-9]{0,25})?|\.[0-9]{1,25})([eE][+-]?[0-9]{1,4})?", fullmatch=True
    ),
    st.floats(allow_nan=False, allow_infinity=False).flatmap(
        lambda v: st.sampled_from(["%g", "%.17g", "%.6e", "%+.3E", "%.0f", "%.12g"]).map(
            lambda f: f % v
        )
    ),
    st.integers(-(2**70), 2**70).map(str),
    st.sampled_from(
        [
            "-0",
            "+0.0",
            "0e999",
            "1e400",
            "-1e-400",
            "9007199254740993",
            "4.9e-324",
            "1.",
            ".5",
            "-.5e+3",
            "1e22",
            "1e23",
            "123456789012345678",
            "0.000000000000000000000012",
        ]
    ),
)
_BAD = st.sampled_from(
    [
        "1e",
        "1e+",
        "nan",
        "-inf",
        "Infinity",
        "1.2.3",
        "--1",
        "+-1",
        "1_0",
        "0x10",
        "1e5.5",
        "+",
        "-",
        ".",
        "e5",
        "1,5",
        "1d5",
        "\u0661".encode().decode("latin-1"),
        "12a",
    ]
)
_GAPS = st.sampled_from([" ", "\t", "  ", " \t ", "\r "])
_ENDS = st.sampled_from(["\n", "\r\n", " \n", "\t\r\n", " \r\r\n"])


@st.composite
def blocks(draw, bad):
    """(data, nrows, ncols): rows of number tokens; ``bad``: some rows wrong (length or token)."""
    ncols = draw(st.integers(1, 6))
    nrows = draw(st.integers(0, 8))
    lines = []
    for _ in range(nrows):
        tokens = draw(st.lists(_NUMBERS, min_size=ncols, max_size=ncols))
        if bad and draw(st.integers(0, 3)) == 0:
            kind = draw(st.sampled_from(["token", "short", "long"]))
            if kind == "token":
                tokens[draw(st.integers(0, ncols - 1))] = draw(_BAD)
            elif kind == "short":
                tokens = tokens[: draw(st.integers(1, ncols)) - 1] or []
            else:
                tokens += draw(st.lists(_NUMBERS, min_size=1, max_size=2))
        lead = draw(st.sampled_from(["", " ", "\t"]))
        lines.append(lead + "".join(t + draw(_GAPS) for t in tokens[:-1]) + "".join(tokens[-1:]))
        if draw(st.integers(0, 5)) == 0:
            lines.append(draw(st.sampled_from(["", "   ", "\t\r"])))  # a blank line
    data = "".join(line + draw(_ENDS) for line in lines)
    if data and draw(st.booleans()):
        data = data.rstrip("\r\n")  # the last line without its LF
    data += draw(st.sampled_from(["", "\n", "  ", "\n\n \n"]))
    announced = nrows + (draw(st.sampled_from([-1, 0, 0, 0, 1])) if bad else 0)
    return data.encode("latin-1"), max(announced, 0), ncols


def _kernel_parse(data, nrows, colmap, nout, stop, row0=0, spare=0):
    buf = np.frombuffer(data, dtype=np.uint8)
    out = np.full((nout, row0 + nrows + spare), -7.0)
    status = _ckernel.parse_block(buf, nrows, colmap, out, stop, row0)
    if status[0] == dump.OK:
        view = np.ascontiguousarray(out[:, row0 : row0 + nrows])
        dump._fix_slow_tokens(buf, colmap, view)
        out[:, row0 : row0 + nrows] = view
    return status, out


@settings(max_examples=150)
@given(blocks(bad=False), st.data())
def test_good_blocks_parse_to_the_reference_values(block, data):
    _needs_kernel()
    raw, nrows, ncols = block
    colmap = np.array(data.draw(st.permutations(range(ncols))), dtype=np.int64)
    colmap[np.array(data.draw(st.lists(st.booleans(), min_size=ncols, max_size=ncols)))] = -1
    nout = int((colmap >= 0).sum())
    colmap[colmap >= 0] = np.argsort(np.argsort(colmap[colmap >= 0]))  # 0..nout-1, shuffled
    ref_status, _, _, _, ref = dump._python_parse(np.frombuffer(raw, np.uint8), nrows, colmap, nout)
    assert ref_status == dump.OK
    row0, spare = data.draw(st.integers(0, 3)), data.draw(st.integers(0, 2))
    wanted = np.flatnonzero(colmap >= 0)
    stops = [ncols, int(wanted.max(initial=0))]  # every row checked / the rest skipped
    for stop in stops:
        status, out = _kernel_parse(raw, nrows, colmap, nout, stop, row0, spare)
        assert status == (dump.OK, nrows, 0, 0)
        got = out[:, row0 : row0 + nrows]
        np.testing.assert_array_equal(got, ref)
        assert np.array_equal(np.signbit(got), np.signbit(ref))
        assert (out[:, :row0] == -7.0).all() and (out[:, row0 + nrows :] == -7.0).all()


@settings(max_examples=150)
@given(blocks(bad=True))
def test_bad_blocks_give_the_reference_status_and_message(block):
    _needs_kernel()
    raw, nrows, ncols = block
    buf = np.frombuffer(raw, np.uint8)
    colmap = np.arange(ncols, dtype=np.int64)
    colmap[::2] = -1  # a skipped column is still counted, and its token not converted
    nout = int((colmap >= 0).sum())
    colmap[colmap >= 0] = np.arange(nout)
    ref = dump._python_parse(buf, nrows, colmap, nout)[:3]
    status, _ = _kernel_parse(raw, nrows, colmap, nout, ncols)
    if ref[0] == dump.BAD_NUMBER and colmap[ref[2]] < 0:
        # the reference rejects a bad token in a skipped column too; the kernel steps over it
        return
    if ref[0] in (dump.TOO_FEW_VALUES, dump.TOO_MANY_VALUES) and status[0] == dump.BAD_NUMBER:
        # a row of the wrong length that also holds a bad token: the kernel meets the token first
        assert status[1] == ref[1] and status[2] < ncols
        return
    assert status[:3] == ref
    if ref[0] != dump.OK:
        names = [f"c{k}" for k in range(ncols)]
        messages = set()
        for engine in ("c", "python"):
            with pytest.raises(dump.DumpFormatError) as info:
                dump.parse_rows(
                    raw, nrows, names, names[1::2], path="t.dump", line=5, engine=engine
                )
            messages.add(str(info.value))
        assert len(messages) == 1


def test_every_status_code_and_the_argument_checks():
    _needs_kernel()
    cases = {
        b"1 2\n3 4\n": (dump.OK, 2, 0, 0),
        b"1 2\n3\n": (dump.TOO_FEW_VALUES, 1, 1, 1),
        b"1 2\n3 4 5\n": (dump.TOO_MANY_VALUES, 1, 2, 3),
        b"1 2\n3 4x\n": (dump.BAD_NUMBER, 1, 1, 0),
        b"1 2\n\n  \n": (dump.TOO_FEW_ROWS, 1, 0, 0),
        b"1 2\n3 4\n5 6": (dump.TOO_MANY_ROWS, 2, 0, 0),
    }
    colmap = np.array([0, 1])
    for raw, expected in cases.items():
        buf = np.frombuffer(raw, np.uint8)
        assert _ckernel.parse_block(buf, 2, colmap, np.zeros((2, 2)), 2, 0) == expected, raw
    # a skipped token is stepped over up to the next blank, eight bytes at a time (control
    # and non-ASCII bytes are part of it), also where fewer than eight bytes are left
    for raw in (b"ab\x01cdefghijklmnop\xc3\xa9 2.5\n", b"\x01\x02\x03 2.5", b"abcdefghij 2.5 \r"):
        out = np.zeros((1, 1))
        status = _ckernel.parse_block(np.frombuffer(raw, np.uint8), 1, np.array([-1, 0]), out, 2, 0)
        assert status == (dump.OK, 1, 0, 0) and out[0, 0] == 2.5, raw
    buf = np.frombuffer(b"1 2\n", np.uint8)
    with pytest.raises(ValueError, match="fit"):
        _ckernel.parse_block(buf, 1, colmap, np.zeros((2, 3)), 2, 3)  # row0 + nrows > 3
    with pytest.raises(ValueError, match="colmap"):
        _ckernel.parse_block(buf, 1, np.array([0, 2]), np.zeros((2, 1)), 2, 0)
    with pytest.raises(TypeError, match="float64"):
        _ckernel.parse_block(buf, 1, colmap, np.zeros((2, 1), np.float32), 2, 0)
    with pytest.raises(TypeError, match="C-contiguous"):
        _ckernel.parse_block(buf, 1, colmap, np.zeros((3, 2)).T, 2, 0)
    with pytest.raises(TypeError, match="uint8"):
        _ckernel.parse_block(np.zeros(4), 1, colmap, np.zeros((2, 1)), 2, 0)


def test_token_spans_and_count_lines_match_bytes_split():
    _needs_kernel()
    raw = b" 1 22\t\r\n\n   \n3 44 555\n\t6 7 8"
    buf = np.frombuffer(raw, np.uint8)
    lines = [ln.split() for ln in raw.split(b"\n") if ln.strip()]
    rows = np.array([0, 0, 1, 2, 2, 2])
    cols = np.array([0, 1, 2, 0, 2, 3])  # (2, 3) is not there
    starts, ends = _ckernel.token_spans(buf, rows, cols)
    for r, c, s, e in zip(rows, cols, starts, ends, strict=True):
        if c < len(lines[r]):
            assert raw[s:e] == lines[r][c]
        else:
            assert (s, e) == (-1, -1)
    for start in range(len(raw)):
        for stop in range(start, len(raw) + 1, 3):
            expected = sum(1 for ln in raw[start:stop].split(b"\n") if ln.strip(b" \t\r"))
            assert _ckernel.count_lines(buf, start, stop) == expected


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_count_newlines_equals_bytes_count(seed):
    _needs_kernel()
    rng = np.random.default_rng(seed)
    raw = bytes(rng.choice(np.frombuffer(b"\n\n 1.5e-3\t\r", np.uint8), size=5000))
    buf = np.frombuffer(raw, np.uint8)
    for start, stop in [(0, len(raw)), (0, 0), (7, 8), *rng.integers(0, len(raw), (50, 2))]:
        start, stop = int(min(start, stop)), int(max(start, stop))
        assert _ckernel.count_newlines(buf, start, stop) == raw[start:stop].count(b"\n")
    assert _ckernel.count_newlines(buf, -5, len(raw) + 9) == raw.count(b"\n")  # clipped
