"""Keep xarray from importing dask while no dask object exists (``import granxr`` stays light).

xarray (2026.9) asks "is this a dask array?" whenever it builds a Variable or an
index: ``array_type("dask")`` imports ``dask.array`` (and with it scipy.sparse,
~1-3 s), and ``is_dask_collection`` imports ``dask`` (~0.7 s), even for plain
numpy data. Both answers can be given without importing dask, and are then the
same answers:

- an object is an instance of ``dask.array.Array`` only if ``dask.array`` has
  been imported, so until then the dask array type is the empty tuple; once
  ``dask.array`` is imported, xarray's own entry takes over;
- dask's ``is_dask_collection`` is False for every object without a
  ``__dask_graph__`` attribute, so that case needs no dask.

:func:`defer_dask_import` installs both answers into xarray's module-level cache
and helper once, at ``import granxr``. If xarray's internals differ from what is
expected it changes nothing (xarray then imports dask as before: slower, the same
results). ``tests/test_package.py`` checks that ``import granxr`` and opening a
small dump leave dask unimported, and that dask arrays are still recognised.
"""

from __future__ import annotations

import sys

__all__ = ["defer_dask_import"]


class _DeferredDaskModule:
    """Stands in for xarray's cached ``DuckArrayModule("dask")`` until dask.array is imported."""

    def __init__(self, pycompat):
        self._pycompat = pycompat

    def _resolve(self):
        real = self._pycompat.DuckArrayModule("dask")
        self._pycompat._cached_duck_array_modules["dask"] = real  # xarray's own entry from now on
        return real

    @property
    def type(self):
        # no instance of dask.array.Array can exist before dask.array defines the class
        if getattr(sys.modules.get("dask.array"), "Array", None) is None:
            return ()
        return self._resolve().type

    def __getattr__(self, name):  # module, version, available: xarray's answers
        return getattr(self._resolve(), name)


def defer_dask_import() -> bool:
    """Let xarray answer "is this dask?" without importing dask while no dask object exists.

    Returns
    -------
    bool
        True when the deferral is installed (or dask is already imported, so there is
        nothing to defer), False when xarray's internals are not the expected ones and
        nothing was changed.

    Examples
    --------
    >>> import numpy as np
    >>> import xarray as xr
    >>> from granxr._xarray_lazy import defer_dask_import
    >>> defer_dask_import()
    True
    >>> xr.Variable(("x",), np.arange(3)).chunks is None
    True
    """
    if "dask" in sys.modules:
        return True
    try:
        from xarray.namedarray import pycompat
        from xarray.namedarray import utils as named_utils
    except ImportError:
        return False
    cache = getattr(pycompat, "_cached_duck_array_modules", None)
    original = getattr(named_utils, "is_dask_collection", None)
    if not isinstance(cache, dict) or not callable(original):
        return False
    if not hasattr(pycompat, "DuckArrayModule"):
        return False
    if getattr(original, "_granxr_deferred", False):
        return True
    if "dask" not in cache:
        cache["dask"] = _DeferredDaskModule(pycompat)

    def is_dask_collection(x: object) -> bool:
        # dask.base.is_dask_collection is False without __dask_graph__: no import needed
        if "dask" not in sys.modules and not hasattr(x, "__dask_graph__"):
            return False
        return original(x)

    is_dask_collection._granxr_deferred = True  # type: ignore[attr-defined]
    is_dask_collection.__doc__ = original.__doc__
    named_utils.is_dask_collection = is_dask_collection
    return True
