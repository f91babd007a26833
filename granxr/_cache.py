"""The in-memory caches of granxr: one class, bounded in bytes.

Every cache granxr keeps between calls is an :class:`LRUCache`:

- :data:`FRAMES`, the parsed frames of dump and VTK particle series
  (:mod:`granxr.io.backend`, :mod:`granxr.io.vtk.particles`), bounded by the
  option ``cache_bytes`` (:class:`granxr.set_options`), read at every insertion;
- fixed-size caches: the frame indexes of dumps already opened in this process
  (256 MiB, :mod:`granxr.io.dump.index`) and per-file parse structures of the VTK
  readers (4 and 32 MiB, :mod:`granxr.io.vtk.legacy`, :mod:`granxr.io.vtk.xml`).

The one other thing kept between calls, the decompressed bytes of a ``.gz``/``.bz2``
dump, is a single file per process (:mod:`granxr.io.dump.scan`).

Examples
--------
>>> cache = LRUCache(max_bytes=100)
>>> cache.put("a", "A", 60)
>>> cache.put("b", "B", 60)  # over the bound: "a", the least recently used, goes
>>> cache.get("a") is None, cache.get("b"), cache.nbytes
(True, 'B', 60)
"""

from __future__ import annotations

import threading
from collections import OrderedDict
from collections.abc import Hashable
from typing import Any

__all__ = ["LRUCache", "FRAMES"]


class LRUCache:
    """A thread-safe least-recently-used cache bounded in bytes.

    Parameters
    ----------
    max_bytes : int, optional
        The bound. ``None`` follows the option ``cache_bytes`` (read at every
        :meth:`put`, so a change takes effect at the next insertion).

    Notes
    -----
    The bound is strict: after a :meth:`put` the cache holds at most
    ``max_bytes``; an item larger than the bound is not kept.

    Examples
    --------
    >>> import granxr
    >>> cache = LRUCache()
    >>> with granxr.set_options(cache_bytes=10):
    ...     cache.put(1, "x", 8)
    ...     cache.put(2, "y", 8)
    >>> len(cache), cache.nbytes
    (1, 8)
    """

    def __init__(self, max_bytes: int | None = None) -> None:
        self._max_bytes = max_bytes
        self._items: OrderedDict[Hashable, tuple[Any, int]] = OrderedDict()
        self._bytes = 0
        self._lock = threading.Lock()

    @property
    def max_bytes(self) -> int:
        """The current bound in bytes.

        Examples
        --------
        >>> LRUCache(max_bytes=5).max_bytes
        5
        """
        if self._max_bytes is not None:
            return self._max_bytes
        from granxr.options import get_options

        return get_options()["cache_bytes"]

    @property
    def nbytes(self) -> int:
        """Bytes held now (the sum of the sizes given to :meth:`put`).

        Examples
        --------
        >>> LRUCache(max_bytes=5).nbytes
        0
        """
        return self._bytes

    def __len__(self) -> int:
        return len(self._items)

    def get(self, key: Hashable) -> Any:
        """The value under ``key`` (now the most recently used), or ``None``.

        Examples
        --------
        >>> cache = LRUCache(max_bytes=5)
        >>> cache.put("k", [1], 1)
        >>> cache.get("k"), cache.get("other")
        ([1], None)
        """
        with self._lock:
            item = self._items.get(key)
            if item is None:
                return None
            self._items.move_to_end(key)
            return item[0]

    def put(self, key: Hashable, value: Any, nbytes: int) -> None:
        """Keep ``value`` (of size ``nbytes``) under ``key``, evicting the least recently used.

        Examples
        --------
        >>> cache = LRUCache(max_bytes=5)
        >>> cache.put("big", "x" * 6, 6)  # larger than the bound: not kept
        >>> len(cache)
        0
        """
        limit = self.max_bytes
        with self._lock:
            old = self._items.pop(key, None)
            if old is not None:
                self._bytes -= old[1]
            if nbytes <= limit:
                self._items[key] = (value, int(nbytes))
                self._bytes += int(nbytes)
            while self._bytes > limit and self._items:
                _, (_, size) = self._items.popitem(last=False)
                self._bytes -= size

    def clear(self) -> None:
        """Drop everything.

        Examples
        --------
        >>> cache = LRUCache(max_bytes=5)
        >>> cache.put("k", 1, 1)
        >>> cache.clear()
        >>> len(cache), cache.nbytes
        (0, 0)
        """
        with self._lock:
            self._items.clear()
            self._bytes = 0


#: parsed frames of dump and VTK particle series, bounded by the option ``cache_bytes``
FRAMES = LRUCache()
