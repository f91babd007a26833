"""The Examples sections of the selection / neighbour modules run and give what they show."""

from __future__ import annotations

import doctest
import importlib

import pytest

MODULES = [
    "granxr.analysis.geometry",
    "granxr.analysis.neighbors",
    "granxr.analysis.regions",
    "granxr.regions",
    "granxr.analysis.select",
    "granxr.analysis.concat",
    "granxr.analysis.forcechains",
]


@pytest.mark.parametrize("name", MODULES)
def test_examples_run(name):
    result = doctest.testmod(importlib.import_module(name), optionflags=doctest.ELLIPSIS)
    assert result.attempted > 0 and result.failed == 0
