"""The xarray backend ``engine="liggghts"``: lazy particle Datasets from dumps.

Three layers, as xarray recommends: a frame index (:mod:`granxr.io.dump.index`),
one lazy :class:`DumpColumnArray` per dump column (it holds only the index and
a column name, so it pickles to dask workers), and
:class:`LiggghtsBackendEntrypoint`, which xarray finds through the
``xarray.backends`` entry point.

Opening reads the frame index only. Reading a variable parses only the frames
asked for. When the frames of a read fit the bounded per-process frame cache
(option ``cache_bytes``, :mod:`granxr._cache`) with every column of the Dataset,
each frame's rows are parsed once for all those columns and kept there, so
loading a whole Dataset (or one frame of it) parses each frame once; a read
larger than the cache converts only the column asked for. Columns left out with
``columns=`` are never converted. Frames are parsed on ``parse_threads`` threads.

Examples
--------
>>> import granxr, tempfile, os
>>> import xarray as xr
>>> ds0 = granxr.testing.make_trajectory(n_particles=5, n_frames=2, seed=0)
>>> path = granxr.testing.write_dump(ds0, os.path.join(tempfile.mkdtemp(), "t.dump"))
>>> ds = xr.open_dataset(path, engine="liggghts")
>>> ds.sizes["frame"], ds.sizes["particle"]
(2, 5)
"""

from __future__ import annotations

import dataclasses
import os
import threading
from collections.abc import Iterable, Mapping, Sequence

import numpy as np
import xarray as xr
from xarray.backends import BackendArray, BackendEntrypoint
from xarray.core import indexing

from granxr._cache import FRAMES
from granxr._threads import thread_pool
from granxr.conventions import column_info
from granxr.errors import DumpFormatError
from granxr.io.dump.index import SeriesIndex, index_series, read_series_frame
from granxr.options import get_options

__all__ = ["LiggghtsBackendEntrypoint", "DumpColumnArray", "open_dump_dataset"]

_LOCK = threading.RLock()
_PARSING: dict[tuple, threading.Lock] = {}  # one lock per frame being parsed


def _pack_ids(ids: np.ndarray):
    """Sorted distinct ids as runs of consecutive values ``(dtype, starts, lengths)``.

    LIGGGHTS ids are mostly ``1..N`` (one run), so a lazy array pickles to dask workers
    as the file and its frame offsets, not as ``N`` ids. Ids with many gaps stay an array.

    Examples
    --------
    >>> packed = _pack_ids(np.array([1, 2, 3, 7, 8]))
    >>> packed[1].tolist(), packed[2].tolist()
    ([1, 7], [3, 2])
    >>> _unpack_ids(packed).tolist()
    [1, 2, 3, 7, 8]
    """
    ids = np.asarray(ids)
    if ids.ndim != 1 or ids.dtype.kind not in "iu" or len(ids) < 2:
        return ids
    breaks = np.flatnonzero(np.diff(ids) != 1) + 1
    if 4 * len(breaks) > len(ids):
        return ids
    first = np.concatenate([[0], breaks])
    lengths = np.diff(np.concatenate([first, [len(ids)]]))
    return (ids.dtype.str, ids[first].astype(np.int64), lengths.astype(np.int64))


def _unpack_ids(packed) -> np.ndarray:
    """The id array :func:`_pack_ids` packed (the same values and dtype)."""
    if isinstance(packed, np.ndarray):
        return packed
    dtype, starts, lengths = packed
    offset = np.repeat(starts - np.concatenate([[0], np.cumsum(lengths)[:-1]]), lengths)
    return (np.arange(int(lengths.sum()), dtype=np.int64) + offset).astype(np.dtype(dtype))


class _Source:
    """Everything a worker needs to parse frames: index, alignment, columns (values in SI).

    It pickles as the files' index (paths, frame offsets, counts, boxes) with the particle
    ids packed into runs (:func:`_pack_ids`): a dask task that reads a frame carries the
    file and the frame, not data.
    """

    def __getstate__(self) -> dict:
        series = self.series
        state = dict(self.__dict__)
        state["series"] = dataclasses.replace(
            series,
            ids=_pack_ids(series.ids),
            files=[dataclasses.replace(f, ids=_pack_ids(f.ids)) for f in series.files],
        )
        return state

    def __setstate__(self, state: dict) -> None:
        series = state["series"]
        state["series"] = dataclasses.replace(
            series,
            ids=_unpack_ids(series.ids),
            files=[dataclasses.replace(f, ids=_unpack_ids(f.ids)) for f in series.files],
        )
        self.__dict__.update(state)

    def __init__(self, series: SeriesIndex, align: str, names: list[str]):
        self.series = series
        self.align = align
        self.names = names
        self.n_particles = len(series.ids) if align == "id" else int(series.counts.max(initial=0))
        self.key = f"{series.token}|{align}"
        ids = series.ids
        self._dense = bool(len(ids)) and int(ids[-1]) - int(ids[0]) + 1 == len(ids)
        self.frame_nbytes = self.n_particles * sum(self.dtype(n).itemsize for n in names)

    def dtype(self, name: str) -> np.dtype:
        info = column_info(name)
        return np.dtype(object) if info.dtype == "str" else np.dtype(info.dtype)

    def fill(self, name: str):
        return column_info(name).fill

    def cached(self, frame: int, name: str) -> np.ndarray | None:
        """The aligned column if it is in the cache, else None."""
        entry = FRAMES.get((self.key, frame))
        return entry.get(name) if entry is not None else None

    def frame_column(self, frame: int, name: str, span: int = 1, threads: int = 1) -> np.ndarray:
        """Aligned values of one column in one frame (length ``n_particles``).

        ``span`` is the number of frames the caller is reading: when that many
        frames of every column fit the frame cache, the frame is parsed once for
        all columns (the other variables of a Dataset load then come from the
        cache); otherwise only ``name`` is converted. ``threads`` splits the
        frame's rows (a frame read on its own).
        """
        key = (self.key, frame)
        with _LOCK:
            entry = FRAMES.get(key)
            if entry is not None and name in entry:
                return entry[name]
            lock = _PARSING.setdefault(key, threading.Lock())
        try:
            with lock:  # a frame another thread is parsing is waited for, not parsed again
                entry = FRAMES.get(key)
                if entry is not None and name in entry:
                    return entry[name]
                if span * self.frame_nbytes <= FRAMES.max_bytes:
                    want = [n for n in self.names if entry is None or n not in entry]
                else:
                    want = [name]
                try:
                    values = self._parse(frame, want, threads)
                except DumpFormatError:
                    if want == [name]:
                        raise
                    # a bad value in another column fails only the read of that column
                    values = self._parse(frame, [name], threads)
                with _LOCK:
                    merged = dict(FRAMES.get(key) or {})
                    for n, v in values.items():
                        merged.setdefault(n, v)
                    FRAMES.put(key, merged, sum(v.nbytes for v in merged.values()))
        finally:
            with _LOCK:
                _PARSING.pop(key, None)
        return values[name]

    def frame_columns(self, frame: int, threads: int = 1) -> dict[str, np.ndarray | Exception]:
        """Every column of the Dataset in one frame, its rows parsed once for all of them.

        Columns in the frame cache are taken from it; the rest are parsed together (and
        kept in the cache when they fit). A column whose values are bad holds its
        :class:`~granxr.errors.DumpFormatError` instead, so it fails only the read of that
        column.
        """
        key = (self.key, frame)
        with _LOCK:
            entry = dict(FRAMES.get(key) or {})
            if all(n in entry for n in self.names):
                return entry
            lock = _PARSING.setdefault(key, threading.Lock())
        try:
            with lock:  # a frame another thread is parsing is waited for, not parsed again
                entry = dict(FRAMES.get(key) or {})
                want = [n for n in self.names if n not in entry]
                if want:
                    try:
                        values: dict = self._parse(frame, want, threads)
                    except DumpFormatError:
                        values = {}
                        for name in want:  # find the bad column(s); the others are kept
                            try:
                                values.update(self._parse(frame, [name], threads))
                            except DumpFormatError as error:
                                values[name] = error
                    entry.update(values)
                    good = {n: v for n, v in entry.items() if isinstance(v, np.ndarray)}
                    with _LOCK:
                        FRAMES.put(key, good, sum(v.nbytes for v in good.values()))
        finally:
            with _LOCK:
                _PARSING.pop(key, None)
        return entry

    def frame_block(self, start: int, stop: int, threads: int = 1) -> dict:
        """Every column of frames ``start .. stop - 1`` as ``(frames, particle)`` arrays.

        Each frame is parsed once for all the columns (:meth:`frame_columns`); a column
        with a bad value holds its :class:`~granxr.errors.DumpFormatError`.
        """
        frames = range(start, stop)
        if len(frames) > 1 and threads > 1:  # the numba kernel releases the GIL
            rows = list(thread_pool("frames", threads).map(self.frame_columns, frames))
        else:  # one frame (or one thread): its rows are split among the threads
            rows = [self.frame_columns(f, threads) for f in frames]
        out: dict = {}
        for name in self.names:
            values = [r[name] for r in rows]
            error = next((v for v in values if isinstance(v, Exception)), None)
            if error is not None:
                out[name] = error
            elif values:
                out[name] = np.stack(values)
            else:
                out[name] = np.zeros((0, self.n_particles), self.dtype(name))
        return out

    def _parse(self, frame: int, want: list[str], threads: int = 1) -> dict[str, np.ndarray]:
        need = list(want)
        if self.align == "id" and "id" not in need:
            need.append("id")
        raw = read_series_frame(self.series, frame, need, threads=threads)
        n = int(self.series.counts[frame])
        if self.align == "id":
            ids = raw["id"].astype(np.int64)
            if self._dense:  # ids 1..N (the usual case): the slot is the id itself
                pos = ids - int(self.series.ids[0])
            else:
                pos = np.searchsorted(self.series.ids, ids)
        else:
            pos = slice(0, n)
        out = {}
        for name in want:
            dtype = self.dtype(name)
            full = np.full(self.n_particles, self.fill(name), dtype=dtype)
            values = raw[name]
            if dtype.kind in "iu":
                values = values.astype(dtype)
            full[pos] = values
            out[name] = full
        return out


class DumpColumnArray(BackendArray):
    """One dump column as a lazy ``(frame, particle)`` array (picklable; parses on access)."""

    def __init__(self, source: _Source, name: str):
        self.source = source
        self.name = name
        self.shape = (source.series.n_frames, source.n_particles)
        self.dtype = source.dtype(name)

    def __getitem__(self, key: indexing.ExplicitIndexer) -> np.ndarray:
        return indexing.explicit_indexing_adapter(
            key, self.shape, indexing.IndexingSupport.OUTER, self._raw_indexing_method
        )

    def _raw_indexing_method(self, key: tuple) -> np.ndarray:
        fkey, pkey = key
        frames = np.arange(self.shape[0])[fkey]
        scalar = np.ndim(frames) == 0
        wanted = [int(f) for f in np.atleast_1d(frames)]
        columns = [self.source.cached(f, self.name) for f in wanted]
        missing = [k for k, c in enumerate(columns) if c is None]
        threads = get_options()["parse_threads"]
        span = len(missing)
        if len(missing) > 1 and threads > 1:
            # the numba kernel releases the GIL: parse frames on several threads
            parsed = thread_pool("frames", threads).map(
                lambda k: self.source.frame_column(wanted[k], self.name, span), missing
            )
        else:  # one frame (or one thread): its rows are split among the threads
            parsed = (
                self.source.frame_column(wanted[k], self.name, span, threads) for k in missing
            )
        for k, column in zip(missing, parsed, strict=True):
            columns[k] = column
        rows = [c[pkey] for c in columns]
        if scalar:
            return np.asarray(rows[0])
        if not rows:
            probe = np.zeros(self.shape[1], self.dtype)[pkey]
            return np.zeros((0, *np.shape(probe)), self.dtype)
        return np.stack(rows)


def _read_block(source: _Source, start: int, stop: int) -> dict:
    """The dask task that reads a frame chunk: every column, each frame parsed once."""
    return source.frame_block(start, stop, get_options()["parse_threads"])


def _take_block(block: dict, name: str, p0: int, p1: int, factor: float) -> np.ndarray:
    """The dask task of one variable's chunk: its column of a read chunk, in its units."""
    values = block[name]
    if isinstance(values, Exception):
        raise values
    values = values[:, p0:p1]
    if factor != 1.0:
        return (values * factor).astype(values.dtype, copy=False)
    return values


def _share_frame_reads(ds: xr.Dataset, lazy: xr.Dataset, source: _Source) -> xr.Dataset:
    """Give the dump variables of the dask-chunked ``ds`` one read task per frame chunk.

    ``lazy`` is the same Dataset before chunking (its variables name their column and
    unit factor). Each frame chunk is one task that parses its frames once for every
    column (:func:`_read_block`); each variable's chunk is a cheap task indexing into it,
    so the scheduler runs a chunk's variables where its frames were parsed. Values,
    dtypes, chunks, attributes and encodings are those of ``ds``.
    """
    import dask.array as da
    from dask.base import tokenize

    read = "granxr-read-" + tokenize(source.key, source.names, source.n_particles)
    for name, variable in lazy.variables.items():
        wrapped = getattr(variable._data, "array", None)
        factor = getattr(wrapped, "factor", 1.0)
        column = getattr(wrapped, "array", wrapped)
        if not isinstance(column, DumpColumnArray) or column.source is not source:
            continue
        chunked = ds.variables[name]
        if chunked.dims != ("frame", "particle") or chunked.chunks is None:
            continue
        chunks = chunked.data.chunks
        fbounds = np.concatenate([[0], np.cumsum(chunks[0])]).astype(int)
        pbounds = np.concatenate([[0], np.cumsum(chunks[1])]).astype(int)
        out = f"{read}-{column.name}-" + tokenize(read, column.name, factor, chunks)
        graph: dict = {}
        for i in range(len(chunks[0])):
            f0, f1 = int(fbounds[i]), int(fbounds[i + 1])
            block = (read, f0, f1)
            graph[block] = (_read_block, source, f0, f1)
            for j in range(len(chunks[1])):
                p0, p1 = int(pbounds[j]), int(pbounds[j + 1])
                graph[(out, i, j)] = (_take_block, block, column.name, p0, p1, factor)
        data = da.Array(graph, out, chunks=chunks, dtype=chunked.dtype)
        ds[name] = chunked.copy(deep=False, data=data)
    return ds


def open_dump_dataset(
    paths,
    *,
    units: str = "si",
    align: str = "id",
    columns: Sequence[str] | None = None,
    chunks: Mapping[str, int] | int | str | None = None,
    dt: float | None = None,
    refresh_index: bool = False,
    drop_variables: Iterable[str] | None = None,
    source_units: str | None = None,
) -> xr.Dataset:
    """Lazy particles Dataset of text or ``.bin`` dumps; see :func:`granxr.open_trajectory`.

    The Dataset is built by :func:`granxr.io.particles.particle_dataset`, as for
    every particle reader.

    Examples
    --------
    >>> import granxr, tempfile, os
    >>> ds0 = granxr.testing.make_trajectory(n_particles=4, n_frames=2, seed=0)
    >>> path = granxr.testing.write_dump(ds0, os.path.join(tempfile.mkdtemp(), "t.dump"))
    >>> ds = open_dump_dataset(path, columns=["x", "radius"], dt=1e-5)
    >>> sorted(ds.data_vars)
    ['box_hi', 'box_lo', 'radius', 'x']
    """
    from granxr.io.dump.binary import looks_binary
    from granxr.io.dump.index import expand_paths
    from granxr.io.particles import check_options, particle_dataset, select_columns

    check_options(units, align, source_units)
    files, _ = expand_paths(paths)
    binary = looks_binary(files[0])
    series = index_series(paths, refresh=refresh_index, binary_columns=columns if binary else None)
    # file-content problems are DumpFormatErrors (ValueErrors) naming the file
    if series.kind != "ATOMS":
        raise DumpFormatError(
            "a 'dump local' file (ENTRIES); read it with granxr.open_contacts "
            "or granxr.io.dump.read_local",
            path=str(files[0]),
        )
    available = list(dict.fromkeys(series.columns))
    if align == "id" and "id" not in available:
        raise DumpFormatError("no 'id' column: open it with align='row'", path=str(files[0]))
    # .bin: columns= names every column in file order (the format does not store them)
    names = select_columns(
        available,
        None if binary else columns,
        align=align,
        where=str(files[0]),
        drop=drop_variables or (),
    )
    source = _Source(series, align, names)
    particle = series.ids.astype(np.int64) if align == "id" else np.arange(source.n_particles)
    lazy = particle_dataset(
        {name: DumpColumnArray(source, name) for name in names},
        particle=particle,
        align=align,
        timesteps=series.timesteps,
        natoms=series.counts,
        box_lo=series.box[:, :, 0],
        box_hi=series.box[:, :, 1],
        box_tilt=series.tilt,
        units=units,
        dt=dt,
        files=[os.fspath(f) for f in files],
        format="liggghts-bin" if binary else "liggghts-dump",
        boundary=series.boundary,
        label=series.label or None,
        source_units=source_units,
    )
    if chunks is None:
        return lazy
    # the builder's chunking, then one read task per frame chunk for all the columns
    ds = lazy.chunk(dict(chunks) if isinstance(chunks, Mapping) else chunks)
    return _share_frame_reads(ds, lazy, source)


class LiggghtsBackendEntrypoint(BackendEntrypoint):
    """``xr.open_dataset(path, engine="liggghts")`` for LIGGGHTS text and binary dumps.

    Extra keyword arguments: ``units``, ``source_units``, ``align``, ``columns``, ``dt``,
    ``refresh_index`` (as in :func:`granxr.open_trajectory`).
    """

    description = "LIGGGHTS/LAMMPS dump custom text (plain, gz, bz2) and .bin files, lazily"
    url = "https://github.com/granxr/granxr"
    open_dataset_parameters = (
        "filename_or_obj",
        "drop_variables",
        "units",
        "source_units",
        "align",
        "columns",
        "dt",
        "refresh_index",
    )

    def open_dataset(
        self,
        filename_or_obj,
        *,
        drop_variables=None,
        units: str = "si",
        align: str = "id",
        columns=None,
        dt=None,
        refresh_index: bool = False,
        source_units: str | None = None,
    ) -> xr.Dataset:
        return open_dump_dataset(
            filename_or_obj,
            units=units,
            source_units=source_units,
            align=align,
            columns=columns,
            dt=dt,
            refresh_index=refresh_index,
            drop_variables=drop_variables,
        )

    def guess_can_open(self, filename_or_obj) -> bool:
        if not isinstance(filename_or_obj, (str, os.PathLike)):
            return False
        if not os.path.isfile(filename_or_obj):
            return False
        from granxr.io.sniff import sniff

        kind = sniff(filename_or_obj).kind
        return kind == "dump" or (
            kind == "dump-bin" and os.fspath(filename_or_obj).endswith(".bin")
        )
