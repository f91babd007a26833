"""Write a particles Dataset as a LIGGGHTS ``dump custom`` text file.

The output is what LIGGGHTS itself writes (``ITEM:`` headers, a trailing
space after every row), sorted by atom id, with ``%.17g`` floats by default
so that reading it back gives the same numbers bit for bit. OVITO, PyGran
and MDAnalysis read it as a LAMMPS dump.

Examples
--------
>>> import granxr, tempfile, os
>>> ds = granxr.testing.make_trajectory(n_particles=4, n_frames=2, seed=0)
>>> path = os.path.join(tempfile.mkdtemp(), "out.dump")
>>> to_dump(ds, path)
>>> back = granxr.open_trajectory(path, dt=1e-5).load()
>>> bool((back.x == ds.x).all())
True
"""

from __future__ import annotations

import bz2
import contextlib
import decimal
import gzip
import os
from collections.abc import Iterator, Sequence

import numpy as np
import xarray as xr

from granxr._atomic import atomic_path
from granxr.conventions import INT_FILL

__all__ = ["to_dump", "frame_rows", "dump_columns"]

_BOUND_CODES = "pfsm"


def dump_columns(ds: xr.Dataset) -> list[str]:
    """Names of the per-particle variables that become dump columns (``id`` first)."""
    names = [
        name
        for name, var in ds.data_vars.items()
        if var.dims == ("frame", "particle") and name != "id"
    ]
    return ["id", *names]


def _present(ds: xr.Dataset, frame: int, names: Sequence[str]) -> np.ndarray:
    n = ds.sizes["particle"]
    if "id" in ds.data_vars:  # align="row"
        ids = np.asarray(ds["id"].isel(frame=frame).values)
        return ids != INT_FILL
    present = np.zeros(n, bool)
    for name in names:
        if name == "id":
            continue
        values = np.asarray(ds[name].isel(frame=frame).values)
        fill = ds[name].encoding.get("_FillValue", INT_FILL if values.dtype.kind in "iu" else None)
        if values.dtype.kind == "f":
            present |= ~np.isnan(values)
        elif values.dtype.kind in "iu":
            present |= values != fill
        else:
            present |= values != ""
    return present


def _bound_text(value: float, shift: float, fmt: str) -> str:
    """Text of the bounding-box value ``value + shift`` from which a reader gets ``value`` back.

    The reader (:func:`granxr.io.dump.parse_header`, like LAMMPS) computes ``bound - shift``
    in float64. We try the float nearest to ``value + shift`` and its neighbours for one
    whose difference is exactly ``value``, written with ``%.17g`` (which keeps every
    float). Sometimes none exists (e.g. ``shift`` half an ulp off the float grid of
    ``value``: the rounding tie goes to even floats only); then the exact decimal sum is
    written, more than 17 digits, which the granxr reader subtracts exactly, and any
    other reader parses to the float nearest to it.
    """
    value, shift = float(value), float(shift)
    if shift == 0.0:
        return fmt % value
    nearest = value + shift
    if fmt != "%.17g":  # a lossy format: the nearest value is all we can do
        return fmt % nearest
    candidates = [nearest]
    up = down = nearest
    for _ in range(4):
        up, down = np.nextafter(up, np.inf), np.nextafter(down, -np.inf)
        candidates += [float(up), float(down)]
    for bound in candidates:
        if bound - shift == value and float(fmt % bound) == bound:
            return fmt % bound
    with decimal.localcontext() as ctx:
        ctx.prec = 2000  # exact: both are dyadic rationals of at most ~1100 digits
        return format(decimal.Decimal(value) + decimal.Decimal(shift), "f")


def _box_lines(lo, hi, tilt, fmt: str) -> list[str]:
    if tilt is None:
        return [f"{fmt % lo[d]} {fmt % hi[d]}" for d in range(3)]
    xy, xz, yz = (float(t) for t in tilt)
    xmin, xmax = min(0.0, xy, xz, xy + xz), max(0.0, xy, xz, xy + xz)
    lines = [
        (_bound_text(lo[0], xmin, fmt), _bound_text(hi[0], xmax, fmt), fmt % xy),
        (_bound_text(lo[1], min(0.0, yz), fmt), _bound_text(hi[1], max(0.0, yz), fmt), fmt % xz),
        (fmt % lo[2], fmt % hi[2], fmt % yz),
    ]
    return [" ".join(line) for line in lines]


def frame_rows(
    ds: xr.Dataset,
    frame: int,
    *,
    fmt: str = "%.17g",
    order: np.ndarray | None = None,
    shuffle_seed: Sequence[int] | int | None = None,
    label: str | None = None,
    columns: Sequence[str] | None = None,
) -> Iterator[str]:
    """Text of one frame, in chunks (header first, then rows in id order or ``order``).

    ``order`` (a permutation of the present rows), or ``shuffle_seed`` (a random
    permutation of them drawn from that seed), lets the test helpers write
    unsorted frames like LIGGGHTS does by default.
    """
    names = list(columns) if columns is not None else dump_columns(ds)
    present = _present(ds, frame, names)
    idx = np.flatnonzero(present)
    if "id" in ds.data_vars:
        ids = np.asarray(ds["id"].isel(frame=frame).values)[idx].astype(np.int64)
        sort = np.argsort(ids, kind="stable")
        idx, ids = idx[sort], ids[sort]
    else:
        ids = np.asarray(ds["particle"].values)[idx].astype(np.int64)
    if order is None and shuffle_seed is not None:  # the rows present, not natoms (a subset)
        order = np.random.default_rng(shuffle_seed).permutation(idx.size)
    if order is not None:
        idx, ids = idx[order], ids[order]
    step = int(ds["timestep"].values[frame]) if "timestep" in ds.coords else frame
    boundary = ds.attrs.get("boundary", "pp pp pp")
    lo = np.asarray(ds["box_lo"].values[frame], float)
    hi = np.asarray(ds["box_hi"].values[frame], float)
    tilt = np.asarray(ds["box_tilt"].values[frame], float) if "box_tilt" in ds else None
    head = ["ITEM: TIMESTEP", str(step)]
    if label is not None:
        head += ["ITEM: LABEL", label]
    head += ["ITEM: NUMBER OF ATOMS", str(len(idx))]
    head.append(f"ITEM: BOX BOUNDS {'xy xz yz ' if tilt is not None else ''}{boundary}")
    head += _box_lines(lo, hi, tilt, fmt)
    head.append("ITEM: ATOMS " + " ".join(names) + " ")
    yield "\n".join(head) + "\n"
    if not len(idx):
        return
    columns_data, formats = [], []
    for name in names:
        if name == "id":
            columns_data.append(ids)
            formats.append("%d")
            continue
        values = np.asarray(ds[name].isel(frame=frame).values)[idx]
        columns_data.append(values)
        formats.append(
            "%d" if values.dtype.kind in "iu" else ("%s" if values.dtype.kind in "OUS" else fmt)
        )
    row_fmt = " ".join(formats) + " \n"
    table = list(zip(*(c.tolist() for c in columns_data), strict=True))
    block = 20000
    for start in range(0, len(table), block):
        yield "".join(row_fmt % row for row in table[start : start + block])


@contextlib.contextmanager
def atomic_open(path: str | os.PathLike, *, overwrite: bool, mode: str = "wt"):
    """A file handle whose content replaces ``path`` only when the block succeeds.

    ``.gz`` and ``.bz2`` suffixes compress.
    """
    path = os.fspath(path)
    with atomic_path(path, overwrite=overwrite) as tmp:
        if path.endswith(".gz"):
            fh = gzip.open(tmp, mode)
        elif path.endswith(".bz2"):
            fh = bz2.open(tmp, mode)
        else:
            fh = open(tmp, mode)
        with fh:
            yield fh


def to_dump(
    ds: xr.Dataset,
    path: str | os.PathLike,
    *,
    fmt: str = "%.17g",
    overwrite: bool = False,
    columns: Sequence[str] | None = None,
    label: str | None = None,
    progress: bool | None = None,
) -> None:
    """Write a particles Dataset as a LIGGGHTS text dump (atomic; ``.gz``/``.bz2`` by suffix).

    Parameters
    ----------
    ds : xarray.Dataset
        Particles Dataset (dims ``frame``, ``particle``), e.g. from
        :func:`granxr.open_trajectory`. Values are written in SI.
    path : path-like
        Output file.
    fmt : str
        printf format of floats (``"%.17g"``: exact round trip; ``"%g"``:
        what LIGGGHTS writes). For triclinic boxes LAMMPS stores the bounding
        box; with ``"%.17g"`` its values are chosen so that the box read back
        is bit for bit the one written (rarely, an exact decimal of more than
        17 digits is needed for that).
    overwrite : bool
        Replace an existing file.
    columns : sequence of str, optional
        Column order (default: ``id`` then the per-particle variables).
    label : str, optional
        Write an ``ITEM: LABEL`` block.
    progress : bool, optional
        Progress bar over frames.

    Examples
    --------
    >>> import granxr, tempfile, os, pathlib
    >>> ds = granxr.testing.make_trajectory(n_particles=3, n_frames=1, seed=0, columns=["x"])
    >>> path = os.path.join(tempfile.mkdtemp(), "a.dump")
    >>> to_dump(ds, path, fmt="%g")
    >>> pathlib.Path(path).read_text().splitlines()[8]
    'ITEM: ATOMS id x '
    """
    from granxr.options import progress_enabled

    if ds.attrs.get("units_system", "si") != "si":
        from granxr.units import to_units

        ds = to_units(ds, "si")
    frames = range(ds.sizes["frame"])
    if progress_enabled(progress) and (progress or len(frames) > 20):
        from granxr.options import progress_bar as tqdm

        frames = tqdm(frames, desc="writing dump", unit="frame")
    with atomic_open(path, overwrite=overwrite) as fh:
        for k in frames:
            for chunk in frame_rows(ds, k, fmt=fmt, label=label, columns=columns):
                fh.write(chunk)
