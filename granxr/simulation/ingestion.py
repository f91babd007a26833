"""Ingest a LIGGGHTS run (particles, meshes, contacts, thermo log) into one NetCDF file.

"Open the run's system, stream it to NetCDF": the run's files are opened with the
io layer (:func:`granxr.open_trajectory`, :func:`granxr.open_mesh`,
:func:`granxr.open_contacts`, :func:`granxr.read_log`; this module parses nothing
itself) into the tree of :func:`granxr.open_system` (groups ``/particles``,
``/meshes/<name>``, ``/contacts``, ``/log``, ``/alignment``), which
:func:`granxr.io.export.netcdf.write_netcdf`, the one NetCDF writer, streams to the file
in blocks of frames (contacts in blocks of rows), so memory does not grow with
the length of the run. The file is written under a temporary name in the same
folder and renamed when complete; integer columns stay integers. Read it back
with ``xr.open_datatree(path)``.

Examples
--------
>>> import tempfile, pathlib, xarray as xr
>>> import granxr
>>> from granxr.simulation.ingestion import ingest
>>> tmp = pathlib.Path(tempfile.mkdtemp())
>>> parts = granxr.testing.make_trajectory(n_particles=20, n_frames=4, seed=0)
>>> out = ingest({"particles": parts}, tmp / "run.nc", progress=False)
>>> tree = xr.open_datatree(out)
>>> tree["particles"].sizes["frame"]
4
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from granxr.errors import ConcatError, ExportError

__all__ = ["ingest", "run_sources"]


def run_sources(run_dir: str | os.PathLike) -> dict[str, Any]:
    """The files of a run directory, by part, for :func:`ingest` or ``open_system``.

    A run made by :func:`granxr.simulation.run` (with ``scene.toml``) lists exactly the
    scene's outputs; any other directory uses what is in ``post/``. ``run_status`` (and
    ``run_warnings``, ``run_error``) come from the run's record: its status when it
    completed (``ok``, ``lost_particles``, ``short_insertion``), ``incomplete`` for a
    granxr run directory without one (failed, killed or still running).

    Examples
    --------
    >>> import tempfile
    >>> run_sources(tempfile.mkdtemp())
    {}
    """
    from granxr.simulation.runner import DECK, LOG, find_outputs, run_record

    run_dir = Path(run_dir)
    if not run_dir.is_dir():
        raise ExportError(f"run directory {str(run_dir)!r} does not exist")
    scene = None
    if (run_dir / "scene.toml").exists():
        from granxr.simulation.scene import load_scene

        scene = load_scene(run_dir / "scene.toml")
    outputs = find_outputs(run_dir, scene)
    sources: dict[str, Any] = {}
    if outputs["particles"]:  # every stage's, text dumps and VTK series alike
        sources["particles"] = outputs["particles"]
    if outputs["mesh"]:
        sources["meshes"] = {"walls": outputs["mesh"]}
    if outputs["contacts"]:
        sources["contacts"] = outputs["contacts"]
    if outputs.get("bodies"):
        sources["bodies"] = outputs["bodies"]
    if (run_dir / LOG).exists():
        sources["log"] = run_dir / LOG
    if (run_dir / DECK).exists():
        sources["deck"] = run_dir / DECK
    if scene is not None:
        sources["scene"] = (run_dir / "scene.toml").read_text()
    record = run_record(run_dir)
    if record is not None:
        sources["run_status"] = record["status"]
        sources["run_warnings"] = [str(w) for w in record.get("warnings", [])]
        sources["run_error"] = str(record.get("error", ""))
    elif (run_dir / DECK).exists():
        sources["run_status"] = "incomplete"
    return sources


def open_run_system(sources: Mapping[str, Any], progress: bool | None = False):
    """The run's system (:func:`granxr.open_system`) from its sources, repeated
    timesteps written once; None when there is nothing to ingest."""
    import xarray as xr

    import granxr

    def as_list(value):
        if isinstance(value, (str, os.PathLike)):
            return [str(value)]
        return [str(v) for v in value]

    dt = None
    log = sources.get("log")
    if log is not None:
        log = log if isinstance(log, xr.Dataset) else granxr.read_log(log)
        steps = np.unique(log["timestep"].values) if "timestep" in log else []
        dt = float(steps[0]) if len(steps) == 1 else None
    particles = sources.get("particles")
    if particles is not None:
        if not isinstance(particles, xr.Dataset):
            particles = open_run_particles(as_list(particles), dt)
        particles = unique_frames(particles)
    meshes = {}
    for name, mesh in dict(sources.get("meshes") or {}).items():
        if not isinstance(mesh, xr.Dataset):
            mesh = granxr.open_mesh(as_list(mesh), progress=progress)
        meshes[name] = unique_frames(mesh)
    contacts = sources.get("contacts")
    if contacts is not None:
        if not isinstance(contacts, xr.Dataset):
            deck = sources.get("deck")
            contacts = granxr.open_contacts(
                as_list(contacts), deck=None if deck is None else str(deck), progress=progress
            )
        contacts = _unique_contact_frames(contacts)
    bodies = sources.get("bodies")
    if bodies is not None:
        if not isinstance(bodies, xr.Dataset):
            bodies = granxr.open_bodies(as_list(bodies))  # granxr's ms_<property> computes
        bodies = unique_frames(bodies)
    if particles is None and not meshes and contacts is None and bodies is None and log is None:
        return None
    return granxr.open_system(
        particles=particles,
        meshes=meshes or None,
        contacts=contacts,
        log=log,
        dt=dt,
        bodies=bodies,
    )


def open_run_particles(paths: list[str], dt: float | None):
    """Every particle output of a run as one Dataset.

    Consecutive files of one format (a stage's text dump, a VTK series, or text dumps of
    several stages) open together as :func:`granxr.open_trajectory` opens them; when the
    stages switch format (stage 1 a text dump, stage 2 VTK), the outputs follow each other
    along ``frame`` in step order (union of the particles, as for the files of one run).
    Outputs whose variables differ cannot describe the same particles: ConcatError naming
    both.
    """
    import granxr
    from granxr.io.sniff import sniff
    from granxr.io.trajectory import _concat_frames

    groups: list[tuple[str, list[str]]] = []
    for path in paths:
        kind = sniff(path).kind
        if groups and groups[-1][0] == kind:
            groups[-1][1].append(path)
        else:
            groups.append((kind, [path]))
    if len(groups) == 1:
        return granxr.open_trajectory(paths, dt=dt)
    # dask chunks keep the concatenation lazy (xr.concat would load lazily indexed arrays)
    parts = [granxr.open_trajectory(files, dt=dt, chunks={"frame": 16}) for _, files in groups]
    firsts = [files[0] for _, files in groups]
    names = [sorted(n for n, v in ds.data_vars.items() if "particle" in v.dims) for ds in parts]
    for k in range(1, len(parts)):
        if names[k] != names[0]:
            only_a = sorted(set(names[0]) - set(names[k]))
            only_b = sorted(set(names[k]) - set(names[0]))
            raise ConcatError(
                f"particle outputs {firsts[0]} ({groups[0][0]}) and {firsts[k]} ({groups[k][0]}) "
                f"have other variables (only in the first: {only_a or 'none'}; only in the "
                f"second: {only_b or 'none'}), so they cannot be one trajectory; give the "
                "stages' outputs the same columns, or open each with granxr.open_trajectory"
            )
    ds = _concat_frames(parts, firsts)
    for name, var in parts[0].data_vars.items():  # an empty part may widen an int dtype
        if ds[name].dtype != var.dtype and var.dtype.kind in "iu":
            encoding = dict(ds[name].encoding)
            ds[name] = ds[name].astype(var.dtype)
            ds[name].encoding.update(encoding)
    # per-frame coordinates (timestep, natoms, time) stay in memory, not dask
    ds = ds.assign_coords(
        {n: c.compute() for n, c in ds.coords.items() if c.chunks is not None and n != "frame"}
    )
    steps = np.asarray(ds["timestep"].values)
    order = np.argsort(steps, kind="stable")
    if not np.array_equal(order, np.arange(len(steps))):
        ds = ds.isel(frame=order).assign_coords(frame=np.arange(len(steps)))
    return ds


def _first_of_each(steps: np.ndarray) -> np.ndarray | None:
    """Indices of the first occurrence of every step, or None if all are unique."""
    _, first = np.unique(steps, return_index=True)
    return None if len(first) == len(steps) else np.sort(first)


def unique_frames(ds):
    """Drop repeated timesteps (each stage's output starts with the step the previous
    stage's output ended with), keeping the first."""
    if "timestep" not in ds.coords or "frame" not in ds.dims:
        return ds
    keep = _first_of_each(np.asarray(ds["timestep"].values))
    if keep is None:
        return ds
    ds = ds.isel(frame=keep)
    return ds.assign_coords(frame=np.arange(len(keep))) if "frame" in ds.coords else ds


def _unique_contact_frames(ds):
    """The same for contacts: rows of a repeated step's second frame are dropped."""
    if "step" not in ds.dims or "frame" not in ds.coords:
        return ds
    keep = _first_of_each(np.asarray(ds["step"].values))
    if keep is None:
        return ds
    frames = np.asarray(ds["frame"].values)
    rows = np.flatnonzero(np.isin(frames, keep))
    ds = ds.isel(step=keep, contact=rows)
    renumber = np.full(int(frames.max(initial=0)) + 1, -1, dtype=np.int64)
    renumber[keep] = np.arange(len(keep))
    return ds.assign_coords(frame=("contact", renumber[np.asarray(ds["frame"].values)]))


def ingest(
    run_dir_or_paths: str | os.PathLike | Mapping[str, Any],
    out_nc: str | os.PathLike,
    *,
    overwrite: bool = False,
    compress: bool = False,
    progress: bool | None = None,
) -> Path:
    """Write a run's particles, meshes, contacts and log into one NetCDF file with groups.

    The run is opened as :func:`granxr.open_system` does (repeated timesteps at
    stage boundaries written once) and streamed to the file, so the file is the
    same tree as ``open_system(...).to_netcdf`` writes, plus the run's attributes
    (``source``, ``scene_toml``) on the root, and how the run ended:
    ``granxr_run_status`` (``ok``, ``lost_particles``, ``short_insertion`` or
    ``incomplete``, see :func:`run_sources`), with ``granxr_run_error`` and
    ``granxr_run_warnings`` (LIGGGHTS' ``WARNING:`` lines, one per line) when there are.

    Parameters
    ----------
    run_dir_or_paths : path or mapping
        A run directory (from :func:`granxr.simulation.run` or any folder with a ``post/``
        and ``log.liggghts``), or a mapping with any of ``particles`` (paths or a
        Dataset), ``meshes`` (``{name: paths or Dataset}``), ``contacts``, ``log``,
        ``deck``.
    out_nc : path
        The NetCDF file to write (by :func:`granxr.io.export.netcdf.write_netcdf`).
    overwrite : bool
        Replace an existing file, atomically. Default: refuse it.
    compress : bool
        zlib compression (level 1) of the per-frame variables; off by default
        because on DEM float data it costs far more time than it saves space.
    progress : bool, optional
        Progress bar over frames (default: the global option).

    Returns
    -------
    Path
        ``out_nc`` (absolute).

    Raises
    ------
    FileExistsError
        If ``out_nc`` exists and ``overwrite`` is false (nothing is read or written).
    ExportError
        If the run directory does not exist, or there is nothing to ingest.

    Examples
    --------
    >>> import tempfile, pathlib
    >>> import granxr
    >>> tmp = pathlib.Path(tempfile.mkdtemp())
    >>> parts = granxr.testing.make_trajectory(n_particles=5, n_frames=2, seed=1)
    >>> ingest({"particles": parts}, tmp / "a.nc", progress=False).name
    'a.nc'
    """
    from granxr._atomic import refuse_existing
    from granxr.io.export.netcdf import write_netcdf

    out = Path(out_nc).absolute()
    refuse_existing(out, overwrite)  # before opening the run
    if isinstance(run_dir_or_paths, Mapping):
        sources = dict(run_dir_or_paths)
        source_label = "mapping"
    else:
        sources = run_sources(run_dir_or_paths)
        source_label = str(Path(run_dir_or_paths).absolute())
    tree = open_run_system(sources, progress)
    if tree is None:
        raise ExportError(f"nothing to ingest in {source_label}")
    attrs = {
        "Conventions": "CF-1.11",
        "title": "LIGGGHTS run ingested by granxr",
        "source": source_label,
    }
    if tree.attrs.get("source"):
        attrs["part_sources"] = tree.attrs["source"]
    if sources.get("scene"):
        attrs["scene_toml"] = str(sources["scene"])
    if sources.get("run_status"):
        attrs["granxr_run_status"] = str(sources["run_status"])
        if sources.get("run_error"):
            attrs["granxr_run_error"] = str(sources["run_error"])
        if sources.get("run_warnings"):
            attrs["granxr_run_warnings"] = "\n".join(sources["run_warnings"])
    tree.attrs = attrs
    return write_netcdf(
        tree, out, overwrite=overwrite, compression="zlib" if compress else None, complevel=1,
        progress=progress, desc="ingest",
    )  # fmt: skip
