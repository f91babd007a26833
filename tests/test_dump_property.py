"""Property-based tests of the text dump writer and parser (hypothesis).

- Any Dataset that :func:`granxr.testing.make_trajectory` can make round-trips exactly through
  ``to_dump`` (``%.17g``) and ``open_trajectory``.
- Random mutations of a valid dump give either a Dataset or a ``granxr.errors`` exception:
  never another exception type.

Both are marked ``slow`` (400 and 1,500 derandomized cases); ``make test`` runs them.
"""

from __future__ import annotations

import tempfile
import warnings
from pathlib import Path

import numpy as np
import pytest
import xarray as xr
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import granxr
from granxr.errors import GranxrError
from granxr.testing import DEFAULT_COLUMNS, make_trajectory

pytestmark = pytest.mark.slow

_SETTINGS = dict(deadline=None, suppress_health_check=list(HealthCheck), derandomize=True)


@st.composite
def trajectories(draw):
    columns = draw(
        st.lists(
            st.sampled_from(DEFAULT_COLUMNS), min_size=1, max_size=len(DEFAULT_COLUMNS), unique=True
        )
    )
    triclinic = draw(st.booleans())
    tilt = None
    if triclinic:
        tilt = tuple(draw(st.floats(-3e-3, 3e-3, allow_subnormal=False)) for _ in range(3))
    return make_trajectory(
        n_particles=draw(st.integers(0, 25)),
        n_frames=draw(st.integers(1, 4)),
        seed=draw(st.integers(0, 2**31)),
        columns=columns,
        boundary=draw(
            st.sampled_from(["ff ff ff", "pp pp fm", "pp pp pp", "mm mm mm", "ss fs pf"])
        ),
        tilt=tilt,
        insert_over_time=draw(st.booleans()),
        radius=draw(st.sampled_from([(2.5e-4, 5e-4), (1e-3, 1e-3)])),
    )


def _assert_exact(original: xr.Dataset, back: xr.Dataset) -> None:
    drop = [v for v in original.variables if v not in back.variables]
    assert not drop, f"lost in the round trip: {drop}"
    for name in original.variables:
        a, b = original[name], back[name]
        assert a.dims == b.dims, name
        assert a.dtype == b.dtype, (name, a.dtype, b.dtype)
        np.testing.assert_array_equal(a.values, b.values, err_msg=name)


# derandomized: the same cases every run, so a few hundred cover the strategy's corners;
# HYPOTHESIS_PROFILE=explore (tests/conftest.py) searches further at random
@pytest.mark.timeout(300)
@settings(max_examples=400, **_SETTINGS)
@given(trajectories())
def test_dump_round_trip_is_exact(ds):
    with (
        tempfile.TemporaryDirectory() as tmp,
        granxr.set_options(index_cache=False, progress=False),
    ):
        path = Path(tmp) / "traj.dump"
        ds.gran.to_dump(path)
        back = granxr.open_trajectory(path, dt=1e-5).load()
    _assert_exact(ds, back)


_VALID = None


def _valid_dump() -> bytes:
    global _VALID
    if _VALID is None:
        ds = make_trajectory(
            n_particles=6, n_frames=3, seed=11, insert_over_time=True, tilt=(1e-3, 0, 0)
        )
        with tempfile.TemporaryDirectory() as tmp:
            path = Path(tmp) / "seed.dump"
            ds.gran.to_dump(path, fmt="%g")
            _VALID = path.read_bytes()
    return _VALID


_TOKENS = [
    b"nan",
    b"inf",
    b"-",
    b"1e999",
    b"ITEM:",
    b"ITEM: ATOMS",
    b"ITEM: TIMESTEP",
    b"\n",
    b" ",
    b"abc",
    b"0x10",
    b"1" * 40,
    b"\x00",
    b"\xff\xfe",
    b"-1",
    b"999999999999999999999",
    b"\r",
]


@st.composite
def mutations(draw):
    data = bytearray(_valid_dump())
    for _ in range(draw(st.integers(1, 3))):
        kind = draw(st.sampled_from(["delete", "insert", "replace", "truncate", "duplicate_line"]))
        pos = draw(st.integers(0, max(len(data) - 1, 0)))
        if kind == "delete":
            del data[pos : pos + draw(st.integers(1, 40))]
        elif kind == "insert":
            data[pos:pos] = draw(st.sampled_from(_TOKENS))
        elif kind == "replace":
            token = draw(st.sampled_from(_TOKENS))
            data[pos : pos + len(token)] = token
        elif kind == "truncate":
            del data[pos:]
        else:
            start = data.rfind(b"\n", 0, pos) + 1
            end = data.find(b"\n", pos)
            end = len(data) if end < 0 else end + 1
            data[end:end] = data[start:end]
    return bytes(data)


@pytest.mark.timeout(300)
@settings(max_examples=1500, **_SETTINGS)
@given(mutations())
def test_mutated_dumps_raise_only_granxr_errors(blob):
    with (
        tempfile.TemporaryDirectory() as tmp,
        granxr.set_options(index_cache=False, progress=False),
    ):
        path = Path(tmp) / "mutant.dump"
        path.write_bytes(blob)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            try:
                ds = granxr.open_trajectory(path)
                ds.load()
            except GranxrError as exc:
                assert "mutant.dump" in str(exc)
