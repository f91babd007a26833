"""The .gran accessor delegates to the structure, mixing, temporal and imaging functions."""

from __future__ import annotations

import pytest
import xarray as xr

from granxr.analysis import imaging, mixing, structure, temporal
from granxr.regions import Box, Plane
from granxr.testing import make_trajectory

DS = make_trajectory(n_particles=60, n_frames=3, seed=9, boundary="pp pp ff")
GRID = {"bins": 2, "range": [(0, 0.01)] * 3}

CASES = [
    ("rdf", (), {"r_max": 0.003, "bins": 5}, structure.rdf),
    ("radius_of_gyration", (), {}, structure.radius_of_gyration),
    ("center_of_mass", (), {"weights": "volume"}, structure.center_of_mass),
    ("packing_fraction", (Box([0, 0, 0], [0.005] * 3),), {}, structure.packing_fraction),
    ("density_profile", ("x",), {"bins": 4}, structure.density_profile),
    ("angle_of_repose", (), {"bins": 6}, structure.angle_of_repose),
    ("segregation_intensity", (), GRID, mixing.segregation_intensity),
    ("scale_of_segregation", (), GRID, mixing.scale_of_segregation),
    ("lacey_index", (), GRID, mixing.lacey_index),
    ("msd", (), {}, temporal.msd),
    ("kinetic_energy", (), {}, temporal.kinetic_energy),
    ("granular_temperature", (), {}, temporal.granular_temperature),
    ("flow_rate", (Plane([0, 0, 0.005], "z"),), {}, temporal.flow_rate),
    ("series", ("vz", "max"), {}, temporal.series),
    ("wall_collisions", (), {"zmin": 0.0}, temporal.wall_collisions),
    ("slice_image", (0.004, 0.006), {"resolution": 5e-4}, imaging.slice_image),
    ("voxelize", (1e-3,), {}, imaging.voxelize),
]


@pytest.mark.parametrize(("name", "args", "kwargs", "func"), CASES, ids=[c[0] for c in CASES])
def test_accessor_equals_function(name, args, kwargs, func):
    via_accessor = getattr(DS.gran, name)(*args, **kwargs)
    direct = func(DS, *args, **kwargs)
    xr.testing.assert_identical(via_accessor, direct)


def test_accessor_defaults():
    xr.testing.assert_identical(DS.gran.packing_fraction(), structure.packing_fraction(DS))
    xr.testing.assert_identical(DS.gran.density_profile(), structure.density_profile(DS, "z"))
    xr.testing.assert_identical(DS.gran.series("z"), temporal.series(DS, "z", "mean"))
