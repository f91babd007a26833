"""End to end with LIGGGHTS: a subset of pair/gran/local keywords, in a shuffled order.

The deck asks for ``delta force id pos``; LIGGGHTS writes them in its fixed
order (pos, id, force, delta = 13 columns), which only the deck tells apart
from the 32-column default. The overlap it writes must match the geometry of
the particle dump of the same step.
"""

from __future__ import annotations

import os
import shutil
import subprocess

import numpy as np
import pytest
import xarray as xr

import granxr
from granxr.analysis.contact_join import attach_forces, attach_particles

pytestmark = pytest.mark.liggghts

DECK = """\
atom_style	granular
atom_modify	map array
boundary	f f f
newton		off
communicate	single vel yes
units		si
region		reg block -0.01 0.01 -0.01 0.01 0. 0.04 units box
create_box	1 reg
neighbor	0.0005 bin
neigh_modify	delay 0
fix 		m1 all property/global youngsModulus peratomtype 5.e6
fix 		m2 all property/global poissonsRatio peratomtype 0.45
fix 		m3 all property/global coefficientRestitution peratomtypepair 1 0.5
fix 		m4 all property/global coefficientFriction peratomtypepair 1 0.5
pair_style gran model hertz tangential history
pair_coeff	* *
timestep	0.00001
fix		gravi all gravity 9.81 vector 0.0 0.0 -1.0
fix zw all wall/gran model hertz tangential history primitive type 1 zplane 0.0
fix xw1 all wall/gran model hertz tangential history primitive type 1 xplane -0.01
fix xw2 all wall/gran model hertz tangential history primitive type 1 xplane 0.01
fix yw1 all wall/gran model hertz tangential history primitive type 1 yplane -0.01
fix yw2 all wall/gran model hertz tangential history primitive type 1 yplane 0.01
region		bc block -0.009 0.009 -0.009 0.009 0.001 0.039 units box
fix		pts1 all particletemplate/sphere 15485863 atom_type 1 &
		density constant 2500 radius constant 0.001
fix		pts2 all particletemplate/sphere 15485867 atom_type 1 &
		density constant 2500 radius constant 0.0007
fix		pdd1 all particledistribution/discrete 32452843 2 pts1 0.5 pts2 0.5
fix		ins all insert/pack seed 32452867 distributiontemplate pdd1 insert_every once &
		overlapcheck yes all_in yes particles_in_region 400 region bc
fix		integr all nve/sphere
# keywords in a shuffled order, and a subset: LIGGGHTS writes pos id force delta
compute		pgl all pair/gran/local delta force id pos
compute		rke all erotate/sphere
thermo_style	custom step atoms ke c_rke
thermo		1000
thermo_modify	lost ignore norm no
run		1
dump		dtxt all custom 4000 post/dump.test id type x y z radius
dump		dpl all local 4000 post/pairs.local c_pgl[1] c_pgl[2] c_pgl[3] c_pgl[4] &
		c_pgl[5] c_pgl[6] c_pgl[7] c_pgl[8] c_pgl[9] c_pgl[10] c_pgl[11] c_pgl[12] c_pgl[13]
run		12000 upto
"""


def _run(folder, deck):
    (folder / "post").mkdir()
    (folder / "in.pairs").write_text(deck)
    env = dict(os.environ, OMPI_ALLOW_RUN_AS_ROOT="1", OMPI_ALLOW_RUN_AS_ROOT_CONFIRM="1")
    subprocess.run(
        [shutil.which("liggghts") or "liggghts", "-in", "in.pairs", "-log", "log.liggghts"],
        cwd=folder,
        env=env,
        check=True,
        timeout=120,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    return folder


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    return _run(tmp_path_factory.mktemp("pairs_subset"), DECK)


@pytest.fixture(scope="module")
def default_run(tmp_path_factory):
    # the same run with a compute without keywords: 25 columns
    deck = DECK.replace("pair/gran/local delta force id pos", "pair/gran/local")
    columns = " ".join(f"c_pgl[{k}]" for k in range(1, 26))
    head, _, tail = deck.partition("dump\t\tdpl all local 4000 post/pairs.local")
    tail = tail.split("\n", 2)[2]  # drop the two lines of the 13-column list
    deck = f"{head}dump\t\tdpl all local 4000 post/pairs.local {columns}\n{tail}"
    return _run(tmp_path_factory.mktemp("pairs_default"), deck)


def test_keywords_from_the_deck_decode_the_columns(run_dir):
    contacts = granxr.open_contacts(run_dir / "post" / "pairs.local", deck=run_dir / "in.pairs")
    assert set(contacts.data_vars) >= {
        "position_i",
        "position_j",
        "i",
        "j",
        "periodic",
        "force",
        "overlap",
    }
    assert "force_normal" not in contacts and "history" not in contacts
    assert contacts.step.values.tolist() == [4000, 8000, 12000]
    assert int(contacts.ncontacts[-1]) > 100  # the bed has settled by then
    assert bool((contacts.i < contacts.j).all()) and bool((contacts.overlap > 0).all())
    # the same layout when the keywords are given by hand
    by_hand = granxr.open_contacts(run_dir / "post" / "pairs.local", keywords="pos force id delta")
    xr.testing.assert_identical(by_hand, contacts)


def test_overlap_matches_the_particle_dump(run_dir):
    contacts = granxr.open_contacts(run_dir / "post" / "pairs.local", deck=run_dir / "in.pairs")
    particles = granxr.open_trajectory(run_dir / "post" / "dump.test")
    joined = attach_particles(contacts, particles)
    # LIGGGHTS' delta against r_i + r_j - |x_j - x_i| from the (6-digit) dump
    np.testing.assert_allclose(joined.overlap, joined.overlap_geometric, atol=5e-8)
    assert set(np.unique(joined.radius_i.values)) <= {0.001, 0.0007}


def test_log_and_system(run_dir, tmp_path):
    log = granxr.read_log(run_dir / "log.liggghts")
    assert log.step.values.tolist() == [0, 1, *range(1000, 13000, 1000)]
    assert int(log.Atoms.sel(step=12000)) == 400
    assert log.timestep.values.tolist() == [1e-5, 1e-5]
    tree = granxr.open_system(
        particles=run_dir / "post" / "dump.test",
        contacts=run_dir / "post" / "pairs.local",
        log=run_dir / "log.liggghts",
        deck=run_dir / "in.pairs",
    )
    assert tree["alignment"].complete.values.tolist() == [True, True, True]
    np.testing.assert_allclose(tree["contacts"].time, [0.04, 0.08, 0.12])
    tree.gran.to_netcdf(tmp_path / "run.nc")
    with xr.open_datatree(tmp_path / "run.nc", engine=xr.backends.NetCDF4BackendEntrypoint) as back:
        assert back.identical(tree)


def test_compute_without_keywords(default_run):
    contacts = granxr.open_contacts(
        default_run / "post" / "pairs.local", deck=default_run / "in.pairs"
    )
    assert {"torque", "history", "contact_area", "velocity_i"} <= set(contacts.data_vars)
    assert "overlap" not in contacts and "force_normal" not in contacts
    joined = attach_particles(contacts, granxr.open_trajectory(default_run / "post" / "dump.test"))
    assert set(np.unique(joined.radius_i.values)) == {0.001, 0.0007}  # unequal radii
    # torque on i = (r_i - overlap / 2) n x F_t, also on the rows that were swapped to i < j
    n, f = joined.normal.values, joined.force.values
    f_t = f - np.einsum("ij,ij->i", f, n)[:, None] * n
    lever = (joined.radius_i - joined.overlap_geometric / 2).values[:, None]
    np.testing.assert_allclose(joined.torque, lever * np.cross(n, f_t), rtol=0, atol=2e-10)


def test_geometric_pairs_are_the_liggghts_pairs(default_run):
    contacts = granxr.open_contacts(
        default_run / "post" / "pairs.local", deck=default_run / "in.pairs"
    )
    particles = granxr.open_trajectory(default_run / "post" / "dump.test")
    pairs = particles.gran.contacts(progress=False)
    # LIGGGHTS reports the pairs with r < r_i + r_j, as the cell-list search finds them
    assert pairs.sizes["contact"] == contacts.sizes["contact"]
    joined = attach_forces(pairs, contacts)
    assert bool(joined.has_force.all())
    np.testing.assert_array_equal(joined.force.values, contacts.force.values)
