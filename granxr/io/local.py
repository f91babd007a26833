"""Contacts from ``dump local`` and ``dump local/gran/vtk`` files.

LIGGGHTS writes contact data of ``compute pair/gran/local`` (particle-particle)
and ``compute wall/gran/local`` (particle-mesh) as ``dump local`` text whose
columns are only named ``c_ID[k]``: the meaning of column ``k`` follows from
the keywords of the compute, in a **fixed order whatever the keyword order**:

==================== ==== ================================== ==============================
keyword              cols pair/gran/local                    wall/gran/local
==================== ==== ================================== ==============================
``pos``              6    ``position_i``, ``position_j``     ``contact_point``, ``position_i``
``vel``              6    ``velocity_i``, ``velocity_j``     ``velocity_wall``, ``velocity_i``
``id``               3    ``i``, ``j``, ``periodic``         ``wall``, ``triangle``, ``i``
``force``            3    ``force``                          ``force``
``force_normal``     3    ``force_normal``                   ``force_normal``
``force_tangential`` 3    ``force_tangential``               ``force_tangential``
``torque``           3    ``torque``                         ``torque``
``history``          H    ``history`` (3: tangential hist.)  ``history``
``contactArea``      1    ``contact_area``                   ``contact_area``
``delta``            1    ``overlap``                        ``overlap``
``heatFlux``         1    ``heat_flux``                      ``heat_flux``
==================== ==== ================================== ==============================

A compute without keywords writes ``pos vel id force torque history
contactArea`` (:data:`DEFAULT_KEYWORDS`); ``force_normal``,
``force_tangential``, ``delta`` and ``heatFlux`` only when asked for.

:func:`open_contacts` turns them into the contacts Dataset (one row per
contact per frame, dimension ``contact``).
"""

from __future__ import annotations

import os
import re
import warnings
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
import xarray as xr

from granxr.errors import DumpFormatError, LocalFormatError
from granxr.io import _local_columns as lc
from granxr.io._local_columns import ALL_KEYWORDS, DEFAULT_KEYWORDS, contact_layout
from granxr.options import progress_enabled

__all__ = ["open_contacts", "contact_layout", "ALL_KEYWORDS", "DEFAULT_KEYWORDS"]

_INT_VARS = ("i", "j", "wall", "triangle", "periodic", "index")

_ATTRS = {
    "i": ("1", "id of the first particle (i < j for pairs)"),
    "j": ("1", "id of the second particle"),
    "wall": ("1", "mesh index (order in fix wall/gran ... meshes)"),
    "triangle": ("1", "triangle id in the mesh"),
    "periodic": ("1", "1 if the contact crosses a periodic boundary"),
    "position_i": ("m", "centre of particle i"),
    "position_j": ("m", "centre of particle j"),
    "contact_point": ("m", "contact point on the wall"),
    "velocity_i": ("m s-1", "velocity of particle i"),
    "velocity_j": ("m s-1", "velocity of particle j"),
    "velocity_wall": ("m s-1", "wall velocity at the contact"),
    "force": ("N", "contact force on particle i"),
    "force_normal": ("N", "normal contact force on particle i"),
    "force_tangential": ("N", "tangential contact force on particle i"),
    "torque": ("N m", "contact torque on particle i"),
    # no units: what the values are depends on the contact models (a tangential history
    # is the spring's elongation, a length), so a conversion names it instead of guessing
    "history": ("", "contact history values (tangential spring for tangential history)"),
    "contact_area": ("m2", "contact area"),
    "overlap": ("m", "overlap (delta); > 0 means touching"),
    "heat_flux": ("W", "conductive heat flux of the contact"),
    "distance": ("m", "centre-centre distance (particle centre to contact point for walls)"),
    "normal": ("1", "unit vector from particle i towards j (towards the wall contact point)"),
}


# -- the text files ---------------------------------------------------------------


@dataclass
class _Frame:
    path: str
    index: int  # frame number within its file
    timestep: int
    columns: list[str]
    values: np.ndarray  # (n_entries, n_columns) float64
    box_lo: np.ndarray = field(default_factory=lambda: np.full(3, np.nan))
    box_hi: np.ndarray = field(default_factory=lambda: np.full(3, np.nan))


def _read_local_text(path: str) -> list[_Frame]:
    """Frames of a ``dump local`` text file, through the shared dump-local parser."""
    from granxr.io.dump.index import read_local

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            frames = read_local(path)
        except LocalFormatError:
            raise
        except DumpFormatError as err:  # same place, the contact-file error type
            raise LocalFormatError(
                err.message, path=err.path, frame=err.frame, line=err.line
            ) from err
    if not frames:
        reasons = "; ".join(str(w.message) for w in caught)
        raise LocalFormatError(f"no complete frame ({reasons or 'no frame'})", path=path)
    for w in caught:  # e.g. a truncated last frame, left out
        warnings.warn(w.message, w.category, stacklevel=3)
    return [
        _Frame(
            path=path,
            index=k,
            timestep=int(frame.timestep),
            columns=list(frame.columns),
            values=np.asarray(frame.values, dtype=np.float64),
            box_lo=np.asarray(frame.box_lo, dtype=float),
            box_hi=np.asarray(frame.box_hi, dtype=float),
        )
        for k, frame in enumerate(frames)
    ]


# -- decoding ---------------------------------------------------------------------


def _decode_columns(
    frame: _Frame, layout: list[tuple[str, str | None]], *, prefix_ok: bool
) -> dict[str, tuple[str | None, np.ndarray]]:
    """Map the file's columns to (variable, component) through the compute layout."""
    out = {}
    for k, name in enumerate(frame.columns):
        m = re.match(r"c_\w+\[(\d+)\]$", name)
        if m:
            idx = int(m.group(1)) - 1
            if idx >= len(layout):
                raise LocalFormatError(
                    f"column {name} is past the {len(layout)} columns of the compute layout",
                    path=frame.path,
                    frame=frame.index,
                )
            var, comp = layout[idx]
            out[(var, comp)] = frame.values[:, k]
        elif prefix_ok:
            out[(name, None)] = frame.values[:, k]
    return out


def _assemble(parts: dict, n: int) -> dict[str, np.ndarray]:
    """Group component columns into (n,) or (n, 3)/(n, H) arrays."""
    by_var: dict[str, dict] = {}
    for (var, comp), column in parts.items():
        by_var.setdefault(var, {})[comp] = column
    out = {}
    for var, comps in by_var.items():
        if list(comps) == [None]:
            out[var] = comps[None]
        elif set(comps) <= set(lc.VEC):
            out[var] = np.stack([comps.get(c, np.full(n, np.nan)) for c in lc.VEC], axis=1)
        else:
            out[var] = np.stack([comps[c] for c in sorted(comps)], axis=1)
    return out


def _frame_arrays(frame: _Frame, kind: str, keywords: Sequence[str]) -> dict[str, np.ndarray]:
    layout = lc.layout_for_columns(frame.columns, kind, keywords)
    parts = _decode_columns(frame, layout, prefix_ok=True)
    return _assemble(parts, frame.values.shape[0])


def _vtk_frame_arrays(path: str, kind: str) -> tuple[int, dict]:
    """Arrays of one ``dump local/gran/vtk`` file (LINES cells, CELL_DATA per contact)."""
    from granxr.errors import VTKFormatError
    from granxr.io.vtk.generic import read_vtk

    data = read_vtk(path)
    if data.kind == "multiblock":
        wanted = "local_gran_wgl" if kind == "wall" else "local_gran_pgl"
        blocks = [b for b in data.blocks if b.name.startswith("local_gran")]
        chosen = [b for b in blocks if b.name == wanted] or blocks[:1]
        if not chosen or chosen[0].data is None:
            return 0, {}
        data = chosen[0].data
    if data.kind != "polydata":
        raise VTKFormatError(f"expected contact LINES in POLYDATA, found {data.kind}", path=path)
    cd = data.cell_data
    n = len(next(iter(cd.values()))) if cd else 0
    out: dict[str, np.ndarray] = {}
    if n:
        conn, off = data.connectivity, data.offsets
        lines = data.cell_types == 3 if data.cell_types.size else np.ones(n, bool)
        starts = off[:-1][lines][:n]
        if starts.size == n and data.points.shape[0]:
            first = data.points[conn[starts]].astype(np.float64)
            second = data.points[conn[starts + 1]].astype(np.float64)
            if kind == "pair":
                out["position_i"], out["position_j"] = first, second
            else:
                out["position_i"], out["contact_point"] = first, second
    rename = {
        "vel1": "velocity_i",
        "vel2": "velocity_j" if kind == "pair" else "velocity_wall",
        "delta": "overlap",
    }
    if kind == "pair":
        rename.update(id1="i", id2="j")
    else:
        rename.update(id1="wall", id2="triangle")
    for name, values in cd.items():
        out[rename.get(name, name)] = np.asarray(values, dtype=np.float64)
    if kind == "wall" and "i" not in out:
        out["i"] = np.full(n, np.nan)  # LIGGGHTS does not write the particle id here
    return n, out


# -- public -----------------------------------------------------------------------


def _expand(paths) -> list[str]:
    from granxr.io.paths import expand  # the one expander (and sort rule)

    return expand(paths, what="contact file").files


def _is_vtk(path: str) -> bool:
    from granxr.io.vtk.model import sniff_vtk  # content, not extension

    return sniff_vtk(path) is not None


def open_contacts(
    paths: str | os.PathLike | Sequence[str | os.PathLike],
    *,
    deck: str | os.PathLike | None = None,
    keywords: Sequence[str] | str | None = None,
    kind: str | None = None,
    sort: bool = True,
    units: str = "si",
    source_units: str | None = None,
    progress: bool | None = None,
) -> xr.Dataset:
    """Open contact output (``dump local`` text or ``dump local/gran/vtk``) as a Dataset.

    Parameters
    ----------
    paths : str, path-like or sequence
        One file, a glob (``"post/pairs_*.vtk"``) or a list. Frames of all
        files are put in timestep order; frames of the same timestep
        (per-processor files written with ``%``) are merged into one.
    deck : path-like, optional
        The input deck: the keywords of the ``compute pair/gran/local`` or
        ``wall/gran/local`` that wrote the file are read from it (found by the
        ``c_ID[k]`` column names or by the ``dump`` command's file name).
    keywords : str or sequence of str, optional
        The compute keywords, when there is no deck (``"pos id force"``; order
        does not matter). Without deck and keywords the layout is guessed from
        the number of ``c_X[k]`` columns: 18 → ``wall/gran/local pos vel id
        force``; 22 to 28 → a compute without keywords (:data:`DEFAULT_KEYWORDS`,
        22 + history columns); otherwise every keyword but ``heatFlux``
        (29 + history columns: 32 with ``tangential history``).
    kind : {"pair", "wall"}, optional
        Particle-particle or particle-wall contacts. Default: from the deck,
        else from the guess above (``"pair"`` unless the file has exactly 18
        columns).
    sort : bool
        Sort the contacts of each frame by ``(i, j)`` (walls: ``(i, wall,
        triangle)``). LIGGGHTS writes them in memory order.
    units : {"si", "micro", "cgs", "nano"}
        Unit system of the result. The files hold the numbers of the run's own
        ``units`` style (``units cgs``: cm, dyn): it is found in the run's log (or
        ``in.*`` deck) beside the files or one folder up, as for particles
        (:func:`granxr.io.particles.source_units_near`), else SI, and said in
        ``attrs["source_units"]`` and ``attrs["source_units_from"]``.
    source_units : {"si", "cgs", "micro", "nano"}, optional
        The run's ``units`` style, when no log or deck beside the files says it
        (checked against them: a disagreement is a :class:`granxr.errors.UnitsError`).
    progress : bool, optional
        Progress bar over the files (default: the global option).

    Returns
    -------
    xarray.Dataset
        Dimension ``contact`` (one row per contact per frame) with coordinates
        ``frame(contact)`` (0-based frame index over all files) and
        ``timestep(contact)``; ids ``i``, ``j`` (or ``wall``, ``triangle``)
        as int64, each pair once with ``i < j`` (rows written the other way are
        swapped: positions and velocities exchanged, forces negated, torque
        moved to the other particle's lever arm, history negated);
        ``distance``, ``normal(contact, spatial)`` (unit vector i → j, or
        particle → wall contact point) when positions were written;
        ``overlap`` (the ``delta`` keyword), ``force``, ``force_normal``,
        ``force_tangential``, ``torque`` (on particle ``i``), ``contact_area``,
        ``periodic``, ``history(contact, history)``, ``position_*``,
        ``velocity_*``. Frame summaries on dimension ``step`` (the timestep of
        each frame, empty frames included): ``ncontacts(step)``, and
        ``box_lo``/``box_hi(step, spatial)`` for text files.

    Raises
    ------
    granxr.errors.LocalFormatError
        Malformed files, naming file, frame and line.
    granxr.errors.UnitsError
        ``source_units`` differs from the run's log (or deck), or the run's style is one
        granxr does not read.

    Examples
    --------
    >>> import tempfile, pathlib
    >>> row = "0 0 0 0.0049 0 0 " + "0 " * 6 + "8 3 0 " + "-1 0 0 " * 2 + "0 0 0 " * 3
    >>> text = ("ITEM: TIMESTEP\\n5000\\nITEM: NUMBER OF ENTRIES\\n1\\n"
    ...         "ITEM: BOX BOUNDS ff ff ff\\n0 1\\n0 1\\n0 1\\nITEM: ENTRIES "
    ...         + " ".join(f"c_pgl[{k}]" for k in range(1, 33))
    ...         + "\\n" + row + "1e-6 0.0001\\n")
    >>> path = pathlib.Path(tempfile.mkdtemp()) / "pairs.local"
    >>> _ = path.write_text(text)
    >>> ds = open_contacts(path)
    >>> int(ds.i[0]), int(ds.j[0]), float(ds.force[0, 0])  # seen from particle 3
    (3, 8, 1.0)
    >>> float(ds.normal[0, 0]), float(ds.distance[0])  # from 3 towards 8
    (-1.0, 0.0049)
    """
    files = list(dict.fromkeys(_expand(paths)))  # a file given twice is read once
    empty = [f for f in files if os.path.getsize(f) == 0]
    if empty and len(empty) < len(files):
        # e.g. `dump local ... pairs.%.local`: a rank with nothing to write leaves an empty file
        warnings.warn(f"empty file(s) skipped: {empty}", UserWarning, stacklevel=2)
        files = [f for f in files if f not in empty]
    from granxr.io.sniff import CONTACTS, check_opener

    if os.path.getsize(files[0]):
        check_opener(files[0], CONTACTS)  # a particle dump is not read as "contacts"
    if kind is not None and kind not in ("pair", "wall"):
        raise ValueError(f"kind must be 'pair' or 'wall', not {kind!r}")
    from granxr.io.particles import check_options, in_run_units

    check_options(units, "id", source_units)
    show = progress_enabled(progress) and len(files) > 1
    iterator = files
    if show:
        from granxr.options import progress_bar as tqdm

        iterator = tqdm(files, desc="contacts", unit="file")

    user_keywords = keywords.split() if isinstance(keywords, str) else keywords
    records = []  # (timestep, file, frame-in-file, arrays, box_lo, box_hi, n, kind)
    for path in iterator:
        if _is_vtk(path):
            comp = lc.compute_for_file(deck, path, None) if deck is not None else None
            k = kind or (comp.kind if comp else "pair")
            n, arrays = _vtk_frame_arrays(path, k)
            from granxr.io.vtk.particles import step_from_name

            step = step_from_name(path)
            if step is None:
                raise LocalFormatError("no timestep in the VTK file name", path=path)
            records.append((step, path, 0, arrays, None, None, n, k))
            continue
        frames = _read_local_text(path)
        columns = frames[0].columns
        k, kw = kind, user_keywords
        comp = lc.compute_for_file(deck, path, columns) if deck is not None else None
        if comp is not None:
            k = k or comp.kind
            kw = kw if kw is not None else (comp.keywords or DEFAULT_KEYWORDS)
        guessed = kw is None
        if guessed:
            k, kw = lc.guess_keywords(columns, k)
        k = k or "pair"
        lc.check_contact_columns(path, columns, kind=k, keywords=kw, guessed=guessed)
        for frame in frames:
            records.append(
                (
                    frame.timestep,
                    path,
                    frame.index,
                    _frame_arrays(frame, k, kw),
                    frame.box_lo,
                    frame.box_hi,
                    frame.values.shape[0],
                    k,
                )
            )
    # the numbers of the run's own units: labelled so, then expressed in `units`
    return in_run_units(_build_dataset(records, files, sort=sort), files, source_units, units)


def _build_dataset(records, files, *, sort: bool) -> xr.Dataset:
    kinds = {r[7] for r in records}
    if len(kinds) > 1:
        raise ValueError(f"files mix pair and wall contacts: {files}")
    kind = kinds.pop() if kinds else "pair"
    records = sorted(records, key=lambda r: (r[0], r[1], r[2]))
    # one frame per timestep: per-processor files (``%``) of one step are merged
    steps = np.unique(np.asarray([r[0] for r in records], dtype=np.int64))
    names: list[str] = []
    for r in records:
        names += [n for n in r[3] if n not in names]
    wall = kind == "wall" or ("wall" in names and "j" not in names)

    columns: dict[str, list[np.ndarray]] = {n: [] for n in names}
    frame_of, step_of, box_of = [], [], []
    for r in records:
        arrays, n = r[3], r[6]
        for name in names:
            if name in arrays:
                columns[name].append(arrays[name])
            else:
                like = next(v for rr in records for k2, v in rr[3].items() if k2 == name)
                columns[name].append(np.full((n, *like.shape[1:]), np.nan))
        frame_of.append(np.full(n, np.searchsorted(steps, r[0]), dtype=np.int64))
        step_of.append(np.full(n, r[0], dtype=np.int64))
        length = np.full(3, np.nan) if r[4] is None else np.asarray(r[5]) - np.asarray(r[4])
        box_of.append(np.broadcast_to(length, (n, 3)))
    data = {n: np.concatenate(v) if v else np.empty(0) for n, v in columns.items()}
    frame = np.concatenate(frame_of) if frame_of else np.empty(0, np.int64)
    timestep = np.concatenate(step_of) if step_of else np.empty(0, np.int64)

    box_length = np.concatenate(box_of) if box_of else np.empty((0, 3))
    _derive_geometry(data, wall, box_length)
    if not wall and "i" in data and "j" in data:
        _swap_to_i_less_j(data)

    order = np.arange(frame.size)
    key_names = ["i", "wall", "triangle"] if wall else ["i", "j"]
    keys = [data[k] for k in key_names if k in data]
    if sort and keys:
        order = np.lexsort([*reversed(keys), frame])
    if not wall and "i" in data and "j" in data:
        order = _drop_duplicate_pairs(order, frame, data["i"], data["j"])

    ds_vars = {}
    for name, values in data.items():
        values = values[order]
        if name in _INT_VARS:
            if np.isnan(values).any():
                values = values  # ids not written (wall VTK): left as float NaN
            else:
                values = np.rint(values).astype(np.int64)
        dims = ("contact",)
        if values.ndim == 2:
            dims = ("contact", "history_component" if name == "history" else "spatial")
        units, long_name = _ATTRS.get(name, ("", name))
        attrs = {"long_name": long_name}
        if units:
            attrs["units"] = units
        ds_vars[name] = (dims, values, attrs)

    coords = {
        "frame": ("contact", frame[order]),
        "timestep": ("contact", timestep[order]),
        "step": ("step", steps),
        "spatial": ("spatial", np.asarray(lc.VEC)),
    }
    counts = np.bincount(frame[order], minlength=steps.size).astype(np.int64)
    ds_vars["ncontacts"] = ("step", counts, {"long_name": "contacts per frame"})
    if any(r[4] is not None for r in records):
        first: dict[int, tuple] = {}  # the box of the first file of each step
        for r in records:
            first.setdefault(r[0], r)
        nan3 = np.full(3, np.nan)
        lo = np.stack([nan3 if first[t][4] is None else first[t][4] for t in steps])
        hi = np.stack([nan3 if first[t][5] is None else first[t][5] for t in steps])
        ds_vars["box_lo"] = (("step", "spatial"), lo, {"units": "m"})
        ds_vars["box_hi"] = (("step", "spatial"), hi, {"units": "m"})
    ds = xr.Dataset(ds_vars, coords=coords)
    ds.attrs.update(
        source=[str(p) for p in files] if len(files) > 1 else str(files[0]),
        format="liggghts-local",
        contact_kind="wall" if wall else "pair",
    )
    if isinstance(ds.attrs["source"], list):
        ds.attrs["source"] = "\n".join(ds.attrs["source"])  # NetCDF-friendly
    return ds


def _swap_to_i_less_j(data: dict[str, np.ndarray]) -> None:
    """Rewrite rows with i > j as seen from the other particle (in place).

    Runs after :func:`_derive_geometry`, so ``normal`` and ``distance`` are
    still those of the row as written (from the writer's i towards j).
    """
    swap = data["i"] > data["j"]
    if not swap.any():
        return
    data["i"][swap], data["j"][swap] = data["j"][swap], data["i"][swap].copy()
    for a, b in (("position_i", "position_j"), ("velocity_i", "velocity_j")):
        if a in data and b in data:
            data[a][swap], data[b][swap] = data[b][swap], data[a][swap].copy()
    if "torque" in data:
        data["torque"][swap] = _other_torque(data, swap)
    for name in ("force", "force_normal", "force_tangential", "history", "normal"):
        if name in data:
            data[name][swap] = -data[name][swap]


def _other_torque(data: dict[str, np.ndarray], rows: np.ndarray) -> np.ndarray:
    """Torque on the writer's j, from the torque on its i.

    torque_i = c_i n x F_t with the lever c_i = r_i - delta/2, and c_i + c_j is
    the centre distance, so torque_j = torque_i * c_j / c_i (same direction).
    Without the geometry the torque of the other particle is unknown: NaN.
    """
    torque = data["torque"][rows]
    if "normal" not in data or not ("force_tangential" in data or "force" in data):
        return np.full_like(torque, np.nan)
    n, dist = data["normal"][rows], data["distance"][rows]
    if "force_tangential" in data:
        f_t = data["force_tangential"][rows]
    else:
        f = data["force"][rows]
        f_t = f - np.einsum("ij,ij->i", f, n)[:, None] * n
    with np.errstate(invalid="ignore", divide="ignore"):
        arm = np.cross(n, f_t)
        c_i = np.einsum("ij,ij->i", torque, arm) / np.einsum("ij,ij->i", arm, arm)
        scale = np.where(np.isfinite(c_i) & (c_i != 0), (dist - c_i) / c_i, 1.0)
    return torque * scale[:, None]


def _derive_geometry(data: dict[str, np.ndarray], wall: bool, box_length: np.ndarray) -> None:
    other = "contact_point" if wall else "position_j"
    if "position_i" not in data or other not in data:
        return
    d = data[other] - data["position_i"]
    if "periodic" in data:
        # LIGGGHTS remaps both centres into the box: a pair across a periodic face
        # needs the minimum image (a real contact is far shorter than half the box)
        across = (data["periodic"] == 1)[:, None] & np.isfinite(box_length) & (box_length > 0)
        with np.errstate(invalid="ignore", divide="ignore"):
            shift = np.where(across, box_length * np.round(d / box_length), 0.0)
        d = d - shift
    dist = np.linalg.norm(d, axis=1)
    with np.errstate(invalid="ignore", divide="ignore"):
        data["normal"] = d / dist[:, None]
    data["distance"] = dist


def _drop_duplicate_pairs(order, frame, i, j) -> np.ndarray:
    key = np.stack([frame[order], i[order], j[order]], axis=1)
    _, first = np.unique(key, axis=0, return_index=True)
    if first.size != order.size:
        warnings.warn(
            f"{order.size - first.size} contact rows repeat a pair of the same frame "
            "(ghost pairs under MPI?); the first is kept",
            UserWarning,
            stacklevel=4,
        )
        return order[np.sort(first)]
    return order
