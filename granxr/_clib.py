"""granxr's compiled kernels: C extension modules loaded with ctypes.

``setup.py`` builds each C file (``granxr/io/dump/_rows.c``, ``granxr/analysis/_pairs.c``)
as an optional extension module; an install without a C compiler has none, and the
plain numpy code serves instead. The modules are opened with :class:`ctypes.CDLL`, whose
calls release the GIL, so one search or one frame can run on several threads.

Examples
--------
>>> open_extension("granxr.no_such_module") is None
True
"""

from __future__ import annotations

import ctypes
import importlib.util

__all__ = ["open_extension"]


def open_extension(module: str):
    """The :class:`ctypes.CDLL` of the compiled extension ``module``, or None if not built.

    Parameters
    ----------
    module : str
        Dotted name of the extension module (``"granxr.io.dump._rows"``).

    Returns
    -------
    ctypes.CDLL or None
        None when the module is not there, is not a compiled file, or does not load.

    Examples
    --------
    >>> lib = open_extension("granxr.io.dump._rows")
    >>> lib is None or hasattr(lib, "granxr_parse_block")
    True
    """
    try:
        spec = importlib.util.find_spec(module)
    except (ImportError, ValueError):
        return None
    if spec is None or not spec.origin or not spec.origin.endswith((".so", ".pyd", ".dylib")):
        return None
    try:
        return ctypes.CDLL(spec.origin)
    except OSError:
        return None
