"""The thread pools of granxr: one small pool per role and process.

Three roles use them, each with its own pool so that work in one never waits for
a worker of another: ``"frames"`` (:mod:`granxr.io.backend`: the frames of
one read parsed side by side), ``"rows"`` (:mod:`granxr.io.dump.text`: the
rows of one large frame split into chunks) and ``"pairs"``
(:mod:`granxr.analysis._cells`: the cells of one large pair search, and its sort,
split into runs). A task on the ``"rows"`` or ``"pairs"`` pool never waits for
anything, so a frame task may wait for them without deadlock. All are sized by the
option ``parse_threads``.

Examples
--------
>>> pool = thread_pool("rows", 2)
>>> sorted(pool.map(abs, [-2, 1]))
[1, 2]
>>> thread_pool("rows", 2) is pool
True
"""

from __future__ import annotations

import os
import threading

__all__ = ["thread_pool"]

_LOCK = threading.Lock()
_POOLS: dict[str, tuple] = {}


def thread_pool(role: str, threads: int):
    """The process's ``ThreadPoolExecutor`` for ``role`` with ``threads`` workers.

    A forked child gets its own pool; a changed thread count replaces the pool
    (work already queued on the old one still finishes).

    Examples
    --------
    >>> thread_pool("frames", 1).submit(sum, [1, 2]).result()
    3
    """
    with _LOCK:
        held = _POOLS.get(role)
        if held is None or held[:2] != (os.getpid(), threads):
            from concurrent.futures import ThreadPoolExecutor

            if held is not None and held[0] == os.getpid():
                held[2].shutdown(wait=False)
            pool = ThreadPoolExecutor(threads, thread_name_prefix=f"granxr-{role}")
            _POOLS[role] = (os.getpid(), threads, pool)
        return _POOLS[role][2]
