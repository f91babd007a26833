"""A finished sweep as one DataTree with the swept parameters as dimensions (:func:`open_sweep`).

:func:`~granxr.simulation.sweep` saves its result tree in the sweep root
(``granxr-sweep.nc``, by :func:`save_sweep`: the one NetCDF writer, atomically), so a
sweep can be opened again later, from another process, or after ``granxr sweep``.
:func:`open_sweep` reads that file and the runs' own directories:

* ``/`` holds one value per run (``status``, ``error``, ``elapsed``, ``returncode``,
  ``name``, ``workdir``, and ``analysis_error`` when there was an ``analyze``); for a grid
  sweep every parameter is a dimension with its values as an indexed coordinate
  (``restitution: 2, seed: 2``), so ``tree.ds.elapsed.sel(restitution=0.5)`` works; a
  ``zip`` sweep keeps its ``run`` dimension with the parameters as coordinates (indexed
  for one parameter);
* ``/final``: each run's last thermo row (and ``analyze``'s numbers), on the same dims;
* ``/particles``: every run's particles stacked on those dims, lazily (dask arrays whose
  tasks read the dumps), padded with NaN (float variables) or
  :data:`granxr.conventions.INT_FILL` (integer variables) where a run has fewer frames
  or other particle ids; ``timestep``/``time`` gain the parameter dims where runs differ;
* ``/log``: every run's thermo columns (``step`` dimension), stacked the same way.

A run the sweep resumed from a restart file (``resumed_from``) is opened with its parts,
as :func:`~granxr.simulation.restart.open_run` joins them: its whole trajectory, and its
thermo rows, each part's from the step it took over at.

A run that failed or never ran has NaN (and fill values) in ``/particles`` and ``/log``;
its ``status`` says why.

Examples
--------
>>> import tempfile
>>> from granxr.simulation import sweep
>>> from granxr.simulation.scene import example_scene
>>> root = tempfile.mkdtemp()
>>> _ = sweep(example_scene(), {"species[0].material.restitution": [0.5, 0.9], "seed": [1, 2]},
...           root=root, progress=False)
>>> tree = open_sweep(root)
>>> dict(tree.ds.sizes)
{'restitution': 2, 'seed': 2}
>>> tree["particles"].ds.vz.dims
('restitution', 'seed', 'frame', 'particle')
>>> int(tree["particles"].ds.vz.sel(restitution=0.9, seed=1).isel(frame=-1).count())
50
"""

from __future__ import annotations

import json
import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from granxr.errors import SweepError

__all__ = ["open_sweep", "save_sweep", "ingest_sweep", "SWEEP_FILE"]

#: the result tree a sweep leaves in its root
SWEEP_FILE = "granxr-sweep.nc"


def save_sweep(tree, root: str | os.PathLike) -> Path:
    """Write a sweep's result tree to ``root/granxr-sweep.nc`` (atomically, replacing an
    older one) with :func:`granxr.io.export.netcdf.write_netcdf`.

    The parameters' multi-index (a grid) is stored as plain coordinates; the parameter
    paths are in the root's ``parameters`` attribute (JSON).

    Examples
    --------
    >>> import tempfile, xarray as xr
    >>> tree = xr.DataTree(xr.Dataset({"status": ("run", ["ok"])}, coords={"seed": ("run", [1])},
    ...                               attrs={"parameters": '["seed"]'}))
    >>> save_sweep(tree, tempfile.mkdtemp()).name
    'granxr-sweep.nc'
    """
    from granxr.io.export.netcdf import write_netcdf

    return write_netcdf(_plain(tree), Path(root) / SWEEP_FILE, overwrite=True, progress=False)


def _plain(tree):
    """The tree with every multi-index as plain coordinates (NetCDF cannot store one)."""
    import xarray as xr

    def plain(ds):
        indexed = [name for name in ds.xindexes if name not in ds.dims]
        return ds.reset_index(indexed) if indexed else ds

    flat = xr.DataTree.from_dict({node.path: plain(node.to_dataset()) for node in tree.subtree})
    flat.attrs = dict(tree.attrs)
    return flat


def ingest_sweep(
    root: str | os.PathLike,
    out_nc: str | os.PathLike,
    *,
    overwrite: bool = False,
    compress: bool = False,
    progress: bool | None = None,
) -> Path:
    """Write :func:`open_sweep` ``(root)`` to one NetCDF file (groups ``/final``,
    ``/particles``, ``/log``), streamed by :func:`granxr.io.export.netcdf.write_netcdf`.

    A multi-index of a ``zip`` sweep is stored as plain coordinates. Read it back with
    ``xr.open_datatree(out_nc)``.

    Raises
    ------
    FileExistsError
        If ``out_nc`` exists and ``overwrite`` is false (nothing is read or written).
    SweepError
        If ``root`` holds no saved sweep.

    Examples
    --------
    >>> import tempfile, pathlib, xarray as xr
    >>> from granxr.simulation import sweep
    >>> from granxr.simulation.scene import example_scene
    >>> root = pathlib.Path(tempfile.mkdtemp())
    >>> _ = sweep(example_scene(), {"seed": [1, 2]}, root=root, progress=False)
    >>> out = ingest_sweep(root, root / "all.nc", progress=False)
    >>> xr.open_datatree(out)["particles"].ds.x.dims
    ('seed', 'frame', 'particle')
    """
    from granxr._atomic import refuse_existing
    from granxr.io.export.netcdf import write_netcdf

    out = Path(out_nc).absolute()
    refuse_existing(out, overwrite)
    tree = _plain(open_sweep(root))
    return write_netcdf(tree, out, overwrite=overwrite, compression="zlib" if compress else None,
                        complevel=1, progress=progress, desc="ingest sweep")  # fmt: skip


def open_sweep(root: str | os.PathLike, *, chunks: dict | None = None):
    """A sweep's runs as one DataTree with the swept parameters as dimensions.

    Parameters
    ----------
    root : path
        The sweep root (``root=`` of :func:`~granxr.simulation.sweep`), with the
        ``granxr-sweep.nc`` the sweep saved and the run directories.
    chunks : dict, optional
        Dask chunks of each run's particles (default ``{"frame": 1}``: one task per
        frame and run).

    Returns
    -------
    xarray.DataTree
        ``/`` (per-run values), ``/final``, ``/particles`` and ``/log`` (see the module
        notes); groups without data in any run are left out.

    Raises
    ------
    SweepError
        If ``root`` holds no saved sweep (``granxr-sweep.nc``), or the file does not
        describe a sweep.

    Examples
    --------
    >>> import tempfile
    >>> from granxr.simulation import sweep
    >>> from granxr.simulation.scene import example_scene
    >>> root = tempfile.mkdtemp()
    >>> _ = sweep(example_scene(), {"species[0].material.friction": [0.3, 0.6]}, root=root,
    ...           progress=False)
    >>> tree = open_sweep(root)
    >>> [str(s) for s in tree.ds.status.sel(friction=[0.3, 0.6]).values]
    ['ok', 'ok']
    >>> tree["log"].ds.KinEng.dims
    ('friction', 'step')
    """
    import xarray as xr

    root = Path(root).absolute()
    path = root / SWEEP_FILE
    if not path.is_file():
        raise SweepError(f"{root} holds no saved sweep ({SWEEP_FILE}); run the sweep there "
                         "(resume=True runs only what is missing) to write it")  # fmt: skip
    with xr.open_datatree(path) as saved:
        saved = saved.load()
    ds = saved.to_dataset()
    try:
        paths = json.loads(ds.attrs["parameters"])
        names = [str(n) for n in ds["name"].values]
    except (KeyError, ValueError, TypeError) as exc:
        raise SweepError(f"{path} does not describe a sweep ({type(exc).__name__}: {exc})") from exc
    from granxr.simulation.sweeps import coordinate_names

    params = [coordinate_names(paths)[p] for p in paths]
    missing = [p for p in params if p not in ds.coords]
    if missing:
        raise SweepError(f"{path} lacks the parameter coordinates {missing}")
    values = {p: ds[p].values.tolist() for p in params}
    grid = _grid(values)
    arrange = _Arrangement(params, values, grid)

    tree: dict[str, Any] = {"/": arrange.scalars(ds)}
    if "final" in saved.children:
        tree["/final"] = arrange.scalars(saved["final"].to_dataset())
    statuses = [str(s) for s in ds["status"].values] if "status" in ds else ["?"] * len(names)
    systems = [_run_system(root / n, s) for n, s in zip(names, statuses, strict=True)]
    parts = [None if s is None or "particles" not in s.children else s["particles"].ds
             for s in systems]  # fmt: skip
    if any(p is not None for p in parts):
        parts = [None if p is None else p.chunk(chunks or {"frame": 1}) for p in parts]
        tree["/particles"] = arrange.stack(parts, names)
    logs = [None if s is None or "log" not in s.children else _thermo(s["log"].ds)
            for s in systems]  # fmt: skip
    if any(lg is not None for lg in logs):
        tree["/log"] = arrange.stack(logs, names)
    out = xr.DataTree.from_dict(tree)
    out.attrs = {**ds.attrs, "sweep_root": str(root)}
    return out


def _grid(values: dict[str, list]) -> bool:
    """True if the runs are every combination of the parameters' distinct values, once."""
    combos = list(zip(*values.values(), strict=True))
    if len(set(combos)) != len(combos):
        return False
    size = 1
    for v in values.values():
        size *= len(dict.fromkeys(v))
    return size == len(combos)


class _Arrangement:
    """Where each run goes: a cell of the parameter grid, or a position along ``run``."""

    def __init__(self, params: list[str], values: dict[str, list], grid: bool) -> None:
        self.params, self.values, self.grid = params, values, grid
        self.levels = {p: list(dict.fromkeys(values[p])) for p in params}
        self.n = len(values[params[0]])

    def coords(self) -> dict[str, Any]:
        if self.grid:
            return {p: self.levels[p] for p in self.params}
        return {p: ("run", self.values[p]) for p in self.params}

    def index(self, ds):
        """``run`` indexed by the parameters (a multi-index for several), so that
        ``.sel(friction=0.4)`` works; unindexed where values repeat."""
        import xarray as xr

        try:
            if len(self.params) == 1:
                return ds.set_xindex(self.params[0])
            return ds.set_xindex(self.params, xr.indexes.PandasMultiIndex)
        except (ValueError, TypeError):
            return ds

    def _cell(self, i: int) -> tuple[int, ...]:
        return tuple(self.levels[p].index(self.values[p][i]) for p in self.params)

    def scalars(self, ds):
        """A Dataset on ``run`` (as the sweep saved it) on the parameter dims."""
        import numpy as np
        import xarray as xr

        ds = ds.drop_vars([p for p in self.params if p in ds.coords])
        if not self.grid:
            return self.index(ds.assign_coords(self.coords()))
        shape = tuple(len(self.levels[p]) for p in self.params)
        order = np.empty(shape, dtype=np.int64)
        for i in range(self.n):
            order[self._cell(i)] = i
        flat = order.ravel()
        out = {}
        for name, var in ds.variables.items():
            if var.dims != ("run",):
                continue
            out[name] = xr.Variable(self.params, var.values[flat].reshape(shape), var.attrs)
        return xr.Dataset({k: v for k, v in out.items() if k not in ds.coords},
                          coords={**{k: v for k, v in out.items() if k in ds.coords},
                                  **self.coords()}, attrs=ds.attrs)  # fmt: skip

    def stack(self, datasets: Sequence, names: Sequence[str]):
        """Per-run Datasets (``None`` for a run without data) stacked on the parameter
        dims, aligned by an outer join with NaN / INT_FILL padding; stays lazy."""
        import xarray as xr

        present = [d for d in datasets if d is not None]
        fill = _fill_values(present)
        template = present[0]
        filled = [d if d is not None else _empty_like(template) for d in datasets]
        aligned = xr.align(*filled, join="outer", fill_value=fill)
        aligned = [_keep_ints(a, d) for a, d in zip(aligned, filled, strict=True)]
        if self.grid:
            nested: Any = _nest(
                aligned,
                [self._cell(i) for i in range(self.n)],
                [len(self.levels[p]) for p in self.params],
            )
            out = xr.combine_nested(nested, concat_dim=self.params, coords="different",
                                    compat="no_conflicts", join="outer", fill_value=fill,
                                    combine_attrs="drop_conflicts")  # fmt: skip
            out = out.assign_coords(self.coords()).transpose(*self.params, ...)
        else:
            out = xr.concat(aligned, dim="run", coords="different", compat="no_conflicts",
                            join="outer", fill_value=fill,
                            combine_attrs="drop_conflicts")  # fmt: skip
            out = self.index(out.assign_coords(self.coords()))
        for name, var in out.data_vars.items():
            if name in fill and var.dtype.kind in "iu":
                var.encoding["_FillValue"] = fill[name]
        return out


def _nest(items: list, cells: list[tuple[int, ...]], shape: list[int]) -> list:
    """Items placed at their cells of a nested list of the given shape."""
    if len(shape) == 1:
        row = [None] * shape[0]
        for item, (k,) in zip(items, cells, strict=True):
            row[k] = item
        return row
    groups: list[list] = [[] for _ in range(shape[0])]
    inner: list[list] = [[] for _ in range(shape[0])]
    for item, cell in zip(items, cells, strict=True):
        groups[cell[0]].append(item)
        inner[cell[0]].append(cell[1:])
    return [_nest(g, c, shape[1:]) for g, c in zip(groups, inner, strict=True)]


def _fill_values(datasets: Sequence) -> dict[str, Any]:
    """NaN for float variables, INT_FILL for integer ones (so ints stay ints when padded)."""
    import numpy as np

    from granxr.conventions import INT_FILL

    fill: dict[str, Any] = {}
    for ds in datasets:
        for name, var in ds.variables.items():
            if name in ds.indexes:
                continue
            if var.dtype.kind in "iu":
                fill.setdefault(name, var.encoding.get("_FillValue", INT_FILL))
            elif var.dtype.kind == "b":
                fill.setdefault(name, False)
            else:
                fill.setdefault(name, np.nan)
    return fill


def _keep_ints(aligned, original):
    """``xr.align`` keeps dtypes with our fill values; this guards the integer dtype of
    variables that an all-present run did not need to pad."""
    for name, var in original.variables.items():
        kept = name in aligned.variables and aligned[name].dtype == var.dtype
        if not kept and name in aligned.variables and var.dtype.kind in "iu":
            aligned[name] = aligned[name].astype(var.dtype)
    return aligned


def _empty_like(template):
    """A run without data: the template's variables, no frames or particles (the padding
    fills them)."""
    return template.isel({d: slice(0, 0) for d in ("frame", "step", "particle")
                          if d in template.dims})  # fmt: skip


def _thermo(log):
    """The thermo columns of a run's log (variables on ``step`` only)."""
    keep = [name for name, var in log.data_vars.items() if var.dims == ("step",)]
    thermo = log[keep]
    return thermo.drop_vars([c for c in thermo.coords if thermo[c].dims != ("step",)])


def _with_parts(run_dir: Path, sources: dict[str, Any]) -> dict[str, Any]:
    """The sources of a run with parts (:mod:`granxr.simulation.restart`): its particles
    as :func:`~granxr.simulation.restart.open_run` joins them, and its thermo rows, each
    part's from the step it took over at."""
    from granxr.simulation.restart import open_run, run_thermo

    tree = open_run(run_dir)
    out = dict(sources)
    if "particles" in tree.children:
        out["particles"] = tree["particles"].to_dataset()
    thermo = run_thermo(run_dir)
    if thermo is not None:
        out["log"] = thermo
    return out


def _run_system(run_dir: Path, status: str):
    """A run's system tree (particles with repeated stage-boundary frames once, log),
    as :func:`~granxr.simulation.ingestion.ingest` opens it; None without outputs. Output
    of a completed run that cannot be read raises; a failed run's is left out."""
    from granxr.errors import GranxrError
    from granxr.simulation.ingestion import open_run_system, run_sources
    from granxr.simulation.runner import COMPLETE

    if not run_dir.is_dir():
        if status in COMPLETE:
            raise SweepError(f"run directory {run_dir} of a completed run is missing")
        return None
    sources = run_sources(run_dir)
    sources = {k: sources[k] for k in ("particles", "log") if k in sources}
    if not sources:
        return None
    from granxr.simulation.runner import PARTS

    if (run_dir / PARTS).is_file():  # resumed (or continued): the run and its parts as one
        sources = _with_parts(run_dir, sources)
    try:
        return open_run_system(sources, progress=False)
    except (GranxrError, OSError):
        if status in COMPLETE:
            raise
        return None  # a run that failed early: partial or unreadable output, see its status
