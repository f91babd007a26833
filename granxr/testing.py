"""Seeded synthetic trajectories for tests, notebooks and benchmarks.

Everything here is deterministic for a given ``seed``. The Datasets follow the
particles data model (dims ``frame``, ``particle``; NaN / integer fill for
absent particles; ``box_lo``/``box_hi``; CF attributes) so analysis code can be
tested without any file.

Examples
--------
>>> from granxr.testing import make_trajectory
>>> ds = make_trajectory(n_particles=50, n_frames=3, seed=1, insert_over_time=True)
>>> [int(n) for n in ds.natoms]
[17, 33, 50]

Writers of synthetic LIGGGHTS files (:func:`write_dump`, :func:`write_dump_per_frame`,
:func:`write_dump_per_proc`, :func:`write_bin_dump`, :func:`write_local_dump`)
turn such a Dataset into the files LIGGGHTS would write, quirks included
(unsorted rows whose order changes, trailing spaces, ``ITEM: LABEL``,
``.gz``/``.bz2``, triclinic and periodic boxes, any column set).
:func:`cubic_lattice` builds sc/bcc/fcc packings and :func:`hcp_lattice` hcp ones, whose
structure is known exactly (packing fraction, RDF peaks, coordination) for known-answer checks.
"""

from __future__ import annotations

import os
from collections.abc import Sequence

import numpy as np
import xarray as xr

# known-answer lattices (public here)
from granxr._lattices import cubic_lattice, hcp_lattice  # noqa: F401

# CF/NetCDF default fill for 32-bit integers: marks absent particles in int variables.
INT_FILL = -2147483647

_FLOAT_UNITS = {
    "x": ("m", "position x"),
    "y": ("m", "position y"),
    "z": ("m", "position z"),
    "vx": ("m s-1", "velocity x"),
    "vy": ("m s-1", "velocity y"),
    "vz": ("m s-1", "velocity z"),
    "fx": ("N", "force x"),
    "fy": ("N", "force y"),
    "fz": ("N", "force z"),
    "omegax": ("rad s-1", "angular velocity x"),
    "omegay": ("rad s-1", "angular velocity y"),
    "omegaz": ("rad s-1", "angular velocity z"),
    "radius": ("m", "particle radius"),
    "mass": ("kg", "particle mass"),
}
_INT_UNITS = {
    "type": ("1", "atom type"),
    "ix": ("1", "image flag x"),
    "iy": ("1", "image flag y"),
    "iz": ("1", "image flag z"),
}
DEFAULT_COLUMNS = (
    "type",
    "x",
    "y",
    "z",
    "ix",
    "iy",
    "iz",
    "vx",
    "vy",
    "vz",
    "fx",
    "fy",
    "fz",
    "omegax",
    "omegay",
    "omegaz",
    "radius",
    "mass",
)


def make_trajectory(
    n_particles: int = 100,
    n_frames: int = 3,
    *,
    seed: int = 0,
    box: Sequence[float] = (0.0, 0.01, 0.0, 0.01, 0.0, 0.01),
    radius: tuple[float, float] = (2.5e-4, 5e-4),
    density: float = 2500.0,
    n_types: int = 2,
    columns: Sequence[str] = DEFAULT_COLUMNS,
    boundary: str = "ff ff ff",
    tilt: Sequence[float] | None = None,
    insert_over_time: bool = False,
    dt: float | None = 1e-5,
    steps_per_frame: int = 1000,
) -> xr.Dataset:
    """Make a seeded trajectory of overlapping polydisperse spheres.

    Parameters
    ----------
    n_particles : int
        Number of particle ids (1..n_particles).
    n_frames : int
        Number of frames.
    seed : int
        Seed of the random generator; the same seed gives the same Dataset.
    box : sequence of 6 floats
        ``xlo, xhi, ylo, yhi, zlo, zhi``.
    radius : (float, float)
        Radii are uniform in this range (equal values give a monodisperse set).
    density : float
        Particle density used for ``mass``.
    n_types : int
        Types are drawn from ``1..n_types``.
    columns : sequence of str
        Variables to include (subset of :data:`DEFAULT_COLUMNS`).
    boundary : str
        Boundary letters as LIGGGHTS writes them, e.g. ``"pp pp fm"``.
    tilt : sequence of 3 floats, optional
        ``xy, xz, yz`` tilt factors; makes a triclinic box with ``box_tilt``.
    insert_over_time : bool
        Particles appear in batches: frame k holds the first ``(k+1)/n_frames``
        of the ids; they are absent (NaN / fill) before.
    dt : float, optional
        Timestep size; gives a ``time`` coordinate in seconds.
    steps_per_frame : int
        Timestep increment between frames.

    Returns
    -------
    xarray.Dataset
        Particles Dataset with dims ``frame`` and ``particle``.

    Examples
    --------
    >>> ds = make_trajectory(n_particles=4, n_frames=2, seed=0, tilt=(1e-3, 0, 0))
    >>> ds.box_tilt.dims
    ('frame', 'tilt')
    """
    rng = np.random.default_rng(seed)
    lo = np.array(box[0::2], dtype=float)
    hi = np.array(box[1::2], dtype=float)
    ids = np.arange(1, n_particles + 1, dtype=np.int64)
    shape = (n_frames, n_particles)

    pos = lo + rng.random((n_particles, 3)) * (hi - lo)
    vel = rng.normal(0.0, 0.1, (n_particles, 3))
    rad = (
        rng.uniform(radius[0], radius[1], n_particles)
        if radius[0] != radius[1]
        else np.full(n_particles, float(radius[0]))
    )
    frames_pos = np.empty((n_frames, n_particles, 3))
    frames_pos[0] = pos
    step_time = (dt or 1e-5) * steps_per_frame
    for k in range(1, n_frames):
        frames_pos[k] = frames_pos[k - 1] + vel * step_time
    images = np.floor((frames_pos - lo) / (hi - lo)).astype(np.int32)
    if "p" in boundary:
        letters = boundary.split()
        for d in range(3):
            if letters[d][0] == "p":
                frames_pos[..., d] = lo[d] + np.mod(frames_pos[..., d] - lo[d], hi[d] - lo[d])
            else:
                images[..., d] = 0
    else:
        images[:] = 0

    present = np.ones(shape, dtype=bool)
    if insert_over_time:
        for k in range(n_frames):
            present[k, int(round(n_particles * (k + 1) / n_frames)) :] = False

    data: dict[str, np.ndarray] = {
        "x": frames_pos[..., 0],
        "y": frames_pos[..., 1],
        "z": frames_pos[..., 2],
        "vx": np.broadcast_to(vel[:, 0], shape).copy(),
        "vy": np.broadcast_to(vel[:, 1], shape).copy(),
        "vz": np.broadcast_to(vel[:, 2], shape).copy(),
        "fx": rng.normal(0, 1e-3, shape),
        "fy": rng.normal(0, 1e-3, shape),
        "fz": rng.normal(0, 1e-3, shape) - 9.81e-3,
        "omegax": rng.normal(0, 1.0, shape),
        "omegay": rng.normal(0, 1.0, shape),
        "omegaz": rng.normal(0, 1.0, shape),
        "radius": np.broadcast_to(rad, shape).copy(),
        "mass": np.broadcast_to(density * 4.0 / 3.0 * np.pi * rad**3, shape).copy(),
        "type": np.broadcast_to(rng.integers(1, n_types + 1, n_particles), shape).astype(np.int32),
        "ix": images[..., 0],
        "iy": images[..., 1],
        "iz": images[..., 2],
    }

    data_vars = {}
    for name in columns:
        if name not in data:
            raise ValueError(f"unknown synthetic column {name!r}; choose from {DEFAULT_COLUMNS}")
        values = np.array(data[name])
        if name in _INT_UNITS:
            values = np.where(present, values, INT_FILL).astype(np.int32)
            units, long_name = _INT_UNITS[name]
            var = xr.Variable(
                ("frame", "particle"), values, {"units": units, "long_name": long_name}
            )
            var.encoding["_FillValue"] = INT_FILL
            var.attrs["comment"] = f"absent particles hold the fill value {INT_FILL}"
        else:
            values = np.where(present, values, np.nan)
            units, long_name = _FLOAT_UNITS[name]
            var = xr.Variable(
                ("frame", "particle"), values, {"units": units, "long_name": long_name}
            )
        data_vars[name] = var

    timestep = np.arange(n_frames, dtype=np.int64) * steps_per_frame
    coords = {
        "particle": (
            "particle",
            ids,
            {"cf_role": "trajectory_id", "long_name": "LIGGGHTS atom id"},
        ),
        "frame": ("frame", np.arange(n_frames)),
        "timestep": ("frame", timestep, {"long_name": "LIGGGHTS timestep"}),
        "natoms": ("frame", present.sum(axis=1).astype(np.int64), {"long_name": "atoms in frame"}),
    }
    if dt is not None:
        coords["time"] = ("frame", timestep * dt, {"units": "s", "long_name": "simulation time"})

    box_lo = np.broadcast_to(lo, (n_frames, 3)).copy()
    box_hi = np.broadcast_to(hi, (n_frames, 3)).copy()
    data_vars["box_lo"] = xr.Variable(
        ("frame", "spatial"), box_lo, {"units": "m", "long_name": "box lower bound"}
    )
    data_vars["box_hi"] = xr.Variable(
        ("frame", "spatial"), box_hi, {"units": "m", "long_name": "box upper bound"}
    )
    coords["spatial"] = ("spatial", np.array(["x", "y", "z"]))
    if tilt is not None:
        data_vars["box_tilt"] = xr.Variable(
            ("frame", "tilt"),
            np.broadcast_to(np.asarray(tilt, float), (n_frames, 3)).copy(),
            {"units": "m", "long_name": "box tilt factors"},
        )
        coords["tilt"] = ("tilt", np.array(["xy", "xz", "yz"]))

    return xr.Dataset(
        data_vars,
        coords=coords,
        attrs={
            "source": "granxr.testing.make_trajectory",
            "format": "synthetic",
            "units_system": "si",
            "boundary": boundary,
            "Conventions": "CF-1.11",
            "featureType": "trajectory",
        },
    )


# ----------------------------------------------------------------------------
# synthetic files


def write_dump(
    ds: xr.Dataset,
    path: str | os.PathLike,
    *,
    fmt: str = "%.17g",
    shuffle: bool = False,
    seed: int = 0,
    label: str | None = None,
    columns: Sequence[str] | None = None,
) -> str:
    """Write ``ds`` as one LIGGGHTS text dump (all frames in one file).

    Parameters
    ----------
    ds : xarray.Dataset
        E.g. from :func:`make_trajectory` (extra variables become extra columns).
    path : path-like
        Output; ``.gz`` / ``.bz2`` compress.
    fmt : str
        Float format (``"%g"`` is what LIGGGHTS writes).
    shuffle : bool
        Unsorted rows whose order changes per frame (LIGGGHTS' default).
    seed : int
        Seed of the row order.
    label : str, optional
        Add an ``ITEM: LABEL`` block.
    columns : sequence of str, optional
        Column order, duplicates allowed (``["id", "type", "type", "x"]``).

    Returns
    -------
    str
        The path written.

    Examples
    --------
    >>> import tempfile, os, pathlib
    >>> ds = make_trajectory(n_particles=3, n_frames=2, seed=0)
    >>> p = write_dump(ds, os.path.join(tempfile.mkdtemp(), "d.dump.gz"), shuffle=True)
    >>> p.endswith(".gz")
    True
    """
    from granxr.io.dump.write import atomic_open, frame_rows

    path = os.fspath(path)
    with atomic_open(path, overwrite=True) as fh:
        for k in range(ds.sizes["frame"]):
            shuffle_seed = [seed, k] if shuffle else None
            for chunk in frame_rows(
                ds, k, fmt=fmt, shuffle_seed=shuffle_seed, label=label, columns=columns
            ):
                fh.write(chunk)
    return path


def write_dump_per_frame(
    ds: xr.Dataset,
    pattern: str | os.PathLike,
    *,
    pad: int = 0,
    fmt: str = "%.17g",
    shuffle: bool = False,
) -> list[str]:
    """One file per frame: ``*`` in ``pattern`` becomes the (zero-padded) timestep.

    Examples
    --------
    >>> import tempfile, os, pathlib
    >>> ds = make_trajectory(n_particles=3, n_frames=2, seed=0)
    >>> files = write_dump_per_frame(ds, os.path.join(tempfile.mkdtemp(), "dump.*.liggghts"), pad=6)
    >>> [os.path.basename(f) for f in files]
    ['dump.000000.liggghts', 'dump.001000.liggghts']
    """
    pattern = os.fspath(pattern)
    if "*" not in pattern:
        raise ValueError("pattern needs a '*' for the timestep")
    files = []
    for k in range(ds.sizes["frame"]):
        step = int(ds["timestep"].values[k])
        path = pattern.replace("*", f"{step:0{pad}d}")
        write_dump(ds.isel(frame=[k]), path, fmt=fmt, shuffle=shuffle, seed=k)
        files.append(path)
    return files


def write_dump_per_proc(
    ds: xr.Dataset,
    pattern: str | os.PathLike,
    *,
    n_procs: int = 2,
    fmt: str = "%.17g",
    empty_proc: bool = False,
) -> list[str]:
    """One file per processor and frame (``%`` -> rank, ``*`` -> timestep), as LIGGGHTS does.

    Particles go to ranks by their x position (a domain decomposition);
    ``empty_proc=True`` adds a rank that owns no atoms (it still writes N=0).

    Examples
    --------
    >>> import tempfile, os, pathlib
    >>> ds = make_trajectory(n_particles=10, n_frames=1, seed=0)
    >>> files = write_dump_per_proc(ds, os.path.join(tempfile.mkdtemp(), "dump.%.*.txt"))
    >>> [os.path.basename(f) for f in files]
    ['dump.0.0.txt', 'dump.1.0.txt']
    """
    pattern = os.fspath(pattern)
    if "%" not in pattern:
        raise ValueError("pattern needs a '%' for the processor rank")
    files = []
    lo = float(ds["box_lo"].values[0, 0])
    hi = float(ds["box_hi"].values[0, 0])
    cuts = np.linspace(lo, hi, n_procs + 1)
    ranks = n_procs + (1 if empty_proc else 0)
    for k in range(ds.sizes["frame"]):
        frame = ds.isel(frame=[k])
        x = np.asarray(frame["x"].values[0])
        step = int(frame["timestep"].values[0])
        owner = np.clip(np.searchsorted(cuts, x, side="right") - 1, 0, n_procs - 1)
        for rank in range(ranks):
            mask = (owner == rank) & ~np.isnan(x)
            part = frame.where(xr.DataArray(mask[None, :], dims=("frame", "particle")))
            for name, var in frame.data_vars.items():
                if var.dtype.kind in "iu" and var.dims == ("frame", "particle"):
                    part[name] = var.where(
                        xr.DataArray(mask[None, :], dims=("frame", "particle")), INT_FILL
                    ).astype(var.dtype)
            for name in ("box_lo", "box_hi", "box_tilt"):
                if name in frame:
                    part[name] = frame[name]
            part = part.assign_coords(natoms=("frame", [int(mask.sum())]))
            path = pattern.replace("%", str(rank)).replace("*", str(step))
            write_dump(part, path, fmt=fmt)
            files.append(path)
    return files


def write_bin_dump(
    ds: xr.Dataset, path: str | os.PathLike, *, columns: Sequence[str], n_chunks: int = 1
) -> str:
    """Write the old LAMMPS binary ``.bin`` layout (one chunk per simulated processor).

    Examples
    --------
    >>> import tempfile, os, pathlib
    >>> ds = make_trajectory(n_particles=5, n_frames=2, seed=0)
    >>> p = write_bin_dump(ds, os.path.join(tempfile.mkdtemp(), "d.bin"), columns=["id", "x"])
    >>> os.path.getsize(p)
    368
    """
    import struct

    from granxr.io.dump.write import atomic_open

    codes = {"p": 0, "f": 1, "s": 2, "m": 3}
    letters = ds.attrs.get("boundary", "pp pp pp").split()
    bnd = [codes[c] for w in letters for c in w]
    with atomic_open(path, overwrite=True, mode="wb") as fh:
        for k in range(ds.sizes["frame"]):
            frame = ds.isel(frame=k)
            if "id" in ds.data_vars:
                present = np.asarray(frame["id"].values) != INT_FILL
                ids = np.asarray(frame["id"].values)[present]
            else:
                first = next(n for n in columns if n != "id")
                values = np.asarray(frame[first].values)
                present = ~np.isnan(values) if values.dtype.kind == "f" else values != INT_FILL
                ids = np.asarray(frame["particle"].values)[present]
            table = np.empty((len(ids), len(columns)))
            for j, name in enumerate(columns):
                table[:, j] = ids if name == "id" else np.asarray(frame[name].values)[present]
            tilt = np.asarray(frame["box_tilt"].values) if "box_tilt" in ds else None
            fh.write(
                struct.pack("<qqi6i", int(frame["timestep"]), len(ids), int(tilt is not None), *bnd)
            )
            box = np.stack([frame["box_lo"].values, frame["box_hi"].values], axis=1).astype("<f8")
            fh.write(box.tobytes())
            if tilt is not None:
                fh.write(np.asarray(tilt, "<f8").tobytes())
            fh.write(struct.pack("<ii", len(columns), n_chunks))
            for part in np.array_split(table, n_chunks):
                fh.write(struct.pack("<i", part.size))
                fh.write(np.ascontiguousarray(part, "<f8").tobytes())
    return os.fspath(path)


def write_local_dump(
    path: str | os.PathLike,
    *,
    n_frames: int = 3,
    seed: int = 0,
    n_columns: int = 32,
    compute: str = "pgl",
    per_frame: int = 5,
) -> str:
    """Write a ``dump local`` file like ``compute pair/gran/local`` output (``c_pgl[1..32]``).

    Frame k has ``per_frame * k`` entries (the first frame is empty, as at step 0).
    Columns 13-14 hold particle ids (written as floats, like LIGGGHTS).

    Examples
    --------
    >>> import tempfile, os, pathlib
    >>> p = write_local_dump(os.path.join(tempfile.mkdtemp(), "pairs.local"), n_frames=2)
    >>> pathlib.Path(p).read_text().splitlines()[3]
    '0'
    """
    rng = np.random.default_rng(seed)
    names = [f"c_{compute}[{k}]" for k in range(1, n_columns + 1)]
    lines = []
    for k in range(n_frames):
        n = per_frame * k
        lines += [
            "ITEM: TIMESTEP",
            str(5000 * k),
            "ITEM: NUMBER OF ENTRIES",
            str(n),
            "ITEM: BOX BOUNDS mm mm mm",
            "-0.05 0.05",
            "-0.05 0.05",
            "0 0.15",
            "ITEM: ENTRIES " + " ".join(names) + " ",
        ]
        table = rng.normal(0.0, 1e-3, (n, n_columns))
        if n_columns >= 14:
            table[:, 12] = rng.integers(1, 500, n)
            table[:, 13] = rng.integers(500, 1000, n)
        for row in table:
            lines.append(" ".join(f"{v:g}" for v in row) + " ")
    from granxr.io.dump.write import atomic_open

    with atomic_open(path, overwrite=True) as fh:
        fh.write("\n".join(lines) + "\n")
    return os.fspath(path)
