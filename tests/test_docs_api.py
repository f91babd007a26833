"""The API reference is complete and every documented function shows an example.

- every public method of the ``.gran`` accessor is listed in ``docs/api/accessor.rst``;
- every function and class named by an ``autofunction``/``autoclass`` directive in
  ``docs/api/*.rst`` exists, and every such function has a numpydoc ``Examples`` section.
"""

from __future__ import annotations

import inspect
import re
from pathlib import Path

import pytest
from _names import resolve

from granxr import accessor

API = Path(__file__).parent.parent / "docs" / "api"


def _documented() -> list[tuple[str, str]]:
    found = []
    for rst in sorted(API.glob("*.rst")):
        text = rst.read_text()
        for kind, name in re.findall(r"^\.\. auto(function|class):: ([\w.]+)", text, re.M):
            found.append((kind, name))
    return found


def test_the_reference_documents_many_names():
    assert len(_documented()) >= 60


@pytest.mark.parametrize(("kind", "name"), _documented(), ids=[n for _, n in _documented()])
def test_documented_name_exists_and_has_an_example(kind, name):
    obj = resolve(name)
    if kind == "class":
        return  # classes: existence (many are result containers documented by their fields)
    doc = inspect.getdoc(obj) or ""
    assert "Examples" in doc, f"{name} has no Examples section"


@pytest.mark.parametrize("cls", [accessor.GranDatasetAccessor, accessor.GranDataArrayAccessor])
def test_every_accessor_method_is_in_the_reference(cls):
    listed = (API / "accessor.rst").read_text()
    prefix = "Dataset" if cls is accessor.GranDatasetAccessor else "DataArray"
    methods = [n for n, v in inspect.getmembers(cls) if callable(v) and not n.startswith("_")]
    assert methods
    for name in methods:
        assert f"{prefix}.gran.{name}" in listed, name
