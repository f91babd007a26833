"""The runnable examples in the analysis docstrings (structure, volumes, imaging, ...) pass."""

from __future__ import annotations

import doctest
import importlib

import matplotlib
import pytest

matplotlib.use("Agg")

MODULES = [
    "granxr.analysis.structure",
    "granxr.analysis.rdf",
    "granxr.analysis.packing",
    "granxr.analysis.volumes",
    "granxr.analysis._frames",
    "granxr.analysis.mixing",
    "granxr.analysis.temporal",
    "granxr.analysis.imaging",
    "granxr.analysis.plot",
]


@pytest.mark.parametrize("name", MODULES)
def test_docstring_examples(name):
    module = importlib.import_module(name)
    result = doctest.testmod(module, optionflags=doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE)
    assert result.attempted > 0
    assert result.failed == 0
