"""One missing-variable error in analysis: what is missing, what the Dataset has, its file."""

from __future__ import annotations

import pickle

import pytest
import xarray as xr

from granxr import regions
from granxr.analysis import forcechains, imaging, mixing, packing, rdf, structure, temporal, walls
from granxr.errors import GranxrError, MissingVariableError
from granxr.testing import make_trajectory

DS = make_trajectory(n_particles=20, n_frames=2, seed=3)
SOURCE = "post/dump.liggghts"


def _without(*names):
    ds = DS.drop_vars(list(names))
    ds.attrs["source"] = SOURCE
    return ds


CASES = [
    ("packing_fraction", lambda: packing.packing_fraction(_without("radius")), ["radius"]),
    (
        "density_profile",
        lambda: packing.density_profile(_without("mass"), quantity="mass"),
        ["mass"],
    ),
    (
        "density_profile",
        lambda: packing.density_profile(_without("box_lo", "box_hi")),
        ["box_lo", "box_hi"],
    ),
    ("rdf", lambda: rdf.rdf(_without("box_lo", "box_hi")), ["box_lo", "box_hi"]),
    ("rdf with types", lambda: rdf.rdf(_without("type"), r_max=1e-3, types=(1, 2)), ["type"]),
    ("center_of_mass", lambda: structure.center_of_mass(_without("mass")), ["mass"]),
    (
        "radius_of_gyration",
        lambda: structure.radius_of_gyration(_without("radius"), weights="volume"),
        ["radius"],
    ),
    ("kinetic_energy", lambda: temporal.kinetic_energy(_without("mass")), ["mass"]),
    ("kinetic_energy", lambda: temporal.kinetic_energy(_without("vz")), ["vz"]),
    ("msd", lambda: temporal.msd(_without("ix"), method="images"), ["ix"]),
    (
        "flow_rate",
        lambda: temporal.flow_rate(_without("time", "timestep"), regions.Plane([0, 0, 0], "z")),
        ["timestep"],
    ),
    (
        "wall_collisions",
        lambda: temporal.wall_collisions(_without("box_lo", "box_hi")),
        ["box_lo", "box_hi"],
    ),
    ("series", lambda: temporal.series(_without("z"), "z"), ["z"]),
    ("mixing", lambda: mixing.lacey_index(_without("radius"), by="volume", bins=2), ["radius"]),
    ("mixing", lambda: mixing.lacey_index(_without("type"), bins=2), ["type"]),
    ("slice_image", lambda: imaging.slice_image(_without("radius"), 0.0, 0.0), ["radius"]),
    ("voxelize", lambda: imaging.voxelize(_without("x"), 1e-3), ["x"]),
]


@pytest.mark.parametrize(
    ("what", "call", "missing"), CASES, ids=[f"{w}-{'-'.join(m)}" for w, _, m in CASES]
)
def test_particles_analyses_name_what_is_missing_and_what_is_there(what, call, missing):
    with pytest.raises(MissingVariableError) as info:
        call()
    err = info.value
    assert isinstance(err, KeyError) and isinstance(err, ValueError)
    assert isinstance(err, GranxrError)
    assert err.missing == missing
    assert what in err.what
    assert err.path == SOURCE
    text = str(err)
    assert text.startswith(f"{SOURCE}: ")
    assert str(missing) in text
    assert "'x'" in text or missing == ["x"]  # what the Dataset has
    assert not set(missing) & set(err.available)
    assert "particle" not in err.available  # dimensions are not listed as variables


def test_contacts_and_meshes_use_the_same_error():
    contacts = xr.Dataset({"i": ("contact", [1]), "j": ("contact", [2])})
    with pytest.raises(MissingVariableError, match=r"\['force'\]"):
        forcechains.particle_stress(contacts)
    mesh = xr.Dataset({"area": ("cell", [1.0])})
    with pytest.raises(MissingVariableError, match="normal_stress_average"):
        walls.mean_pressure(mesh)
    with pytest.raises(MissingVariableError, match=r"\['mesh'\]"):
        walls.wall_force(mesh, mesh="chute")


def test_the_error_pickles_and_keeps_its_fields():
    err = MissingVariableError("demo", ["radius"], ["x"], path="a.dump", hint="or give r=")
    back = pickle.loads(pickle.dumps(err))
    assert type(back) is MissingVariableError and str(back) == str(err)
    assert (back.missing, back.available, back.path, back.hint) == (
        ["radius"],
        ["x"],
        "a.dump",
        "or give r=",
    )
    assert str(err) == (
        "a.dump: demo needs ['radius'] (missing), or give r=; the Dataset has ['x']"
    )
