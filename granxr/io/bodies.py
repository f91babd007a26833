"""Multisphere bodies (clumps) from per-body ``dump local`` files.

LIGGGHTS writes the state of the bodies of ``fix multisphere`` through
``compute ID group multisphere property P``, one compute per property, dumped with
``dump local``: ``c_ID[1..3]`` for 3-vectors, ``c_ID[1..4]`` for the quaternion,
``c_ID`` for scalars; one row per body. The columns only name the compute, so what
each compute is comes from the input deck (``deck=``), from ``properties=``
(``{"msx": "xcm"}``), or from granxr's own naming ``ms_<property>`` (the ids the
Scene's ``bodies`` output uses).

==================== ====================================== ==========================
property             variable                               dims
==================== ====================================== ==========================
``id_multisphere``   ``body`` coordinate                    ``body``
``xcm``              ``position``                           ``frame, body, spatial``
``vcm``              ``velocity``                           ``frame, body, spatial``
``omega``            ``omega``                              ``frame, body, spatial``
``angmom``           ``angular_momentum``                   ``frame, body, spatial``
``fcm``              ``force``                              ``frame, body, spatial``
``torquecm``         ``torque``                             ``frame, body, spatial``
``inertia``          ``inertia`` (principal moments)        ``frame, body, spatial``
``quat``             ``orientation`` (w, x, y, z)           ``frame, body, quaternion``
``masstotal``        ``mass``                               ``frame, body``
``nrigid``           ``nspheres``                           ``frame, body``
==================== ====================================== ==========================

Examples
--------
>>> import pathlib, tempfile
>>> path = pathlib.Path(tempfile.mkdtemp()) / "bodies.local"
>>> _ = path.write_text("ITEM: TIMESTEP\\n500\\nITEM: NUMBER OF ENTRIES\\n2\\n"
...     "ITEM: BOX BOUNDS ff ff ff\\n0 1\\n0 1\\n0 1\\n"
...     "ITEM: ENTRIES c_ms_id_multisphere c_ms_xcm[1] c_ms_xcm[2] c_ms_xcm[3] c_ms_masstotal\\n"
...     "2 0.5 0.5 0.1 1e-4\\n1 0.2 0.3 0.1 2e-4\\n")
>>> ds = open_bodies(path)
>>> ds.body.values.tolist(), ds.mass.values.tolist(), ds.position.dims
([1, 2], [[0.0002, 0.0001]], ('frame', 'body', 'spatial'))
"""

from __future__ import annotations

import os
import re
import warnings
from collections.abc import Mapping, Sequence

import numpy as np
import xarray as xr

from granxr.errors import DumpFormatError, LocalFormatError

__all__ = ["open_bodies", "BODY_PROPERTIES"]

# property -> (variable, components, units, long name)
BODY_PROPERTIES: dict[str, tuple[str, int, str, str]] = {
    "id_multisphere": ("body", 1, "1", "multisphere body id"),
    "xcm": ("position", 3, "m", "centre of mass of the body"),
    "vcm": ("velocity", 3, "m s-1", "velocity of the centre of mass"),
    "omega": ("omega", 3, "rad s-1", "angular velocity of the body"),
    "angmom": ("angular_momentum", 3, "kg m2 s-1", "angular momentum of the body"),
    "fcm": ("force", 3, "N", "total force on the body"),
    "torquecm": ("torque", 3, "N m", "total torque on the body"),
    "inertia": ("inertia", 3, "kg m2", "principal moments of inertia of the body"),
    "quat": ("orientation", 4, "1", "orientation quaternion of the body (w, x, y, z)"),
    "masstotal": ("mass", 1, "kg", "mass of the body"),
    "nrigid": ("nspheres", 1, "1", "number of spheres in the body"),
}
_COLUMN = re.compile(r"c_(\w+)(?:\[(\d+)\])?$")


def _deck_properties(deck: str | os.PathLike) -> dict[str, str]:
    from granxr.io._local_columns import deck_commands

    return {
        words[1]: words[5]
        for words in deck_commands(deck)
        if words[0] == "compute"
        and len(words) >= 6
        and words[3] == "multisphere"
        and words[4] == "property"
    }


def _column_map(path, columns, props: Mapping[str, str]) -> dict[str, list[tuple[int, int]]]:
    """``{property: [(file column, component), ...]}`` for the columns of one file."""
    out: dict[str, list[tuple[int, int]]] = {}
    for k, name in enumerate(columns):
        m = _COLUMN.match(name)
        if m is None:
            raise LocalFormatError(
                f"column {name!r} is not a compute column c_ID or c_ID[k]: a per-body dump "
                "has the columns of compute multisphere property ...",
                path=path,
            )
        cid, comp = m.group(1), m.group(2)
        prop = props.get(cid) or (cid[3:] if cid.startswith("ms_") else None)
        if prop not in BODY_PROPERTIES:
            known = ", ".join(f"{c}={p}" for c, p in props.items()) or "none"
            raise LocalFormatError(
                f"column {name!r}: compute {cid!r} is not a known compute multisphere property "
                f"(computes known: {known}); pass deck= (the input deck) or "
                f"properties={{{cid!r}: 'xcm'}}; properties: {', '.join(BODY_PROPERTIES)}",
                path=path,
            )
        n = BODY_PROPERTIES[prop][1]
        index = 1 if comp is None else int(comp)
        if not 1 <= index <= n or (comp is None) != (n == 1):
            raise LocalFormatError(
                f"column {name!r}: property {prop} has {n} component(s)", path=path
            )
        out.setdefault(prop, []).append((k, index - 1))
    return out


def open_bodies(
    paths: str | os.PathLike | Sequence[str | os.PathLike],
    *,
    deck: str | os.PathLike | None = None,
    properties: Mapping[str, str] | None = None,
    units: str = "si",
    source_units: str | None = None,
) -> xr.Dataset:
    """Open per-body ``dump local`` output of ``compute multisphere`` as a body Dataset.

    Parameters
    ----------
    paths : str, path-like or sequence
        One file, a glob or a list (frames put in timestep order).
    deck : path-like, optional
        The input deck: ``compute ID group multisphere property P`` lines say what the
        ``c_ID`` columns are.
    properties : mapping, optional
        ``{compute id: property}`` (``{"msx": "xcm", "msq": "quat"}``), on top of the deck.
        Compute ids ``ms_<property>`` (``ms_xcm``) need neither.
    units : {"si", "micro", "cgs", "nano"}
        Unit system of the result. The files hold the numbers of the run's own
        ``units`` style, found as for particles and contacts
        (:func:`granxr.io.particles.source_units_near`), else SI.
    source_units : {"si", "cgs", "micro", "nano"}, optional
        The run's ``units`` style, when no log or deck beside the files says it
        (checked against them: a disagreement is a :class:`granxr.errors.UnitsError`).

    Returns
    -------
    xarray.Dataset
        Dims ``frame``, ``body`` (the ``id_multisphere`` values when written, the union
        over frames, sorted; else the row number from 0, ``attrs["body_ids"] = "row"``),
        ``spatial`` (x, y, z), ``quaternion`` (w, x, y, z). Variables from
        :data:`BODY_PROPERTIES` (``position``, ``orientation``, ``velocity``, ``mass``,
        ...), NaN where a body is not in a frame; ``timestep(frame)``,
        ``nbodies(frame)``, ``box_lo``/``box_hi(frame, spatial)``.

    Raises
    ------
    granxr.errors.LocalFormatError
        A column that is no known ``compute multisphere`` property, files whose columns
        differ, or a malformed file (naming the file, frame and line).

    Examples
    --------
    >>> import pathlib, tempfile
    >>> path = pathlib.Path(tempfile.mkdtemp()) / "quat.local"
    >>> head = "ITEM: NUMBER OF ENTRIES\\n{}\\nITEM: BOX BOUNDS ff ff ff\\n0 1\\n0 1\\n0 1\\n"
    >>> cols = "ITEM: ENTRIES c_msq[1] c_msq[2] c_msq[3] c_msq[4]\\n"
    >>> _ = path.write_text("ITEM: TIMESTEP\\n0\\n" + head.format(0) + cols
    ...     + "ITEM: TIMESTEP\\n500\\n" + head.format(1) + cols + "1 0 0 0\\n")
    >>> ds = open_bodies(path, properties={"msq": "quat"})
    >>> ds.attrs["body_ids"], ds.orientation.sel(body=0).values.tolist()
    ('row', [[nan, nan, nan, nan], [1.0, 0.0, 0.0, 0.0]])
    """
    from granxr.io.dump.index import read_local
    from granxr.io.particles import check_options, in_run_units
    from granxr.io.paths import expand

    check_options(units, "id", source_units)
    files = expand(paths, what="body file").files
    props = dict(_deck_properties(deck)) if deck is not None else {}
    props.update(properties or {})
    frames = []
    layout = None
    for path in files:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            try:
                file_frames = read_local(path)
            except LocalFormatError:
                raise
            except DumpFormatError as err:
                raise LocalFormatError(
                    err.message, path=err.path, frame=err.frame, line=err.line
                ) from err
        for w in caught:
            warnings.warn(w.message, w.category, stacklevel=2)
        for frame in file_frames:
            cols = list(frame.columns)
            if layout is None:
                layout = (cols, _column_map(path, cols, props))
            elif cols != layout[0]:
                raise LocalFormatError(
                    f"columns {' '.join(cols)} differ from those of {files[0]} "
                    f"({' '.join(layout[0])})",
                    path=path,
                )
            frames.append(frame)
    if layout is None:
        raise LocalFormatError("no complete frame", path=files[0])
    frames.sort(key=lambda f: int(f.timestep))
    cols, colmap = layout
    return in_run_units(_build(frames, colmap, files), files, source_units, units)


def _build(frames, colmap, files) -> xr.Dataset:
    n_frames = len(frames)
    values = [np.asarray(f.values, dtype=np.float64).reshape(-1, len(f.columns)) for f in frames]
    if "id_multisphere" in colmap:
        k = colmap["id_multisphere"][0][0]
        ids = [v[:, k].astype(np.int64) for v in values]
        body = np.unique(np.concatenate(ids)) if ids else np.zeros(0, np.int64)
        rows = [np.searchsorted(body, i) for i in ids]
        body_attr = "id_multisphere"
    else:
        n = max((v.shape[0] for v in values), default=0)
        body = np.arange(n, dtype=np.int64)
        rows = [np.arange(v.shape[0]) for v in values]
        body_attr = "row"
    data_vars = {}
    for prop, where in colmap.items():
        if prop == "id_multisphere":
            continue
        name, n, units, long_name = BODY_PROPERTIES[prop]
        arr = np.full((n_frames, body.size, n), np.nan)
        for f, (v, r) in enumerate(zip(values, rows, strict=True)):
            for col, comp in where:
                arr[f, r, comp] = v[:, col]
        if n == 1:
            var = xr.Variable(("frame", "body"), arr[..., 0])
        else:
            var = xr.Variable(("frame", "body", "spatial" if n == 3 else "quaternion"), arr)
        var.attrs.update(units=units, long_name=long_name)
        data_vars[name] = var
    coords = {
        "frame": np.arange(n_frames),
        "body": ("body", body, {"long_name": "multisphere body id", "cf_role": "trajectory_id"}),
        "timestep": ("frame", np.array([int(f.timestep) for f in frames], dtype=np.int64)),
        "nbodies": ("frame", np.array([v.shape[0] for v in values], dtype=np.int64)),
        "spatial": ["x", "y", "z"],
        "quaternion": ["w", "x", "y", "z"],
    }
    box_lo = np.array([np.asarray(f.box_lo, float) for f in frames]).reshape(n_frames, 3)
    box_hi = np.array([np.asarray(f.box_hi, float) for f in frames]).reshape(n_frames, 3)
    data_vars["box_lo"] = xr.Variable(("frame", "spatial"), box_lo, {"units": "m"})
    data_vars["box_hi"] = xr.Variable(("frame", "spatial"), box_hi, {"units": "m"})
    ds = xr.Dataset(data_vars, coords=coords)
    ds.attrs.update(
        source=" ".join(os.fspath(p) for p in files),
        format="liggghts-local-multisphere",
        body_ids=body_attr,
        units_system="si",
    )
    return ds
