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
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import xarray as xr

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
    "type", "x", "y", "z", "ix", "iy", "iz", "vx", "vy", "vz",
    "fx", "fy", "fz", "omegax", "omegay", "omegaz", "radius", "mass",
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
    rad = rng.uniform(radius[0], radius[1], n_particles) if radius[0] != radius[1] else np.full(
        n_particles, float(radius[0])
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
            var = xr.Variable(("frame", "particle"), values, {"units": units, "long_name": long_name})
            var.encoding["_FillValue"] = INT_FILL
            var.attrs["comment"] = f"absent particles hold the fill value {INT_FILL}"
        else:
            values = np.where(present, values, np.nan)
            units, long_name = _FLOAT_UNITS[name]
            var = xr.Variable(("frame", "particle"), values, {"units": units, "long_name": long_name})
        data_vars[name] = var

    timestep = np.arange(n_frames, dtype=np.int64) * steps_per_frame
    coords = {
        "particle": ("particle", ids, {"cf_role": "trajectory_id", "long_name": "LIGGGHTS atom id"}),
        "frame": ("frame", np.arange(n_frames)),
        "timestep": ("frame", timestep, {"long_name": "LIGGGHTS timestep"}),
        "natoms": ("frame", present.sum(axis=1).astype(np.int64), {"long_name": "atoms in frame"}),
    }
    if dt is not None:
        coords["time"] = ("frame", timestep * dt, {"units": "s", "long_name": "simulation time"})

    box_lo = np.broadcast_to(lo, (n_frames, 3)).copy()
    box_hi = np.broadcast_to(hi, (n_frames, 3)).copy()
    data_vars["box_lo"] = xr.Variable(("frame", "spatial"), box_lo, {"units": "m", "long_name": "box lower bound"})
    data_vars["box_hi"] = xr.Variable(("frame", "spatial"), box_hi, {"units": "m", "long_name": "box upper bound"})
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
