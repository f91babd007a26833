"""Each ``.gran`` method has its target function's parameters and forwards every one of them."""

from __future__ import annotations

import ast
import importlib
import inspect
import textwrap

import pytest

import granxr.accessor as accessor

CLASSES = [
    accessor.GranDatasetAccessor,
    accessor.GranDataArrayAccessor,
    accessor.GranDataTreeAccessor,
]
METHODS = [
    (cls, name)
    for cls in CLASSES
    for name, member in inspect.getmembers(cls)  # with the methods of its mixins
    if inspect.isfunction(member) and not name.startswith("_")
]


def _target(method):
    """The function a method imports and returns the call of, with the call node."""
    tree = ast.parse(textwrap.dedent(inspect.getsource(method)))
    body = tree.body[0].body
    imports = [node for node in body if isinstance(node, ast.ImportFrom)]
    returns = [node for node in body if isinstance(node, ast.Return)]
    assert len(imports) == 1 and len(imports[0].names) == 1, "one 'from ... import f' per method"
    assert len(returns) == 1 and isinstance(returns[0].value, ast.Call), "one 'return f(...)'"
    name = imports[0].names[0].name
    call = returns[0].value
    assert isinstance(call.func, ast.Name) and call.func.id == name
    return getattr(importlib.import_module(imports[0].module), name), call


def _norm(annotation):
    if annotation is inspect.Parameter.empty:
        return annotation
    return str(annotation).replace("'", '"')


def test_every_documented_accessor_method_is_checked():
    names = {f"{cls.__name__}.{name}" for cls, name in METHODS}
    assert len(names) == 43
    assert "GranDatasetAccessor.rdf" in names and "GranDataTreeAccessor.at_timestep" in names


@pytest.mark.parametrize(("cls", "name"), METHODS, ids=lambda v: getattr(v, "__name__", v))
def test_method_has_the_target_parameters(cls, name):
    method = getattr(cls, name)
    target, _ = _target(method)
    mine = list(inspect.signature(method).parameters.values())
    theirs = list(inspect.signature(target).parameters.values())
    assert mine[0].name == "self"
    got = [(p.name, p.kind, p.default, _norm(p.annotation)) for p in mine[1:]]
    want = [(p.name, p.kind, p.default, _norm(p.annotation)) for p in theirs[1:]]
    assert got == want, f"{cls.__name__}.{name} differs from {target.__module__}.{target.__name__}"


@pytest.mark.parametrize(("cls", "name"), METHODS, ids=lambda v: getattr(v, "__name__", v))
def test_method_forwards_the_object_and_every_parameter_by_name(cls, name):
    method = getattr(cls, name)
    _, call = _target(method)
    params = list(inspect.signature(method).parameters.values())[1:]
    first, *positional = call.args
    assert ast.unparse(first) == "self._obj"
    P = inspect.Parameter
    expect_pos = [p.name for p in params if p.kind == P.POSITIONAL_OR_KEYWORD]
    expect_kw = {p.name: p.name for p in params if p.kind == P.KEYWORD_ONLY}
    expect_var = [p.name for p in params if p.kind == P.VAR_KEYWORD]
    assert [ast.unparse(a) for a in positional] == expect_pos
    assert {k.arg: ast.unparse(k.value) for k in call.keywords if k.arg} == expect_kw
    assert [ast.unparse(k.value) for k in call.keywords if k.arg is None] == expect_var
    assert not any(p.kind == P.VAR_POSITIONAL for p in params)


def test_no_string_dispatch():
    modules = {inspect.getmodule(getattr(cls, name)) for cls, name in METHODS}
    assert accessor in modules  # and the private modules of the mixins it composes
    for module in modules:
        source = inspect.getsource(module)
        assert "importlib" not in source and "_call(" not in source
