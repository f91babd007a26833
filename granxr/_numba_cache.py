"""What a numba dispatcher did: compiled a kernel, loaded it from the on-disk cache, or neither.

Shared by the ``compile_kernels`` functions of the analysis and contact kernels (what ``granxr
compile-kernels`` reports). numba itself is not imported here.
"""

from __future__ import annotations


def cache_counts(dispatcher) -> tuple[int, int]:
    """``(cache hits, cache misses)`` of a numba dispatcher so far in this process.

    A hit is a specialisation loaded from numba's on-disk cache, a miss one compiled (and
    written to the cache).

    Examples
    --------
    >>> from types import SimpleNamespace
    >>> from collections import Counter
    >>> stats = SimpleNamespace(cache_hits=Counter({"sig": 1}), cache_misses=Counter())
    >>> cache_counts(SimpleNamespace(stats=stats))
    (1, 0)
    """
    stats = dispatcher.stats
    return sum(stats.cache_hits.values()), sum(stats.cache_misses.values())


def outcome(dispatcher, before: tuple[int, int]) -> str:
    """``"compiled"``, ``"loaded"`` or ``"in memory"``: what happened since ``before``.

    ``before`` is :func:`cache_counts` taken before the calls.

    Examples
    --------
    >>> from types import SimpleNamespace
    >>> from collections import Counter
    >>> stats = SimpleNamespace(cache_hits=Counter(), cache_misses=Counter({"sig": 1}))
    >>> outcome(SimpleNamespace(stats=stats), (0, 0)), outcome(SimpleNamespace(stats=stats), (0, 1))
    ('compiled', 'in memory')
    """
    hits, misses = cache_counts(dispatcher)
    if misses > before[1]:
        return "compiled"
    return "loaded" if hits > before[0] else "in memory"
