"""Multisphere clumps: the per-body reader, clump-aware contacts, and Scene clumps run in
LIGGGHTS (issue 15, item 5)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

import granxr
from granxr.analysis.neighbors import body_coordination, contacts, coordination, overlaps
from granxr.errors import LocalFormatError
from granxr.testing import make_trajectory

DATA = Path(__file__).parent / "data" / "contacts" / "multisphere"
DECK = DATA / "in.multisphere_bodies"


# -- the per-body reader on real LIGGGHTS files --------------------------------------------


def test_open_bodies_reads_the_real_multisphere_dump_with_its_deck():
    ds = granxr.open_bodies(DATA / "bodies.local", deck=DECK)
    assert ds.timestep.values.tolist() == [0, 500, 1000]
    assert ds.nbodies.values.tolist() == [0, 5, 5]
    assert ds.body.values.tolist() == [1, 2, 3, 4, 5]
    assert ds.position.dims == ("frame", "body", "spatial")
    assert ds.orientation.dims == ("frame", "body", "quaternion")
    assert ds.quaternion.values.tolist() == ["w", "x", "y", "z"]
    # frame 0 has no body: all NaN; the bodies of the file, row by row, afterwards
    assert bool(ds.position.isel(frame=0).isnull().all())
    np.testing.assert_allclose(ds.position.sel(body=1, frame=1), [0.00973761, 0.0100094,
                                                                  0.00760984])
    np.testing.assert_allclose(ds.mass.isel(frame=2), 0.000141518)
    norm = np.sqrt((ds.orientation.isel(frame=slice(1, None)) ** 2).sum("quaternion"))
    np.testing.assert_allclose(norm, 1.0, atol=1e-5)
    assert ds.position.attrs["units"] == "m" and ds.mass.attrs["units"] == "kg"
    # the same bodies fall: z decreases from frame 1 to 2
    assert bool((ds.position.sel(spatial="z").diff("frame").isel(frame=-1) < 0).all())


def test_open_bodies_quaternion_only_file_matches_the_full_file():
    full = granxr.open_bodies(DATA / "bodies.local", deck=DECK)
    quat = granxr.open_bodies(DATA / "bodies_quat.local", deck=DECK)
    assert quat.attrs["body_ids"] == "row" and list(quat.data_vars) == [
        "orientation", "box_lo", "box_hi"]
    # no id column: bodies by row (the file's row order is the id order here)
    np.testing.assert_array_equal(quat.orientation.values[1:], full.orientation.values[1:])


def test_open_bodies_without_deck_names_the_unknown_compute():
    with pytest.raises(LocalFormatError, match=r"bodies\.local.*compute 'msid'.*deck="):
        granxr.open_bodies(DATA / "bodies.local")


def test_open_contacts_refusal_points_at_open_bodies():
    with pytest.raises(LocalFormatError, match="open_bodies"):
        granxr.open_contacts(DATA / "bodies.local")


def test_open_bodies_refuses_a_wrong_component():
    with pytest.raises(LocalFormatError, match=r"c_msm.*property xcm has 3 component"):
        granxr.open_bodies(DATA / "bodies.local", properties={
            "msid": "id_multisphere", "msx": "xcm", "msq": "quat", "msm": "xcm"})
    with pytest.raises(LocalFormatError, match=r"c_msq\[4\].*property xcm has 3"):
        granxr.open_bodies(DATA / "bodies.local", properties={
            "msid": "id_multisphere", "msx": "xcm", "msq": "xcm", "msm": "masstotal"})


# -- clump-aware contacts -----------------------------------------------------------------


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_body_keyword_drops_exactly_the_pairs_inside_one_body(seed):
    ds = make_trajectory(n_particles=150, n_frames=2, seed=seed)
    ds["mol"] = (ds["particle"] % 40).astype(np.int32)  # 0: no body
    every = contacts(ds)
    clump = contacts(ds, body="mol")
    mol = dict(zip(ds.particle.values.tolist(), ds.mol.values.tolist(), strict=True))
    same = np.array([mol[i] == mol[j] and mol[i] > 0 for i, j in
                     zip(every.i.values, every.j.values, strict=True)])
    assert clump.sizes["contact"] == int((~same).sum())
    assert int(clump.ncontacts.sum()) == clump.sizes["contact"]
    np.testing.assert_array_equal(clump.i.values, every.i.values[~same])
    np.testing.assert_array_equal(clump.j.values, every.j.values[~same])
    assert overlaps(ds, body="mol").sizes["contact"] == clump.sizes["contact"]
    z = coordination(ds, body="mol")
    assert z.dims == ("frame", "particle")
    assert float(z.sum()) == 2 * clump.sizes["contact"]
    # without the keyword the counts are the plain ones
    np.testing.assert_array_equal(coordination(ds).values, ds.gran.coordination().values)
    np.testing.assert_array_equal(z.values, ds.gran.coordination(body="mol").values)


def test_body_coordination_counts_distinct_neighbouring_bodies():
    # three bodies in a row along x: 1 = spheres 1, 2; 2 = spheres 3, 4; 3 = sphere 5, 6;
    # and a free sphere 7 (mol 0) touching body 3
    x = np.array([0.0, 1.0, 2.0, 3.0, 4.0, 5.0, 6.0]) * 1.9e-3
    ds = make_trajectory(n_particles=7, n_frames=1, seed=0)
    for name, v in (("x", x), ("y", 0.0 * x + 0.01), ("z", 0.0 * x + 0.01)):
        ds[name] = ds[name].copy(data=np.broadcast_to(v, ds[name].shape).copy())
    ds["radius"] = ds["radius"] * 0 + 1e-3
    ds.attrs["boundary"] = "ff ff ff"
    ds["mol"] = ("particle", np.array([1, 1, 2, 2, 3, 3, 0]))
    zb = body_coordination(ds)
    assert zb.body.values.tolist() == [1, 2, 3]
    assert zb.isel(frame=0).values.tolist() == [1, 2, 2]
    assert zb.identical(ds.gran.body_coordination())
