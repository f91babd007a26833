"""Library-wide defaults, set in one place.

Examples
--------
>>> import granxr
>>> with granxr.set_options(progress=False):
...     granxr.get_options()["progress"]
False
"""

from __future__ import annotations

import contextlib
from collections.abc import Iterator
from typing import Any

_DEFAULTS: dict[str, Any] = {
    # show tqdm progress bars for long work (convert, ingest, sweeps, runs)
    "progress": True,
    # write frame-index sidecars next to dumps (falls back to memory when read-only)
    "index_cache": True,
}
_VALIDATORS = {
    "progress": lambda v: isinstance(v, bool),
    "index_cache": lambda v: isinstance(v, bool),
}
_OPTIONS: dict[str, Any] = dict(_DEFAULTS)


def get_options() -> dict[str, Any]:
    """Return a copy of the current options.

    Examples
    --------
    >>> sorted(get_options())
    ['index_cache', 'progress']
    """
    return dict(_OPTIONS)


@contextlib.contextmanager
def set_options(**kwargs: Any) -> Iterator[None]:
    """Set options for the duration of a ``with`` block.

    Parameters
    ----------
    progress : bool
        Show progress bars for long work.
    index_cache : bool
        Cache frame indexes in sidecar files next to dumps.

    Examples
    --------
    >>> with set_options(progress=False):
    ...     pass
    """
    for key, value in kwargs.items():
        if key not in _DEFAULTS:
            raise ValueError(f"unknown option {key!r}; valid options: {sorted(_DEFAULTS)}")
        if not _VALIDATORS[key](value):
            raise ValueError(f"invalid value {value!r} for option {key!r}")
    old = dict(_OPTIONS)
    _OPTIONS.update(kwargs)
    try:
        yield
    finally:
        _OPTIONS.clear()
        _OPTIONS.update(old)


def progress_enabled(progress: bool | None) -> bool:
    """Resolve a function's ``progress=`` argument against the global option."""
    return _OPTIONS["progress"] if progress is None else bool(progress)
