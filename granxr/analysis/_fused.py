"""One task per chunk: a dask result whose every chunk runs its whole upstream in one task.

A per-frame analysis of a lazily read trajectory is, for each frame chunk, a read, a cut per
variable, the getitems of ``isel``, transposes and the analysis itself: about a dozen tasks,
most of a millisecond or less. On a ``dask.distributed`` cluster every one of them is a round
trip to the scheduler, and the worker waits in between (1-20 ms a task, measured). Fusing each
output chunk's upstream into the chunk's own task leaves one task per frame chunk, which reads
its frame and analyses it on the worker that runs it.

It is done only when the chunks' upstreams are disjoint: a task that two chunks share (a
reduction over all frames, a rechunk, a particle axis cut in two) would run once per chunk in
the fused graph, so the graph is then returned as it is. Plain data that chunks share (the
array a lazy read starts from) is copied into each task instead.
"""

from __future__ import annotations

import functools

__all__ = ["fuse_array", "fuse_dataarray", "compute_fused"]


def _upstreams(graph: dict, outputs: list) -> dict | None:
    """Each output key's upstream keys (itself included), or None if two outputs share a task."""
    owner: dict = {}
    result = {}
    for out in outputs:
        seen = {out}
        stack = [out]
        while stack:
            node = graph[stack.pop()]
            for dep in node.dependencies:
                if dep not in seen:
                    seen.add(dep)
                    stack.append(dep)
        for key in seen:
            first = owner.setdefault(key, out)
            if first != out and (graph[key].dependencies or _computes(graph[key])):
                return None  # shared work: fusing would repeat it
        result[out] = seen
    return result


def _computes(node) -> bool:
    from dask.core import istask

    return istask(node)


def _run(subgraph: dict, key):
    from dask.core import get

    return get(subgraph, [key])[0]


def _fused_graph(collection, outputs: list, new_keys: list) -> dict | None:
    """``{new key: task}``, a task per output running its upstream; None if they share work."""
    from dask.core import convert_legacy_graph

    graph = convert_legacy_graph(dict(collection.__dask_graph__()))
    ups = _upstreams(graph, outputs)
    if ups is None:
        return None
    return {
        new: (functools.partial(_run, {k: graph[k] for k in ups[out]}, out),)
        for out, new in zip(outputs, new_keys, strict=True)
    }


def fuse_array(arr):
    """``arr`` with each chunk's whole upstream run in the chunk's one task.

    The values are the same; the graph is returned unchanged when two chunks
    share a task (fusing would repeat it).

    Examples
    --------
    >>> import dask.array as da, numpy as np
    >>> a = (da.from_array(np.arange(6.0), chunks=2) + 1) * 2
    >>> f = fuse_array(a)
    >>> len(f.__dask_graph__()), f.compute().tolist() == a.compute().tolist()
    (3, True)
    """
    import dask.array as da
    from dask.core import flatten
    from dask.highlevelgraph import HighLevelGraph

    name = "granxr-fused-" + arr.name
    outputs = list(flatten(arr.__dask_keys__()))
    fused = _fused_graph(arr, outputs, [(name, *out[1:]) for out in outputs])
    if fused is None:
        return arr
    graph = HighLevelGraph.from_collections(name, fused, dependencies=())
    return da.Array(graph, name, arr.chunks, meta=arr._meta)


def fuse_dataarray(out):
    """A DataArray whose dask data has one task per chunk (:func:`fuse_array`).

    numpy-backed DataArrays are returned as they are.

    Examples
    --------
    >>> import xarray as xr, numpy as np
    >>> x = xr.DataArray(np.arange(4.0), dims="frame").chunk({"frame": 1})
    >>> len(fuse_dataarray(x + 1).data.__dask_graph__())
    4
    """
    data = out.variable._data
    if not hasattr(data, "__dask_graph__"):
        return out
    return out.copy(data=fuse_array(data))


def compute_fused(tasks: list) -> list:
    """Compute dask Delayed objects, each with its upstream in one task.

    Examples
    --------
    >>> import dask, dask.array as da, numpy as np
    >>> a = da.from_array(np.arange(4.0), chunks=2)
    >>> sums = compute_fused([dask.delayed(np.sum)(a[:2] + 1), dask.delayed(np.sum)(a[2:])])
    >>> [float(v) for v in sums]
    [3.0, 5.0]
    """
    import dask
    from dask.delayed import Delayed
    from dask.highlevelgraph import HighLevelGraph

    if not tasks:
        return []
    joined = dask.delayed(list)(tasks)  # one graph with every task's upstream
    name = "granxr-fused-" + joined.key
    new_keys = [(name, k) for k in range(len(tasks))]
    fused = _fused_graph(joined, [t.key for t in tasks], new_keys)
    if fused is None:
        return list(dask.compute(*tasks))
    graph = HighLevelGraph.from_collections(name, fused, dependencies=())
    return list(dask.compute(*[Delayed(key, graph, layer=name) for key in new_keys]))
