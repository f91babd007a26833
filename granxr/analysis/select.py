"""Per-frame particle selection by region, boolean mask or query string.

:func:`select` keeps the particles that satisfy a condition *in each frame*:
a particle that is outside in frame k becomes absent in frame k (NaN for
float variables, the integer fill value for integer ones), exactly as a
particle that does not exist yet. ``drop=True`` also removes the particles
that are never selected.

Query strings are parsed with :mod:`ast` and evaluated by a small tree walker
that accepts only variable and coordinate names, numbers, arithmetic
(``+ - * / // % **``), comparisons (also chained, ``0 <= z <= 1e-3``), ``&``,
``|``, ``~`` and the functions ``abs`` and ``sqrt``; nothing else is run.
As in :meth:`pandas.DataFrame.query`, ``&``, ``|`` and ``~`` bind more loosely
than comparisons, so ``"type == 2 & radius > 5e-4"`` means
``(type == 2) & (radius > 5e-4)``. Names that are not identifiers go in
backticks: ```f_avgv[1]` > 0``.

:func:`iter_particles` walks the particles of one frame one by one — the slow
path, for quick looks and porting PyGran loops (``for p in frame``); use
vectorised selections for anything large.

Examples
--------
>>> from granxr.testing import make_trajectory
>>> ds = make_trajectory(n_particles=100, n_frames=2, seed=0)
>>> big = select(ds, "type == 2 & radius > 4e-4")
>>> bool((big.radius > 4e-4).sum() == big.radius.notnull().sum())
True
"""

from __future__ import annotations

import ast
import io
import re
import tokenize
from collections.abc import Iterator
from typing import Any

import numpy as np
import xarray as xr

from granxr.analysis.regions import Region
from granxr.errors import QueryError

__all__ = ["select", "query_mask", "iter_particles", "parent_of"]

PARENT_KEY = "granxr_parent"

_BINOPS = {
    ast.Add: lambda a, b: a + b,
    ast.Sub: lambda a, b: a - b,
    ast.Mult: lambda a, b: a * b,
    ast.Div: lambda a, b: a / b,
    ast.FloorDiv: lambda a, b: a // b,
    ast.Mod: lambda a, b: a % b,
    ast.Pow: lambda a, b: a**b,
}
_CMPOPS = {
    ast.Eq: lambda a, b: a == b,
    ast.NotEq: lambda a, b: a != b,
    ast.Lt: lambda a, b: a < b,
    ast.LtE: lambda a, b: a <= b,
    ast.Gt: lambda a, b: a > b,
    ast.GtE: lambda a, b: a >= b,
}
_FUNCS = {"abs": abs, "sqrt": np.sqrt}
_BACKTICK = re.compile(r"`([^`]+)`")


def _to_python_syntax(query: str) -> tuple[str, dict[str, str]]:
    """Backtick names → placeholders; ``& | ~`` → ``and or not`` (looser than comparisons)."""
    names: dict[str, str] = {}

    def hold(match: re.Match) -> str:
        key = f"__granxr_name_{len(names)}"
        names[key] = match.group(1)
        return key

    text = _BACKTICK.sub(hold, query)
    swap = {"&": "and", "|": "or", "~": "not"}
    try:
        tokens = list(tokenize.generate_tokens(io.StringIO(text).readline))
    except (tokenize.TokenError, SyntaxError) as err:
        raise QueryError(f"cannot parse query {query!r}: {err}") from None
    out = []
    for tok in tokens:
        if tok.type == tokenize.OP and tok.string in swap:
            out.append((tokenize.NAME, swap[tok.string]))
        else:
            out.append((tok.type, tok.string))
    return tokenize.untokenize(out), names


class _Evaluator:
    def __init__(self, ds: xr.Dataset, query: str, names: dict[str, str]) -> None:
        self.ds, self.query, self.names = ds, query, names

    def fail(self, node: ast.AST, what: str) -> QueryError:
        return QueryError(
            f"query {self.query!r}: {what} is not allowed; a query may use only variable "
            "names, numbers, + - * / // % **, comparisons, & | ~ and abs()/sqrt()"
        )

    def __call__(self, node: ast.AST) -> Any:
        method = getattr(self, "visit_" + type(node).__name__, None)
        if method is None:
            raise self.fail(node, f"{type(node).__name__.lower()} syntax")
        return method(node)

    def visit_Expression(self, node: ast.Expression) -> Any:
        return self(node.body)

    def visit_Constant(self, node: ast.Constant) -> Any:
        if isinstance(node.value, bool | int | float) and not isinstance(node.value, complex):
            return node.value
        raise self.fail(node, f"the constant {node.value!r}")

    def visit_Name(self, node: ast.Name) -> Any:
        name = self.names.get(node.id, node.id)
        if name in self.ds.variables:
            return self.ds[name]
        raise QueryError(
            f"query {self.query!r}: unknown name {name!r}; "
            f"variables: {sorted(map(str, self.ds.variables))}"
        )

    def visit_BinOp(self, node: ast.BinOp) -> Any:
        op = _BINOPS.get(type(node.op))
        if op is None:
            raise self.fail(node, f"the operator {type(node.op).__name__}")
        return op(self(node.left), self(node.right))

    def visit_UnaryOp(self, node: ast.UnaryOp) -> Any:
        value = self(node.operand)
        if isinstance(node.op, ast.USub):
            return -value
        if isinstance(node.op, ast.UAdd):
            return +value
        if isinstance(node.op, ast.Not):
            return ~_as_bool(value, self)
        raise self.fail(node, f"the operator {type(node.op).__name__}")

    def visit_BoolOp(self, node: ast.BoolOp) -> Any:
        values = [_as_bool(self(v), self) for v in node.values]
        out = values[0]
        for v in values[1:]:
            out = (out & v) if isinstance(node.op, ast.And) else (out | v)
        return out

    def visit_Compare(self, node: ast.Compare) -> Any:
        left = self(node.left)
        result = None
        for op, comp in zip(node.ops, node.comparators, strict=True):
            fn = _CMPOPS.get(type(op))
            if fn is None:
                raise self.fail(node, f"the comparison {type(op).__name__}")
            right = self(comp)
            part = fn(left, right)
            result = part if result is None else (result & part)
            left = right
        return result

    def visit_Call(self, node: ast.Call) -> Any:
        if not isinstance(node.func, ast.Name) or node.func.id not in _FUNCS:
            raise self.fail(node, "a call of " + ast.unparse(node.func))
        if node.keywords or len(node.args) != 1:
            raise self.fail(node, f"{node.func.id}() with other than one argument")
        return _FUNCS[node.func.id](self(node.args[0]))


def _as_bool(value: Any, ev: _Evaluator) -> Any:
    dtype = getattr(value, "dtype", None)
    if isinstance(value, bool) or (dtype is not None and dtype.kind == "b"):
        return value
    raise QueryError(f"query {ev.query!r}: & | ~ need conditions (comparisons) on both sides")


def query_mask(ds: xr.Dataset, query: str) -> xr.DataArray:
    """Evaluate a query string over ``ds``'s variables into a boolean DataArray.

    Parameters
    ----------
    ds : xarray.Dataset
    query : str
        E.g. ``"(x**2 + y**2 <= 2.5e-7) & (z >= 0) & (z <= 1e-3)"``.

    Returns
    -------
    xarray.DataArray of bool
        Lazy on dask-backed Datasets.

    Raises
    ------
    granxr.errors.QueryError
        Syntax outside the allowed subset, unknown names, or a result that is
        not a condition.

    Examples
    --------
    >>> from granxr.testing import make_trajectory
    >>> ds = make_trajectory(n_particles=20, n_frames=1, seed=2)
    >>> query_mask(ds, "0 <= z <= 5e-3").dtype
    dtype('bool')
    >>> query_mask(ds, "__import__('os')")  # doctest: +ELLIPSIS
    Traceback (most recent call last):
    ...
    granxr.errors.QueryError: query "__import__('os')": a call of __import__ is not allowed; ...
    """
    if not isinstance(query, str) or not query.strip():
        raise QueryError(f"a query must be a non-empty string, got {query!r}")
    text, names = _to_python_syntax(query)
    try:
        tree = ast.parse(text.strip(), mode="eval")
    except SyntaxError as err:
        raise QueryError(f"cannot parse query {query!r}: {err.msg}") from None
    ev = _Evaluator(ds, query, names)
    result = ev(tree)
    if not isinstance(result, xr.DataArray) or result.dtype != bool:
        raise QueryError(
            f"query {query!r} is not a condition over variables (got {type(result).__name__})"
        )
    return result


def _mask_for(ds: xr.Dataset, selection: Any) -> xr.DataArray:
    if isinstance(selection, Region):
        return selection.contains(ds)
    if isinstance(selection, str):
        return query_mask(ds, selection)
    if isinstance(selection, xr.DataArray):
        if selection.dtype != bool:
            raise TypeError(f"a mask must be boolean, got dtype {selection.dtype}")
        extra = set(selection.dims) - {"frame", "particle"}
        if extra:
            raise ValueError(f"a mask may have dims frame and particle only, not {sorted(extra)}")
        return selection
    raise TypeError(
        "select needs a granxr.regions region, a boolean DataArray or a query string, "
        f"not {type(selection).__name__}"
    )


def _masked(var: xr.DataArray, mask: xr.DataArray) -> xr.DataArray:
    if np.issubdtype(var.dtype, np.integer):
        fill = var.encoding.get("_FillValue", var.attrs.get("_FillValue"))
        if fill is None:
            from granxr.testing import INT_FILL as fill
        out = var.where(mask, other=var.dtype.type(fill))
        out.encoding = dict(var.encoding)
        out.encoding.setdefault("_FillValue", fill)
        return out
    if np.issubdtype(var.dtype, np.floating):
        return var.where(mask)
    return var.where(mask, other=var.dtype.type()) if var.dtype.kind in "US" else var


def _shares_coords(mask: xr.DataArray, ds: xr.Dataset) -> bool:
    """Whether ``mask`` has only coordinates of ``ds`` (the same) and its dims' sizes and
    indexes: masking ``ds``'s DataArrays by it would align and merge nothing."""
    if not isinstance(mask, xr.DataArray) or any(
        d not in ds.dims or ds.sizes[d] != n for d, n in mask.sizes.items()
    ):
        return False
    own = ds.variables
    if any((d in own) != (d in mask.coords) for d in mask.dims):
        return False
    return all(
        k in ds.coords and (var is own[k] or var.identical(own[k]))
        for k, var in mask.coords.variables.items()
    )


def _where(var: xr.Variable, cond: xr.Variable, other: Any) -> xr.Variable:
    """``var.where(cond, other)`` (``other`` of ``var``'s dtype): numpy's where on numpy data
    (cond broadcast to ``var``'s dims), xarray's otherwise."""
    if type(var._data) is not np.ndarray or type(cond._data) is not np.ndarray:
        return var.where(cond, other=other)
    c = cond.transpose(*[d for d in var.dims if d in cond.dims]).values
    c = c.reshape([var.sizes[d] if d in cond.dims else 1 for d in var.dims])
    return xr.Variable(var.dims, np.where(c, var.values, other), fastpath=True)


def _masked_variable(var: xr.Variable, cond: xr.Variable) -> xr.Variable:
    """:func:`_masked` on Variables (the same values, dims, dtype, attrs and encoding)."""
    if var.dtype.kind not in "iufUS":
        return var
    if np.issubdtype(var.dtype, np.integer):
        fill = var.encoding.get("_FillValue", var.attrs.get("_FillValue"))
        if fill is None:
            from granxr.testing import INT_FILL as fill
        out = _where(var, cond, var.dtype.type(fill))
        out.encoding = dict(var.encoding)
        out.encoding.setdefault("_FillValue", fill)
    elif np.issubdtype(var.dtype, np.floating):
        out = _where(var, cond, np.array(np.nan, dtype=var.dtype))
        out.encoding = {}
    else:
        out = var.where(cond, other=var.dtype.type())
        out.encoding = {}
    out.attrs = dict(var.attrs)
    return out


def select(
    ds: xr.Dataset, selection: Region | xr.DataArray | str, *, drop: bool = False
) -> xr.Dataset:
    """Keep, in each frame, the particles inside a region / mask / query.

    Parameters
    ----------
    ds : xarray.Dataset
        Particles Dataset (``frame``, ``particle``).
    selection : Region, boolean DataArray or str
        A :mod:`granxr.regions` region, a boolean mask over ``(frame,
        particle)`` (or ``particle`` only), or a query string (see the module
        docs for the allowed syntax).
    drop : bool
        Also remove particles never selected in any frame (computes the mask
        when the Dataset is dask-backed, since the shape depends on it).

    Returns
    -------
    xarray.Dataset
        Same variables; unselected particles absent per frame (float → NaN,
        integer → the variable's ``_FillValue``); ``natoms`` counts the
        selected particles. Lazy on dask unless ``drop=True``. The Dataset
        selected from is kept in ``encoding["granxr_parent"]`` (see
        :func:`parent_of`): neighbour analyses of the selection
        (:func:`~granxr.analysis.neighbors.coordination`, ``contacts``,
        ``overlaps``) count neighbours among all its particles, not only the
        selected ones (``among="selection"`` for the latter).

    Examples
    --------
    >>> from granxr.regions import Cylinder
    >>> from granxr.testing import make_trajectory
    >>> ds = make_trajectory(n_particles=300, n_frames=2, seed=0)
    >>> tube = select(ds, "(x**2 + y**2 <= 2.5e-5) & (z >= 0) & (z <= 5e-3)", drop=True)
    >>> same = select(ds, Cylinder([0, 0, 2.5e-3], 5e-3, "z", 5e-3), drop=True)
    >>> bool((tube.x.fillna(-1) == same.x.fillna(-1)).all())
    True
    """
    mask = _mask_for(ds, selection)
    if "x" in ds and _shares_coords(mask, ds):  # mask & present without aligning
        x = ds.variables["x"]
        coords = {
            k: var
            for k, var in ds.coords.variables.items()
            if k in mask.coords or set(var.dims) <= set(x.dims)
        }
        mask = xr.DataArray(mask.variable & x.notnull(), coords=coords)
    else:
        present = ds["x"].notnull() if "x" in ds else True
        mask = mask & present
    out = ds.copy()
    if _shares_coords(mask, ds):  # no alignment to do: mask the Variables of the copy
        cond = mask.variable
        for name in ds.data_vars:
            var = out.variables[name]  # the copy's own Variable (its data shared with ds)
            if "particle" in var.dims and set(cond.dims) <= set(var.dims):
                masked = _masked_variable(var, cond)
                if masked is not var:
                    var.data, var.attrs, var.encoding = masked.data, masked.attrs, masked.encoding
    else:
        for name, var in ds.data_vars.items():
            if "particle" in var.dims and set(mask.dims) <= set(var.dims):
                out[name] = _masked(var, mask)
                out[name].attrs = dict(var.attrs)
    if "natoms" in out.coords and "frame" in mask.dims:
        out = out.assign_coords(natoms=mask.sum("particle").astype(np.int64))
        out["natoms"].attrs = dict(ds["natoms"].attrs)
    if drop:
        keep = mask.any("frame") if "frame" in mask.dims else mask
        out = out.isel(particle=np.flatnonzero(np.asarray(keep.values)))
    # the Dataset selected from (the first one, for a selection of a selection), so that
    # neighbour analyses of the selection count neighbours among all particles
    out.encoding[PARENT_KEY] = parent_of(ds)
    return out


def parent_of(ds: xr.Dataset) -> xr.Dataset:
    """The Dataset ``ds`` was selected from by :func:`select`, or ``ds`` itself.

    :func:`select` keeps a reference to the Dataset it selected from in
    ``encoding["granxr_parent"]`` (never written to files). It survives
    ``isel``, ``sel``, ``copy``, ``compute``, ``chunk`` and picking variables,
    and is lost by operations that drop a Dataset's encoding (``where``,
    arithmetic, a NetCDF round trip).

    Examples
    --------
    >>> from granxr.testing import make_trajectory
    >>> ds = make_trajectory(n_particles=20, n_frames=2, seed=0)
    >>> low = select(ds, "z < 5e-3")
    >>> parent_of(low) is ds, parent_of(select(low, "x > 0")) is ds, parent_of(ds) is ds
    (True, True, True)
    """
    parent = ds.encoding.get(PARENT_KEY)
    return parent if isinstance(parent, xr.Dataset) else ds


def iter_particles(ds: xr.Dataset) -> Iterator[xr.Dataset]:
    """Yield the particles of one frame one at a time (the slow path).

    Parameters
    ----------
    ds : xarray.Dataset
        One frame: a Dataset without a ``frame`` dim (``ds.isel(frame=k)``) or
        with a single frame.

    Yields
    ------
    xarray.Dataset
        One particle: scalar variables, ``particle`` the id. Absent particles
        are skipped.

    Examples
    --------
    >>> from granxr.testing import make_trajectory
    >>> frame = make_trajectory(n_particles=3, n_frames=2, seed=0).isel(frame=1)
    >>> [int(p.particle) for p in iter_particles(frame)]
    [1, 2, 3]
    """
    if "frame" in ds.dims:
        if ds.sizes["frame"] != 1:
            raise ValueError(
                f"iter_particles walks one frame; pick one with ds.isel(frame=k) "
                f"(this Dataset has {ds.sizes['frame']} frames)"
            )
        ds = ds.isel(frame=0)
    frame = ds.compute()
    if "x" in frame:
        present = frame["x"].notnull().values
    else:
        present = np.ones(frame.sizes["particle"], bool)
    for k in np.flatnonzero(present):
        yield frame.isel(particle=int(k))
