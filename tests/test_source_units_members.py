"""Meshes, contacts and systems of a run in its own units (issue 18 item 5, last gap).

``open_mesh``, ``open_contacts`` and ``open_system`` find the run's ``units`` style as the
particle readers do (:func:`granxr.io.particles.source_units_near`): a ``units cgs`` run's
mesh coordinates, contact forces and log timestep are cm, dyn and s, a ``units micro``
run's timestep is in microseconds.
"""

from __future__ import annotations

import os
import pathlib
import shutil
import subprocess

import numpy as np
import pytest

import granxr
from granxr.errors import UnitsError, UnitsWarning
from granxr.testing import make_trajectory, write_dump

LOG_HEAD = "LIGGGHTS (Version LIGGGHTS-PUBLIC 3.8.0, compiled 2026-01-01)\n"

LOCAL = """\
ITEM: TIMESTEP
{step}
ITEM: NUMBER OF ENTRIES
1
ITEM: BOX BOUNDS ff ff ff
0 2
0 2
0 2
ITEM: ENTRIES c_p[1] c_p[2] c_p[3] c_p[4] c_p[5] c_p[6] c_p[7] c_p[8] c_p[9] c_p[10] c_p[11] \
c_p[12] c_p[13]
0 0 0 0.19 0 0 3 8 0 5 0 0 0.01
"""

STL = """\
solid floor
facet normal 0 0 1
outer loop
vertex {lo} {lo} 0
vertex {hi} {lo} 0
vertex {hi} {hi} 0
endloop
endfacet
facet normal 0 0 1
outer loop
vertex {lo} {lo} 0
vertex {hi} {hi} 0
vertex {lo} {hi} 0
endloop
endfacet
endsolid floor
"""


def _synthetic_run(folder: pathlib.Path, log_text: str | None, seed: int = 0):
    """post/ with a particle dump, a pair-contact dump local (13 columns: pos id force
    delta), an STL mesh, and, when given, a log.liggghts beside post/."""
    post = folder / "post"
    post.mkdir(parents=True)
    write_dump(make_trajectory(n_particles=4, n_frames=2, seed=seed), post / "t.dump")
    (post / "pairs.local").write_text(LOCAL.format(step=0) + LOCAL.format(step=1000))
    (post / "floor.stl").write_text(STL.format(lo=0, hi=2))
    if log_text is not None:
        (folder / "log.liggghts").write_text(LOG_HEAD + log_text)
    return post


def _contacts(post, **kwargs):
    return granxr.open_contacts(post / "pairs.local", keywords="pos id force delta", **kwargs)


@pytest.mark.parametrize("seed", [0, 1])
def test_cgs_mesh_and_contacts_are_labelled_and_converted(tmp_path, seed):
    post = _synthetic_run(tmp_path, "units cgs\ntimestep 1e-05\n", seed)
    own = granxr.open_mesh(post / "floor.stl", units="cgs")
    assert own.points.attrs["units"] == "cm" and own.area.attrs["units"] == "cm2"
    assert own.attrs["source_units"] == "cgs" and own.attrs["source_units_from"].startswith("log")
    assert own.area.values.tolist() == [2.0, 2.0]
    si = granxr.open_mesh(post / "floor.stl")
    assert si.points.attrs["units"] == "m" and si.attrs["units_system"] == "si"
    np.testing.assert_allclose(si.points.values, own.points.values * 1e-2, rtol=1e-15)
    np.testing.assert_allclose(si.area.values, [2e-4, 2e-4], rtol=1e-15)
    np.testing.assert_allclose(own.gran.to_units("si").points, si.points, rtol=1e-15)

    raw = _contacts(post, units="cgs")
    assert raw.force.attrs["units"] == "g cm s-2" and raw.overlap.attrs["units"] == "cm"
    assert raw.force.values[0].tolist() == [5.0, 0.0, 0.0] and raw.attrs["source_units"] == "cgs"
    contacts = _contacts(post)
    np.testing.assert_allclose(contacts.force.values[:, 0], [5e-5, 5e-5], rtol=1e-15)  # dyn
    np.testing.assert_allclose(contacts.overlap.values, [1e-4, 1e-4], rtol=1e-15)
    np.testing.assert_allclose(contacts.distance.values, [0.19e-2] * 2, rtol=1e-15)
    np.testing.assert_allclose(raw.gran.to_units("si").force, contacts.force, rtol=1e-15)


def test_contact_history_has_no_units_and_is_named_when_not_converted(tmp_path):
    post = _synthetic_run(tmp_path, "units cgs\n")
    text = (post / "pairs.local").read_text().replace("0 0 0 0.19 0 0 3 8 0 5 0 0 0.01", "")
    head = text.split("ITEM: ENTRIES")[0]
    columns = " ".join(f"c_p[{k}]" for k in range(1, 7))
    (post / "hist.local").write_text(f"{head}ITEM: ENTRIES {columns}\n3 8 0 0.5 0 0\n")
    with pytest.warns(UnitsWarning, match="history"):
        si = granxr.open_contacts(post / "hist.local", keywords="id history")
    assert "units" not in si.history.attrs and si.history.attrs["units_system"] == "cgs"
    assert si.history.values[0].tolist() == [0.5, 0.0, 0.0]  # as written: not guessed
    own = granxr.open_contacts(post / "hist.local", keywords="id history", units="cgs")
    assert "units_system" not in own.history.attrs and own.attrs["units_system"] == "cgs"


def test_an_si_run_is_unchanged_and_source_units_is_checked(tmp_path):
    post = _synthetic_run(tmp_path, "units si\n")
    mesh, contacts = granxr.open_mesh(post / "floor.stl"), _contacts(post)
    assert mesh.area.values.tolist() == [2.0, 2.0] and contacts.force.values[0, 0] == 5.0
    assert mesh.attrs["source_units"] == contacts.attrs["source_units"] == "si"
    with pytest.raises(UnitsError, match=r"source_units='cgs'.*log\.liggghts \(line 2\)"):
        granxr.open_mesh(post / "floor.stl", source_units="cgs")
    with pytest.raises(UnitsError, match=r"source_units='cgs'.*'units si'"):
        _contacts(post, source_units="cgs")
    with pytest.raises(ValueError, match="source_units must be"):
        granxr.open_mesh(post / "floor.stl", source_units="lj")
    with pytest.raises(ValueError, match="source_units must be"):
        _contacts(post, source_units="real")
    with pytest.raises(UnitsError, match=r"source_units='cgs'.*'units si'"):
        granxr.open_system(meshes={"floor": post / "floor.stl"}, source_units="cgs")


def test_without_a_log_source_units_is_honoured(tmp_path):
    post = _synthetic_run(tmp_path, None)
    assert granxr.open_mesh(post / "floor.stl").attrs["source_units_from"].startswith("assumed")
    mesh = granxr.open_mesh(post / "floor.stl", source_units="cgs")
    assert mesh.attrs["source_units_from"] == "source_units="
    np.testing.assert_allclose(mesh.area.values, [2e-4, 2e-4], rtol=1e-15)
    contacts = _contacts(post, source_units="micro")  # pg um us-2 = 1e-9 N
    np.testing.assert_allclose(contacts.force.values[:, 0], [5e-9, 5e-9], rtol=1e-15)
    tree = granxr.open_system(
        particles=post / "t.dump", meshes={"floor": post / "floor.stl"}, source_units="micro"
    )
    assert {tree[p].attrs["source_units"] for p in ("particles", "meshes/floor")} == {"micro"}
    np.testing.assert_allclose(tree["meshes/floor"].area.values, [2e-12, 2e-12], rtol=1e-15)


def test_system_time_is_in_the_runs_time_unit(tmp_path):
    thermo = "Memory usage per processor = 4.8 Mbytes\n    Step    Atoms\n       0        4\n"
    thermo += "    1000        4\nLoop time of 0.1 on 1 procs for 1000 steps with 4 atoms\n"
    post = _synthetic_run(tmp_path, "units micro\ntimestep 1e-3\nrun 1000\n" + thermo)
    tree = granxr.open_system(
        particles=post / "t.dump",
        meshes={"floor": post / "floor.stl"},
        contacts=post / "pairs.local",
        log=tmp_path / "log.liggghts",
        deck=None,
    )
    steps = tree["particles"].timestep.values
    for path in ("particles", "alignment"):
        assert tree[path].time.attrs["units"] == "s"
    np.testing.assert_allclose(tree["particles"].time.values, steps * 1e-9, rtol=1e-15)  # us
    np.testing.assert_allclose(tree["contacts"].time.values, [0.0, 1e-6], rtol=1e-15)
    parts = ("particles", "meshes/floor", "contacts")
    assert {tree[p].attrs["source_units"] for p in parts} == {"micro"}
    # a part from another run (units si beside it) does not join a micro run
    other = _synthetic_run(tmp_path / "si", "units si\n")
    with pytest.raises(UnitsError, match=r"floor\.stl: source_units='micro'.*'units si'"):
        granxr.open_system(particles=post / "t.dump", meshes={"floor": other / "floor.stl"})
    mesh_si = granxr.open_mesh(other / "floor.stl")  # opened apart: it says its own units
    with pytest.raises(UnitsError, match=r"meshes/floor is in 'units si'.*particles says 'units m"):
        granxr.open_system(particles=post / "t.dump", meshes={"floor": mesh_si})
    with pytest.raises(UnitsError, match=r"source_units='cgs'.*'units micro'"):
        granxr.open_system(log=tmp_path / "log.liggghts", source_units="cgs")


def test_a_part_read_as_si_by_assumption_takes_the_runs_units(tmp_path):
    post = _synthetic_run(tmp_path, None)
    (tmp_path / "in.run").write_text("units cgs\n")  # the deck beside post/ says cgs
    alone = tmp_path / "elsewhere"
    alone.mkdir()
    shutil.copy(post / "floor.stl", alone / "floor.stl")  # nothing beside it says
    tree = granxr.open_system(particles=post / "t.dump", meshes={"floor": alone / "floor.stl"})
    assert tree["meshes/floor"].attrs["source_units"] == "cgs"
    np.testing.assert_allclose(tree["meshes/floor"].area.values, [2e-4, 2e-4], rtol=1e-15)


# ------------------------------------------------------------------ real LIGGGHTS runs

DECK = """\
atom_style granular
atom_modify map array
boundary f f f
newton off
communicate single vel yes
units {units}
region reg block {lo} {hi} {lo} {hi} {bottom} {top} units box
create_box 1 reg
neighbor {skin} bin
neigh_modify delay 0
fix m1 all property/global youngsModulus peratomtype {young}
fix m2 all property/global poissonsRatio peratomtype 0.45
fix m3 all property/global coefficientRestitution peratomtypepair 1 0.5
fix m4 all property/global coefficientFriction peratomtypepair 1 0.5
pair_style gran model hertz tangential history
pair_coeff * *
timestep 0.00001
fix gravi all gravity {gravity} vector 0.0 0.0 -1.0
fix floor all mesh/surface/stress file floor.stl type 1
fix walls all wall/gran model hertz tangential history mesh n_meshes 1 meshes floor
fix xw1 all wall/gran model hertz tangential history primitive type 1 xplane {lo}
fix xw2 all wall/gran model hertz tangential history primitive type 1 xplane {hi}
fix yw1 all wall/gran model hertz tangential history primitive type 1 yplane {lo}
fix yw2 all wall/gran model hertz tangential history primitive type 1 yplane {hi}
region bc block {ilo} {ihi} {ilo} {ihi} {ibottom} {itop} units box
fix pts1 all particletemplate/sphere 15485863 atom_type 1 density constant {density} &
    radius constant {radius}
fix pdd1 all particledistribution/discrete 32452843 1 pts1 1.0
fix ins all insert/pack seed 32452867 distributiontemplate pdd1 insert_every once &
    overlapcheck yes all_in yes particles_in_region 12 region bc
fix integr all nve/sphere
compute pgl all pair/gran/local pos id force delta
compute wgl all wall/gran/local pos vel id force
thermo 500
dump d all custom 500 post/dump.t id type x y z vx vy vz fx fy fz radius mass
dump dm all mesh/vtk 500 post/floor_*.vtk stress floor
dump dp all local 500 post/pairs.local {pairs}
dump dw all local 500 post/walls.local {walls}
run 3000
"""


def _liggghts_run(folder: pathlib.Path, units: str) -> pathlib.Path:
    """The same scene (same seeds) in SI or in cgs numbers: 12 grains piling on a mesh."""
    length, mass = {"si": (1.0, 1.0), "cgs": (100.0, 1000.0)}[units]
    values = {
        "lo": -0.005, "hi": 0.005, "bottom": -0.001, "top": 0.02, "skin": 0.0005,
        "ilo": -0.003, "ihi": 0.003, "ibottom": 0.0011, "itop": 0.008, "radius": 0.001,
        "gravity": 98.1,
    }  # fmt: skip
    numbers = {k: repr(v * length) for k, v in values.items()}
    numbers["young"] = repr(5e6 * mass / length)  # Pa -> g cm-1 s-2
    numbers["density"] = repr(2500 * mass / length**3)
    numbers["pairs"] = " ".join(f"c_pgl[{k}]" for k in range(1, 14))
    numbers["walls"] = " ".join(f"c_wgl[{k}]" for k in range(1, 19))
    (folder / "post").mkdir(parents=True)
    (folder / "floor.stl").write_text(STL.format(lo=repr(-0.005 * length), hi=repr(0.005 * length)))
    (folder / "in.t").write_text(DECK.format(units=units, **numbers))
    env = dict(os.environ, OMPI_ALLOW_RUN_AS_ROOT="1", OMPI_ALLOW_RUN_AS_ROOT_CONFIRM="1")
    subprocess.run(
        [shutil.which("liggghts") or "liggghts", "-in", "in.t", "-log", "log.liggghts"],
        cwd=folder, env=env, check=True, timeout=120,
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
    )  # fmt: skip
    return folder


@pytest.fixture(scope="module")
def real_runs(tmp_path_factory):
    root = tmp_path_factory.mktemp("source_units_members")
    return {units: _liggghts_run(root / units, units) for units in ("si", "cgs")}


def _system(run: pathlib.Path, **kwargs):
    post = run / "post"
    return granxr.open_system(
        particles=post / "dump.t",
        meshes={"floor": str(post / "floor_*.vtk")},
        contacts={"pairs": post / "pairs.local", "walls": post / "walls.local"},
        log=run / "log.liggghts",
        deck=run / "in.t",
        **kwargs,
    )


@pytest.mark.liggghts
def test_a_real_cgs_run_with_a_mesh_and_contacts_equals_the_si_run(real_runs):
    si, cgs = _system(real_runs["si"]), _system(real_runs["cgs"])
    for path in ("particles", "meshes/floor", "contacts/pairs", "contacts/walls"):
        assert si[path].attrs["source_units"] == "si", path
        assert cgs[path].attrs["source_units"] == "cgs", path
        assert cgs[path].attrs["source_units_from"].startswith("log"), path
    # the mesh: the cgs numbers are centimetres, opened in SI they are the SI run's
    raw = granxr.open_mesh(str(real_runs["cgs"] / "post" / "floor_*.vtk"), units="cgs")
    assert raw.points.attrs["units"] == "cm" and float(abs(raw.points).max()) == 0.5
    for mesh in (cgs["meshes/floor"].to_dataset(), raw.gran.to_units("si")):
        # LIGGGHTS writes mesh points as float32: equal to that rounding
        np.testing.assert_allclose(mesh.points, si["meshes/floor"].points, rtol=1e-6)
        np.testing.assert_allclose(mesh.area, si["meshes/floor"].area, rtol=1e-6)
        assert mesh.points.attrs["units"] == "m" and mesh.area.attrs["units"] == "m2"
    # contacts: forces of a resting pile (pairs and the floor's), in N from dyn
    pairs_si, pairs = si["contacts/pairs"], cgs["contacts/pairs"]
    walls_si, walls = si["contacts/walls"], cgs["contacts/walls"]
    assert pairs.sizes["contact"] == pairs_si.sizes["contact"] > 0
    assert walls.sizes["contact"] == walls_si.sizes["contact"] > 0
    for got, want in ((pairs, pairs_si), (walls, walls_si)):
        assert got.force.attrs["units"] == "N"
        assert np.array_equal(got.i.values, want.i.values)
        # equal to rounding: the dumps' 6 digits, and the cgs run's own float rounding
        # that three thousand steps of collisions amplify (< 1e-4 of the largest force)
        scale = float(abs(want.force).max())
        np.testing.assert_allclose(got.force, want.force, rtol=1e-3, atol=1e-4 * scale)
    np.testing.assert_allclose(pairs.overlap, pairs_si.overlap, rtol=1e-3)
    np.testing.assert_allclose(pairs.distance, pairs_si.distance, rtol=1e-5)
    # the floor carries the pile's weight: m g in N, from the cgs run's g and dyn
    last = cgs["particles"].isel(frame=-1)
    weight = float(last.mass.sum()) * 98.1  # the deck's gravity
    on_floor = walls.force.where(walls.timestep == int(last.timestep), drop=True)
    # (the pile still rocks a little: 8% above its weight at the last frame)
    np.testing.assert_allclose(float(on_floor.sel(spatial="z").sum()), weight, rtol=0.2)
    raw_pairs = granxr.open_contacts(
        real_runs["cgs"] / "post" / "pairs.local", deck=real_runs["cgs"] / "in.t", units="cgs"
    )
    assert raw_pairs.force.attrs["units"] == "g cm s-2"
    np.testing.assert_allclose(raw_pairs.gran.to_units("si").force, pairs.force, rtol=1e-12)
    # time: cgs seconds, the same as the SI run's
    for path in ("particles", "meshes/floor", "contacts/pairs", "alignment"):
        np.testing.assert_allclose(cgs[path].time, si[path].time, rtol=1e-15)
    np.testing.assert_allclose(si["particles"].time[-1], 3000 * 1e-5, rtol=1e-15)


BODIES = """\
ITEM: TIMESTEP
{step}
ITEM: NUMBER OF ENTRIES
1
ITEM: BOX BOUNDS ff ff ff
0 2
0 2
0 2
ITEM: ENTRIES c_ms_xcm[1] c_ms_xcm[2] c_ms_xcm[3] c_ms_masstotal
1.5 0.5 0.25 2.0
"""


@pytest.mark.parametrize("style, metres, kilograms", [("cgs", 1e-2, 1e-3), ("si", 1.0, 1.0)])
def test_bodies_are_read_in_the_runs_units_alone_and_in_a_system(tmp_path, style, metres,
                                                                 kilograms):  # fmt: skip
    post = tmp_path / "post"
    post.mkdir()
    (tmp_path / "log.liggghts").write_text(LOG_HEAD + f"units {style}\n")
    path = post / "bodies0.local"
    path.write_text(BODIES.format(step=0))
    ds = granxr.open_bodies(path)
    assert ds.attrs["source_units"] == style
    np.testing.assert_allclose(ds.position.values[0, 0], np.array([1.5, 0.5, 0.25]) * metres)
    np.testing.assert_allclose(ds.mass.values[0, 0], 2.0 * kilograms)
    kept = granxr.open_bodies(path, units=style)  # in the run's own units: as written
    np.testing.assert_allclose(kept.position.values[0, 0], [1.5, 0.5, 0.25])
    other = "si" if style == "cgs" else "cgs"
    with pytest.raises(UnitsError):
        granxr.open_bodies(path, source_units=other)
    tree = granxr.open_system(bodies=path)
    np.testing.assert_allclose(tree["bodies"].ds.position.values, ds.position.values)
