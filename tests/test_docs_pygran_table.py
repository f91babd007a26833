"""Every granxr name in the 'Coming from PyGran' table exists, so the page cannot rot silently."""

from __future__ import annotations

import re
from pathlib import Path

import pytest
from _names import resolve

import granxr

PAGE = Path(__file__).parent.parent / "docs" / "coming-from-pygran.md"


def _granxr_names() -> list[str]:
    rows = [line for line in PAGE.read_text().splitlines() if line.startswith("| `")]
    names = set()
    for row in rows:
        granxr_cell = row.split("|")[2]
        names.update(re.findall(r"granxr(?:\.\w+)+", granxr_cell))
    return sorted(names)


def _accessor_methods() -> list[str]:
    rows = [line for line in PAGE.read_text().splitlines() if line.startswith("| `")]
    return sorted({m for row in rows for m in re.findall(r"\.gran\.(\w+)\(", row.split("|")[2])})


def test_table_is_not_empty():
    assert len(_granxr_names()) >= 12
    assert len(_accessor_methods()) >= 12


@pytest.mark.parametrize("name", _granxr_names())
def test_granxr_name_exists(name):
    assert resolve(name) is not None


@pytest.mark.parametrize("method", _accessor_methods())
def test_accessor_method_exists(method):
    ds = granxr.testing.make_trajectory(n_particles=3, n_frames=1)
    assert callable(getattr(ds.gran, method, None))
