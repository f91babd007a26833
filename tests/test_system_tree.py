"""open_system / to_netcdf on the chute_wear run, and the contact join helpers."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest
import xarray as xr

import granxr
from granxr.analysis.contact_join import attach_forces, attach_particles, particle_forces
from granxr.io.system import at_timestep, open_system, to_netcdf

DATA = Path(__file__).parent / "data" / "contacts"
NETCDF4 = xr.backends.NetCDF4BackendEntrypoint  # the class: no other engine is loaded


@pytest.fixture(scope="module")
def chute():
    return open_system(
        particles=DATA / "dump.chute",
        meshes={"chute": str(DATA / "mesh_*.vtk")},
        contacts=DATA / "wallcontacts.local",
        log=DATA / "log.chute_wear",
        deck=DATA / "in.chute_wear",
        progress=False,
    )


def test_groups(chute):
    assert set(chute.groups) == {
        "/",
        "/particles",
        "/meshes",
        "/meshes/chute",
        "/contacts",
        "/log",
        "/alignment",
    }
    assert chute["particles"].sizes["frame"] == 3
    assert chute["meshes/chute"].sizes["cell"] == 1616
    assert chute["contacts"].attrs["contact_kind"] == "wall"
    assert chute["log"].sizes["run"] == 2
    # nothing at the root, so the parts inherit no coordinates
    assert not chute.to_dataset().variables


def test_alignment_marks_frames_missing_from_a_part(chute):
    al = chute["alignment"]
    assert al.timestep.values.tolist() == [5000, 50000, 100000]
    assert al.part.values.tolist() == ["particles", "meshes/chute", "contacts"]
    # the copied mesh series starts at 50000: step 5000 is in particles and contacts only
    assert al.present.sel(timestep=5000).values.tolist() == [True, False, True]
    assert al.complete.values.tolist() == [False, True, True]
    assert chute["particles"].complete.values.tolist() == [False, True, True]
    assert chute["meshes/chute"].complete.values.tolist() == [True, True]
    assert chute["contacts"].complete.values.tolist() == [False, True, True]


def test_time_from_the_log(chute):
    # timestep 1e-5 s from the log
    np.testing.assert_allclose(chute["particles"].time, [0.05, 0.5, 1.0])
    np.testing.assert_allclose(chute["meshes/chute"].time, [0.5, 1.0])
    np.testing.assert_allclose(chute["alignment"].time, [0.05, 0.5, 1.0])


def test_netcdf_round_trip_is_identical(chute, tmp_path):
    out = chute.gran.to_netcdf(tmp_path / "chute.nc")
    assert Path(out) == tmp_path / "chute.nc"
    assert [p.name for p in tmp_path.iterdir()] == ["chute.nc"]  # no temporary left
    umask = os.umask(0)
    os.umask(umask)
    assert (tmp_path / "chute.nc").stat().st_mode & 0o777 == 0o666 & ~umask
    with xr.open_datatree(tmp_path / "chute.nc", engine=NETCDF4) as back:
        assert back.identical(chute)
        assert back["particles"].type.dtype == chute["particles"].type.dtype
        # and the parts still agree on the shared steps
        assert back["alignment"].complete.values.tolist() == [False, True, True]


def test_failed_write_leaves_the_old_file(chute, tmp_path):
    target = tmp_path / "system.nc"
    target.write_bytes(b"old")
    with pytest.raises(ValueError):
        to_netcdf(
            chute, target, overwrite=True, encoding={"/particles": {"x": {"no_such_option": 1}}}
        )
    assert target.read_bytes() == b"old"
    assert os.listdir(tmp_path) == ["system.nc"]


def test_at_timestep(chute):
    one = at_timestep(chute, 100000)
    assert int(one["particles"].timestep) == 100000
    assert int(one["meshes/chute"].timestep) == 100000
    assert bool((one["contacts"].timestep == 100000).all())
    assert one["contacts"].sizes["contact"] == 263
    early = at_timestep(chute, 5000)
    assert "meshes" not in early.children
    assert chute.gran.at_timestep(100000).identical(one)


def test_datasets_and_several_contact_groups():
    parts = granxr.testing.make_trajectory(n_particles=6, n_frames=2, seed=1)
    contacts = xr.Dataset(
        {"i": ("contact", [1]), "j": ("contact", [2])},
        coords={
            "timestep": ("contact", [1000]),
            "step": ("step", [1000]),
            "frame": ("contact", [0]),
        },
    ).assign(ncontacts=("step", [1]))
    tree = open_system(particles=parts, contacts={"pairs": contacts, "walls": contacts})
    assert {"/contacts/pairs", "/contacts/walls"} <= set(tree.groups)
    assert tree["alignment"].complete.values.tolist() == [False, True]
    with pytest.raises(ValueError):
        open_system()
    with pytest.raises(ValueError, match="group name"):
        open_system(meshes={"a/b": parts})


def test_public_names():
    assert granxr.open_system is open_system


# -- join helpers -------------------------------------------------------------------


def test_wall_contacts_match_the_particle_radii(chute):
    joined = attach_particles(chute["contacts"].to_dataset(), chute["particles"].to_dataset())
    # the contact point lies on the wall: radius - distance is the overlap, >= 0
    # up to the 6 digits of the text output, and small against the radius
    overlap = joined.overlap_geometric
    assert float(overlap.min()) > -1e-6
    assert float((overlap / joined.radius_i).max()) < 0.05
    assert set(np.unique(joined.radius_i.values)) == {0.0015, 0.0025}


def test_particle_forces_sum_the_wall_contacts(chute):
    contacts = chute["contacts"].to_dataset()
    out = particle_forces(contacts, chute["particles"].to_dataset())
    total = out.contact_force.sum("particle")
    expected = contacts.force.groupby("timestep").sum()
    np.testing.assert_allclose(total.sel(frame=[1, 2]), expected.values)
    assert out.n_contacts.sum("particle").values.tolist() == [0, 227, 263]


def test_pair_join_on_a_synthetic_frame():
    parts = granxr.testing.make_trajectory(n_particles=20, n_frames=2, seed=3)
    frame = parts.isel(frame=1)
    ids = parts.particle.values
    i, j = np.array([ids[0], ids[5], ids[7]]), np.array([ids[3], ids[2], ids[9]])
    pos = np.stack([frame[c].values for c in "xyz"], axis=1)
    index = {int(p): k for k, p in enumerate(ids)}
    d = pos[[index[b] for b in j]] - pos[[index[a] for a in i]]
    contacts = xr.Dataset(
        {
            "i": ("contact", np.minimum(i, j)),
            "j": ("contact", np.maximum(i, j)),
            "distance": ("contact", np.linalg.norm(d, axis=1)),
            "force": (("contact", "spatial"), np.arange(9.0).reshape(3, 3)),
        },
        coords={"timestep": ("contact", [1000] * 3), "step": ("step", [1000])},
    )
    joined = attach_particles(contacts, parts, ("radius", "mass"))
    r = frame.radius
    np.testing.assert_allclose(joined.radius_j, r.sel(particle=contacts.j.values))
    np.testing.assert_allclose(
        joined.overlap_geometric,
        r.sel(particle=contacts.i.values).values
        + r.sel(particle=contacts.j.values).values
        - contacts.distance.values,
    )
    forces = particle_forces(contacts, parts)
    # action and reaction: the contact forces of a frame sum to zero
    np.testing.assert_allclose(forces.contact_force.isel(frame=1).sum("particle"), 0, atol=1e-12)
    assert bool(forces.contact_force.isel(frame=0).isnull().all())  # no contact data there
    # a frame that the trajectory lacks: NaN and a warning
    late = contacts.assign_coords(timestep=("contact", [99999] * 3))
    with pytest.warns(UserWarning, match="not frames of the trajectory"):
        assert bool(attach_particles(late, parts).radius_i.isnull().all())


def test_attach_forces_matches_pairs_either_way_round():
    contacts = granxr.open_contacts(DATA / "pairs.local")
    sub = contacts.isel(contact=slice(0, 200, 3))
    # the geometric pairs list the same pairs, some the other way round, plus one unknown pair
    pairs = xr.Dataset(
        {
            "i": ("contact", np.r_[sub.j.values[:10], sub.i.values[10:], 1]),
            "j": ("contact", np.r_[sub.i.values[:10], sub.j.values[10:], 2]),
        },
        coords={"timestep": ("contact", np.r_[sub.timestep.values, 5000])},
    )
    out = attach_forces(pairs, contacts)
    assert out.has_force.values.tolist() == [True] * sub.sizes["contact"] + [False]
    # forces are on the pair's i: the reversed pairs get the reaction
    sign = np.r_[-np.ones(10), np.ones(sub.sizes["contact"] - 10)][:, None]
    np.testing.assert_array_equal(out.force.values[:-1], sign * sub.force.values)
    assert bool(out.torque[:10].isnull().all()) and not bool(out.torque[10:-1].isnull().any())
    assert bool(out.force.isel(contact=-1).isnull().all())
