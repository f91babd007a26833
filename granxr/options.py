"""Library-wide options, set in one place (like :func:`xarray.set_options`).

========================  =========================================================  ==========
option                    meaning                                                    default
========================  =========================================================  ==========
``progress``              show tqdm progress bars for long work (convert, ingest,    ``True``
                          sweeps, runs, exports)
``index_cache``           write frame-index sidecars next to dumps (in memory only   ``True``
                          when ``False``)
``cache_bytes``           bytes of parsed frames kept per process, over all frame    1 GiB
                          caches (dump and VTK series); ``0`` keeps none
``parse_threads``         threads that parse the frames (or one large frame's rows)  min(4, CPUs)
                          of one dump read
========================  =========================================================  ==========

Examples
--------
>>> import granxr
>>> with granxr.set_options(progress=False):
...     granxr.get_options()["progress"]
False
>>> granxr.get_options()["progress"]
True
"""

from __future__ import annotations

import numbers
import os
from typing import Any

from granxr.errors import OptionError

__all__ = ["get_options", "set_options", "progress_enabled"]


def _is_bool(value: Any) -> bool:
    return isinstance(value, bool)


def _is_count(minimum: int):
    def check(value: Any) -> bool:
        return (
            isinstance(value, numbers.Integral)
            and not isinstance(value, bool)
            and int(value) >= minimum
        )

    return check


_DEFAULTS: dict[str, Any] = {
    "progress": True,
    "index_cache": True,
    "cache_bytes": 1 << 30,
    "parse_threads": min(4, os.cpu_count() or 1),
}
# option -> (check, what a valid value is, normalisation)
_VALIDATORS: dict[str, tuple[Any, str, Any]] = {
    "progress": (_is_bool, "True or False", bool),
    "index_cache": (_is_bool, "True or False", bool),
    "cache_bytes": (_is_count(0), "an integer >= 0 (bytes)", int),
    "parse_threads": (_is_count(1), "an integer >= 1", int),
}
_OPTIONS: dict[str, Any] = dict(_DEFAULTS)


def get_options() -> dict[str, Any]:
    """Return a copy of the current options.

    Returns
    -------
    dict
        Option name to value; changing it changes nothing (use :class:`set_options`).

    Examples
    --------
    >>> sorted(get_options())
    ['cache_bytes', 'index_cache', 'parse_threads', 'progress']
    """
    return dict(_OPTIONS)


def _validated(kwargs: dict[str, Any]) -> dict[str, Any]:
    valid = ", ".join(sorted(_DEFAULTS))
    out = {}
    for key, value in kwargs.items():
        if key not in _DEFAULTS:
            raise OptionError(f"unknown option {key!r}; valid options: {valid}")
        check, what, normalise = _VALIDATORS[key]
        if not check(value):
            raise OptionError(f"option {key!r} must be {what}, got {value!r}")
        out[key] = normalise(value)
    return out


class set_options:  # noqa: N801  (a function-like name, as xarray.set_options)
    """Set granxr options, globally or for the duration of a ``with`` block.

    Called on its own, the new values stay until changed again; used as a
    context manager, the previous values come back when the block exits (also
    on an exception). All names and values are checked before any is set.

    Parameters
    ----------
    progress : bool, optional
        Show progress bars for long work. A function's own ``progress=``
        argument, when given, wins.
    index_cache : bool, optional
        Cache frame indexes in sidecar files next to dumps (in memory only when
        ``False``).
    cache_bytes : int, optional
        Upper bound, in bytes, of the parsed frames granxr keeps per process
        (dump and VTK series readers share it); ``0`` keeps none. Lowering it
        evicts the least recently used frames at the next read.
    parse_threads : int, optional
        Number of threads that parse the frames of one dump read in parallel,
        or the rows of one large frame (2 MiB or more) read on its own, cut
        into chunks at line ends (``1``: parse in the calling thread).

    Raises
    ------
    granxr.errors.OptionError
        An unknown option (the message lists the valid ones) or an invalid
        value; nothing is changed.

    Examples
    --------
    >>> import granxr
    >>> _ = granxr.set_options(progress=False)       # globally
    >>> granxr.get_options()["progress"]
    False
    >>> with granxr.set_options(progress=True, cache_bytes=0):  # for a block
    ...     granxr.get_options()["cache_bytes"]
    0
    >>> granxr.get_options()["progress"], granxr.get_options()["cache_bytes"] == 1 << 30
    (False, True)
    >>> _ = granxr.set_options(progress=True)
    >>> granxr.set_options(colour=True)  # doctest: +ELLIPSIS
    Traceback (most recent call last):
    ...
    granxr.errors.OptionError: unknown option 'colour'; valid options: cache_bytes, ...
    """

    def __init__(self, **kwargs: Any) -> None:
        new = _validated(kwargs)
        self.old = {key: _OPTIONS[key] for key in new}
        _OPTIONS.update(new)

    def __enter__(self) -> None:
        return None

    def __exit__(self, *exc_info: object) -> None:
        _OPTIONS.update(self.old)


def progress_enabled(progress: bool | None) -> bool:
    """Resolve a function's ``progress=`` argument against the ``progress`` option.

    Parameters
    ----------
    progress : bool or None
        The argument; ``None`` means "use the option".

    Returns
    -------
    bool
        Whether to show a progress bar.

    Examples
    --------
    >>> progress_enabled(None), progress_enabled(False)
    (True, False)
    >>> with set_options(progress=False):
    ...     progress_enabled(None), progress_enabled(True)
    (False, True)
    """
    return _OPTIONS["progress"] if progress is None else bool(progress)


def progress_bar(iterable: Any = None, **kwargs: Any) -> Any:
    """A tqdm progress bar: the notebook widget where ipywidgets is installed, text otherwise.

    ``tqdm.auto`` picks the widget in Jupyter and warns ``IProgress not found`` when
    ipywidgets is missing; this picks the text bar then, without a warning. Every granxr
    progress bar is made here (callers decide with :func:`progress_enabled` whether to show one).

    Examples
    --------
    >>> bar = progress_bar(range(3), desc="frames", disable=True)
    >>> list(bar)
    [0, 1, 2]
    """
    import importlib.util

    if importlib.util.find_spec("ipywidgets") is not None:
        from tqdm.auto import tqdm
    else:
        from tqdm.std import tqdm
    return tqdm(iterable, **kwargs)
