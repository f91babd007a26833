"""A whole simulation as one ``xarray.DataTree`` (``granxr.open_system``).

A LIGGGHTS run leaves particles, wall meshes, contacts and a log in separate
files, written at different intervals. :func:`open_system` puts them in one
tree::

    /                 attrs only (so nothing is inherited by the parts)
    /particles        the particles Dataset (granxr.open_trajectory)
    /meshes/<name>    one mesh Dataset per wall (granxr.open_mesh)
    /contacts         the contacts Dataset (granxr.open_contacts), or
    /contacts/<name>  several (pair and wall contacts)
    /log              the thermo Dataset (granxr.read_log)
    /bodies           multisphere bodies (granxr.open_bodies), when given
    /alignment        the union of the parts' timesteps and which part has each

The parts keep their own frames: a frame that exists in one part only is kept,
and marked. ``/alignment`` has ``present(timestep, part)`` and
``complete(timestep)`` (every frame-bearing part has this step); every part gets
a ``complete`` coordinate on its frame dimension (``frame`` for particles and
meshes, ``step`` for contacts). The log, sampled every ``thermo`` steps, is not
part of the alignment.

:func:`to_netcdf` writes the tree as NetCDF-4 groups, streamed and atomically
(through :func:`granxr.io.export.netcdf.write_netcdf`); ``xr.open_datatree(path)`` reads it
back identical.
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
import xarray as xr

__all__ = ["open_system", "to_netcdf", "at_timestep"]

_Source = Any  # path, glob, list of paths, or an already opened xr.Dataset


def _frame_dim(ds: xr.Dataset) -> str | None:
    """The dimension of a part's frames, whose coordinate ``timestep`` gives the step."""
    if "frame" in ds.dims and "timestep" in ds.coords and ds.timestep.dims == ("frame",):
        return "frame"
    if "step" in ds.dims and "contact" in ds.dims:  # contacts Dataset
        return "step"
    return None


def _steps(ds: xr.Dataset) -> np.ndarray | None:
    dim = _frame_dim(ds)
    if dim == "frame":
        return np.asarray(ds.timestep.values, dtype=np.int64)
    if dim == "step":
        return np.asarray(ds.step.values, dtype=np.int64)
    return None


def _open(kind: str, source: _Source, **kwargs) -> xr.Dataset:
    if isinstance(source, xr.Dataset):
        return source
    if kind == "particles":
        from granxr.io.trajectory import open_trajectory

        return open_trajectory(source, **kwargs)
    if kind == "mesh":
        from granxr.io.mesh import open_mesh

        return open_mesh(source, **kwargs)
    if kind == "contacts":
        from granxr.io.local import open_contacts

        return open_contacts(source, **kwargs)
    if kind == "bodies":
        from granxr.io.bodies import open_bodies

        return open_bodies(source, **kwargs)
    from granxr.io.log import read_log

    return read_log(source)


def _with_time(ds: xr.Dataset, dt: float | None) -> xr.Dataset:
    """Add ``time`` beside ``timestep`` when the timestep size is known and time is missing."""
    dim = _frame_dim(ds)
    if dt is None or dim is None or "time" in ds.coords:
        return ds
    steps = _steps(ds)
    return ds.assign_coords(time=(dim, steps * dt, {"units": "s", "long_name": "time"}))


def _log_style(log: str | os.PathLike, source_units: str | None) -> str | None:
    """The run's ``units`` style from its log (``source_units`` when it sets none).

    The rules of :func:`granxr.io.particles.source_units_near` for one given log:
    ``units lj`` is read as SI (None: the members say), ``source_units`` must agree.
    """
    from granxr.errors import UnitsError
    from granxr.io.log import units_from_log
    from granxr.units import LIGGGHTS_UNITS

    found = units_from_log(log)
    if found is None or found[0] == "lj":
        return source_units
    style, line = found
    origin = f"log {os.fspath(log)} (line {line})"
    if source_units is not None and style != source_units:
        raise UnitsError(
            f"{os.fspath(log)}: source_units={source_units!r}, but the run's {origin} says "
            f"'units {style}'; drop source_units= or correct it"
        )
    if style not in LIGGGHTS_UNITS:
        raise UnitsError(
            f"{os.fspath(log)}: the run's {origin} says 'units {style}'; granxr reads runs in "
            f"{', '.join(sorted(LIGGGHTS_UNITS))} (pass source_units= if the values are in one)"
        )
    return style


def _assumed(ds: xr.Dataset) -> bool:
    """The member was read as SI because nothing beside its files says its units."""
    return str(ds.attrs.get("source_units_from", "")).startswith("assumed")


def _saved(kind: str, source: _Source) -> bool:
    """An already opened Dataset or a saved file (NetCDF, H5MD): it carries its own units."""
    if isinstance(source, xr.Dataset):
        return True
    if kind != "particles" or (isinstance(source, (str, os.PathLike)) and os.path.isdir(source)):
        return False
    from granxr.io.paths import expand
    from granxr.io.sniff import sniff

    return sniff(expand(source, what="particle file").files[0]).kind in ("h5md", "netcdf-cf")


def _seconds(dt: float, style: str | None) -> float:
    """A timestep size in the time unit of the run's ``units`` style, in seconds."""
    from granxr.units import LIGGGHTS_UNITS, conversion

    system = LIGGGHTS_UNITS[style] if style is not None else "si"
    return float(dt) * conversion(conversion("s", system)[1], "si")[0]


def open_system(
    particles: _Source | None = None,
    meshes: Mapping[str, _Source] | None = None,
    contacts: _Source | Mapping[str, _Source] | None = None,
    log: _Source | None = None,
    *,
    bodies: _Source | None = None,
    deck: str | os.PathLike | None = None,
    dt: float | None = None,
    source_units: str | None = None,
    progress: bool | None = None,
) -> xr.DataTree:
    """Open the particles, wall meshes, contacts and log of one run as a DataTree.

    Parameters
    ----------
    particles : path, glob, list or xarray.Dataset, optional
        Particle output, opened with :func:`granxr.open_trajectory`.
    meshes : mapping of name to path, glob, list or Dataset, optional
        Wall-mesh series, e.g. ``{"chute": "post/mesh_*.vtk"}``, each opened
        with :func:`granxr.open_mesh`.
    contacts : path, glob, list, Dataset, or a mapping of those, optional
        Contact output, opened with :func:`granxr.open_contacts`. A mapping
        (``{"pairs": ..., "walls": ...}``) gives ``/contacts/<name>``.
    log : path or Dataset, optional
        The ``log.liggghts``, read with :func:`granxr.read_log`. Its
        timestep size (in the time unit of the run's ``units`` style: µs for
        ``units micro``) fills ``time``, in seconds, in the other parts unless ``dt``
        is given.
    bodies : path, glob, list or Dataset, optional
        Per-body (multisphere clump) output, opened with :func:`granxr.open_bodies`
        (with ``deck``): ``/bodies``, aligned on ``frame`` like the particles.
    deck : path, optional
        The input deck, passed to :func:`granxr.open_contacts` (the compute
        keywords) and :func:`granxr.open_bodies` (the compute properties).
    dt : float, optional
        Timestep size in seconds (default: from the log, when given).
    source_units : {"si", "cgs", "micro", "nano"}, optional
        The run's LIGGGHTS ``units`` style. Default: the ``units`` line of ``log``, else
        what the members' own logs or decks say (:func:`granxr.io.particles.source_units_near`).
        Every member read from files is opened in it (so the parts, all in SI, were
        converted from the same system); a member read as SI only because nothing beside
        its files said so is read again in the run's style.
    progress : bool, optional
        Progress bars while reading (default: the global option).

    Returns
    -------
    xarray.DataTree
        Groups ``/particles``, ``/meshes/<name>``, ``/contacts``, ``/bodies``, ``/log``
        and ``/alignment`` (see the module docstring).

    Raises
    ------
    granxr.errors.UnitsError
        The members (or the log, or ``source_units``) say different ``units`` styles;
        the message names both.

    Examples
    --------
    >>> import granxr
    >>> parts = granxr.testing.make_trajectory(n_particles=5, n_frames=3, seed=0)
    >>> parts.timestep.values.tolist()
    [0, 1000, 2000]
    >>> tree = open_system(particles=parts, meshes={"wall": parts.isel(frame=[1, 2])})
    >>> tree["alignment"].complete.values.tolist()
    [False, True, True]
    >>> tree["alignment"].present.sel(part="meshes/wall").values.tolist()
    [False, True, True]
    """
    from granxr.io.particles import check_options

    check_options("si", "id", source_units)
    style, log_dt = source_units, None
    if log is not None and not isinstance(log, xr.Dataset):
        style = _log_style(log, source_units)
        if dt is None:
            from granxr.io.log import timestep_from_log

            log_dt = timestep_from_log(log)  # in the run's time unit

    members: dict[str, tuple[str, _Source, dict]] = {}  # node -> (kind, source, kwargs)
    if particles is not None:
        members["particles"] = ("particles", particles, {} if dt is None else {"dt": dt})
    for name, source in (meshes or {}).items():
        _check_name(name)
        members[f"meshes/{name}"] = ("mesh", source, {"progress": progress})
    if contacts is not None:
        kwargs = {"deck": deck, "progress": progress}
        if isinstance(contacts, Mapping) and not isinstance(contacts, xr.Dataset):
            for name, source in contacts.items():
                _check_name(name)
                members[f"contacts/{name}"] = ("contacts", source, kwargs)
        else:
            members["contacts"] = ("contacts", contacts, kwargs)
    if bodies is not None:
        members["bodies"] = ("bodies", bodies, {"deck": deck})
    # every member in the run's units: the first one that knows them tells the others
    nodes: dict[str, xr.Dataset] = {}
    said: tuple[str, str] | None = None  # (style, who says it)
    if style is not None:
        said = (style, "source_units=" if source_units is not None else f"the log {log}")
    saved = {path: _saved(kind, source) for path, (kind, source, _) in members.items()}
    for path, (kind, source, kwargs) in members.items():
        if saved[path]:
            nodes[path] = _open(kind, source, **kwargs)
        else:
            nodes[path] = _open(kind, source, source_units=style, **kwargs)
        found = nodes[path].attrs.get("source_units")
        if found is None or (_assumed(nodes[path]) and not saved[path]):
            continue
        if said is None:
            style, said = found, (found, path)
        elif found != said[0]:
            from granxr.errors import UnitsError

            raise UnitsError(
                f"open_system: {path} is in 'units {found}' "
                f"({nodes[path].attrs.get('source_units_from', 'its attrs')}), but "
                f"{said[1]} says 'units {said[0]}'; the parts of one run share its units "
                "(pass source_units= or open the parts from the same run)"
            )
    for path, (kind, source, kwargs) in members.items():
        if style is not None and not saved[path] and _assumed(nodes[path]):
            nodes[path] = _open(kind, source, source_units=style, **kwargs)  # read again
    if log_dt is not None:
        dt = _seconds(log_dt, style)
        if particles is not None and not saved["particles"]:
            # the log given wins over the one found beside the dump (same time, in s)
            steps = _steps(nodes["particles"])
            time = (steps * dt, {"units": "s", "long_name": "simulation time"})
            nodes["particles"] = nodes["particles"].assign_coords(time=("frame", *time))
    nodes = {path: _with_time(ds, dt) for path, ds in nodes.items()}
    if not nodes and log is None:
        raise ValueError(
            "open_system needs at least one of particles, meshes, contacts, bodies, log"
        )

    aligned = {path: ds for path, ds in nodes.items() if _steps(ds) is not None}
    alignment = _alignment(aligned, dt)
    complete = set(alignment.timestep.values[alignment.complete.values].tolist())
    for path, ds in aligned.items():
        dim = _frame_dim(ds)
        mark = np.isin(_steps(ds), list(complete))
        nodes[path] = ds.assign_coords(
            complete=(dim, mark, {"long_name": "this timestep exists in every part"})
        )
    if log is not None:
        nodes["log"] = _open("log", log)
    nodes["alignment"] = alignment

    root = xr.Dataset(attrs={"title": "LIGGGHTS run", "source": _sources(nodes)})
    return xr.DataTree.from_dict({"/": root, **{f"/{k}": v for k, v in nodes.items()}})


def _check_name(name: str) -> None:
    if not name or "/" in name:
        raise ValueError(f"invalid group name {name!r} (non-empty, no '/')")


def _sources(nodes: Mapping[str, xr.Dataset]) -> str:
    lines = []
    for path, ds in nodes.items():
        source = ds.attrs.get("source")
        if source is not None:
            text = "\n".join(map(str, source)) if isinstance(source, (list, tuple)) else str(source)
            lines.append(f"{path}: {text}")
    return "\n".join(lines)


def _alignment(parts: Mapping[str, xr.Dataset], dt: float | None) -> xr.Dataset:
    names = list(parts)
    steps = {name: _steps(ds) for name, ds in parts.items()}
    union = np.unique(np.concatenate([*steps.values(), np.empty(0, np.int64)])).astype(np.int64)
    present = np.zeros((union.size, len(names)), dtype=bool)
    for k, name in enumerate(names):
        present[:, k] = np.isin(union, steps[name])
    complete = present.all(axis=1) if names else np.zeros(union.size, bool)
    coords = {"timestep": ("timestep", union), "part": ("part", np.asarray(names, dtype=str))}
    if dt is not None:
        coords["time"] = ("timestep", union * dt, {"units": "s"})
    return xr.Dataset(
        {
            "present": (("timestep", "part"), present, {"long_name": "the part has this timestep"}),
            "complete": ("timestep", complete, {"long_name": "every part has this timestep"}),
        },
        coords=coords,
    )


def at_timestep(tree: xr.DataTree, timestep: int) -> xr.DataTree:
    """The parts of a system at one timestep (parts without it are left out).

    Parameters
    ----------
    tree : xarray.DataTree
        From :func:`open_system`.
    timestep : int
        The MD step.

    Returns
    -------
    xarray.DataTree
        Particles and meshes with that frame selected (``frame`` dropped),
        contacts restricted to the contacts of that frame; the log and the
        alignment are left out.

    Examples
    --------
    >>> import granxr
    >>> parts = granxr.testing.make_trajectory(n_particles=5, n_frames=3, seed=0)
    >>> one = at_timestep(open_system(particles=parts), 1000)
    >>> int(one["particles"].timestep)
    1000
    """
    nodes = {}
    for node in tree.subtree:
        if node.is_root or node.path.startswith(("/log", "/alignment")):
            continue
        ds = node.to_dataset(inherit=False)
        dim = _frame_dim(ds)
        if dim is None:
            continue
        steps = _steps(ds)
        hits = np.nonzero(steps == timestep)[0]
        if hits.size == 0:
            continue
        if dim == "frame":
            nodes[node.path] = ds.isel(frame=int(hits[0]))
        else:
            keep = ds.timestep.values == timestep
            nodes[node.path] = ds.isel(contact=np.nonzero(keep)[0], step=hits)
    return xr.DataTree.from_dict({"/": xr.Dataset(attrs=dict(tree.attrs)), **nodes})


def to_netcdf(
    tree: xr.DataTree,
    path: str | os.PathLike,
    *,
    overwrite: bool = False,
    compression: str | None = None,
    complevel: int = 4,
    encoding: Mapping | None = None,
    progress: bool | None = None,
) -> Path:
    """Write a system tree as NetCDF-4 groups (streamed and atomic).

    Written by :func:`granxr.io.export.netcdf.write_netcdf`, the one NetCDF writer:
    the parts are streamed in blocks of frames (a lazily opened run larger than
    memory is never loaded whole), under a temporary name beside ``path`` that
    is renamed when complete, so a reader never sees half a file and a failed
    write leaves any old file untouched. Integer variables stay integers
    (``type``, ``ix`` ... are written without a ``_FillValue`` attribute; the
    ``comment`` that names the fill is kept), so ``xr.open_datatree`` gives back
    the same tree.

    Parameters
    ----------
    tree : xarray.DataTree
        From :func:`open_system` (or any DataTree).
    path : path-like
        The ``.nc`` file.
    overwrite : bool
        Replace an existing ``path`` (atomically). Default: refuse it.
    compression : {None, "zlib"}
        Compress the variables along ``frame``.
    complevel : int
        zlib level when compressing.
    encoding : mapping, optional
        Extra per-variable encoding keyed by group path
        (``{"/particles": {"x": {"dtype": "f4"}}}``).
    progress : bool, optional
        Progress bar over frames (default: the ``progress`` option).

    Returns
    -------
    pathlib.Path
        The file written.

    Raises
    ------
    FileExistsError
        ``path`` exists and ``overwrite`` is false.

    Examples
    --------
    >>> import os, tempfile, granxr, xarray as xr
    >>> tree = open_system(particles=granxr.testing.make_trajectory(n_particles=4, n_frames=2))
    >>> out = to_netcdf(tree, os.path.join(tempfile.mkdtemp(), "system.nc"))
    >>> back = xr.open_datatree(out, engine=xr.backends.NetCDF4BackendEntrypoint)
    >>> back.identical(tree)
    True
    >>> back.close()
    """
    from granxr.io.export.netcdf import write_netcdf

    return write_netcdf(
        tree, path, overwrite=overwrite, compression=compression, complevel=complevel,
        encoding=encoding, progress=progress,
    )  # fmt: skip
