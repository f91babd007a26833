"""Multisphere clumps: the per-body reader, clump-aware contacts, and Scene clumps run in
LIGGGHTS (issue 15, item 5)."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

import granxr
from granxr.analysis.neighbors import body_coordination, contacts, coordination, overlaps
from granxr.errors import LocalFormatError
from granxr.simulation.parts import Output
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
    np.testing.assert_allclose(
        ds.position.sel(body=1, frame=1), [0.00973761, 0.0100094, 0.00760984]
    )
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
        "orientation",
        "box_lo",
        "box_hi",
    ]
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
        granxr.open_bodies(
            DATA / "bodies.local",
            properties={"msid": "id_multisphere", "msx": "xcm", "msq": "quat", "msm": "xcm"},
        )
    with pytest.raises(LocalFormatError, match=r"c_msq\[4\].*property xcm has 3"):
        granxr.open_bodies(
            DATA / "bodies.local",
            properties={"msid": "id_multisphere", "msx": "xcm", "msq": "xcm", "msm": "masstotal"},
        )


# -- clump-aware contacts -----------------------------------------------------------------


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_body_keyword_drops_exactly_the_pairs_inside_one_body(seed):
    ds = make_trajectory(n_particles=150, n_frames=2, seed=seed)
    ds["mol"] = (ds["particle"] % 40).astype(np.int32)  # 0: no body
    every = contacts(ds)
    clump = contacts(ds, body="mol")
    mol = dict(zip(ds.particle.values.tolist(), ds.mol.values.tolist(), strict=True))
    same = np.array(
        [
            mol[i] == mol[j] and mol[i] > 0
            for i, j in zip(every.i.values, every.j.values, strict=True)
        ]
    )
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


# -- Scene clumps: deck and a real LIGGGHTS run --------------------------------------------

N_BODIES = 60
DIMER = ((-0.0008, 0.0, 0.0, 0.001), (0.0008, 0.0, 0.0, 0.001))


def clump_scene(**changes):
    from granxr import params
    from granxr.regions import Box
    from granxr.simulation.parts import Clump
    from granxr.simulation.scene import Insertion, Output, Species, Stage, example_scene

    glass = params.glass.replace(youngs_modulus=5e6)
    columns = ("id", "type", "x", "y", "z", "radius", "mol")
    base = dict(
        species=(Species("dimer", glass, None, clump=Clump(DIMER, ntry=20000)),),
        insertion=Insertion(
            "pack",
            region=Box((-0.008, -0.008, 0.002), (0.008, 0.008, 0.02)),
            count=N_BODIES,
            orientation="random",
        ),
        stages=(
            Stage(
                "insert",
                8000,
                name="fill",
                outputs=(Output("particles", 4000, columns=columns), Output("bodies", 4000)),
            ),
        ),
    )
    base.update(changes)
    return example_scene(**base)


def test_clump_scene_deck_lines():
    deck = clump_scene().to_deck()
    assert (
        "fix pts_dimer_0 all particletemplate/multisphere " in deck
        and " nspheres 2 ntry 20000 spheres -0.0008 0.0 0.0 0.001 0.0008 0.0 0.0 0.001 type 1"
        in deck
    )
    assert "fix ms all multisphere" in deck and "nve/sphere" not in deck
    assert " orientation random region insertion_region" in deck
    assert "compute ms_quat all multisphere property quat" in deck
    assert "c_ms_quat[4] c_ms_masstotal" in deck and "radius mol\n" in deck
    from granxr.simulation.deck import output_files

    assert output_files(clump_scene())["bodies"] == ["post/bodies_fill.local"]


def test_clump_scene_checks():
    from granxr import params
    from granxr.errors import SceneError
    from granxr.simulation.distributions import Constant
    from granxr.simulation.parts import Clump, Output, Species, Stage

    with pytest.raises(SceneError, match="largest sphere radius 0.001"):
        Species("d", params.glass, Constant(0.002), clump=Clump(DIMER))
    assert Species("d", params.glass, Constant(0.001), clump=Clump(DIMER)).radius.radius == 0.001
    sphere = Species("s", params.glass, Constant(0.001))
    mixed = clump_scene(species=(*clump_scene().species, sphere))  # clumps beside spheres
    assert [sp.clump is None for sp in mixed.species] == [False, True]
    with pytest.raises(SceneError, match="bodies output needs clump species"):
        clump_scene(species=(sphere,))
    with pytest.raises(SceneError, match="'mol' column"):
        clump_scene(
            species=(sphere,),
            stages=(
                Stage(
                    "insert",
                    10,
                    outputs=(Output("particles", 5, columns=("id", "x", "y", "z", "mol")),),
                ),
            ),
        )
    with pytest.raises(SceneError, match="Clump sphere radius"):
        Clump(((0, 0, 0, 0.0),))


def test_clump_scene_round_trips_through_toml(tmp_path):
    from granxr.simulation.scene import load_scene

    scene = clump_scene()
    assert load_scene(scene.save(tmp_path / "clumps.toml")) == scene


@pytest.fixture(scope="module")
def clump_run(tmp_path_factory):
    from granxr.simulation import run

    result = run(clump_scene(), tmp_path_factory.mktemp("clumps") / "run", progress=False)
    assert result.status == "ok", result.error
    return result


def test_clump_run_bodies_and_spheres_agree(clump_run):
    bodies = granxr.open_bodies(clump_run.outputs["bodies"])
    spheres = granxr.open_trajectory(clump_run.outputs["particles"])
    assert bodies.nbodies.values.tolist() == [0, N_BODIES, N_BODIES]
    assert spheres.natoms.values.tolist() == [0, 2 * N_BODIES, 2 * N_BODIES]
    mol = spheres.mol.isel(frame=-1).values
    assert sorted(np.unique(mol).tolist()) == bodies.body.values.tolist()
    assert all((mol == b).sum() == 2 for b in bodies.body.values)
    # the centre of mass of a body is the mean of its two equal spheres
    last = spheres.isel(frame=-1)
    for b in bodies.body.values[:5]:
        members = last.where(last.mol == b, drop=True)
        centre = [float(members[c].mean()) for c in "xyz"]
        # LIGGGHTS finds the centre by Monte Carlo (ntry points): within ~1 % of r
        np.testing.assert_allclose(bodies.position.sel(body=b).isel(frame=-1), centre, atol=5e-5)
    # mass: density times the volume of two overlapping spheres (LIGGGHTS' Monte Carlo)
    r, d = 0.001, 0.0016
    volume = 2 * 4 / 3 * np.pi * r**3 - np.pi * (4 * r + d) * (2 * r - d) ** 2 / 12
    np.testing.assert_allclose(bodies.mass.isel(frame=-1), 2500 * volume, rtol=0.03)
    q = bodies.orientation.isel(frame=1)
    np.testing.assert_allclose(np.sqrt((q**2).sum("quaternion")), 1.0, atol=1e-5)
    assert np.unique(np.round(q.values, 6), axis=0).shape[0] == N_BODIES  # random orientations
    # the run's system tree has the bodies beside the particles, aligned on timestep
    tree = clump_run.open()
    assert "mol" in tree["particles"].ds
    np.testing.assert_array_equal(tree["bodies"].ds.orientation, bodies.orientation)
    assert bool(tree["alignment"].complete.all())
    np.testing.assert_allclose(tree["bodies"].time.values, [0.0, 0.04, 0.08])


def test_clump_run_ingests_to_netcdf_with_its_bodies(clump_run, tmp_path):
    import xarray as xr

    from granxr.simulation import ingest

    out = ingest(clump_run.workdir, tmp_path / "clumps.nc", progress=False)
    with xr.open_datatree(out) as back:
        assert back["bodies"].ds.sizes == {
            "frame": 3,
            "body": N_BODIES,
            "spatial": 3,
            "quaternion": 4,
        }
        np.testing.assert_array_equal(
            back["bodies"].ds.mass.values, granxr.open_bodies(clump_run.outputs["bodies"]).mass
        )


def test_clump_run_contacts_exclude_the_pairs_inside_a_body(clump_run):
    spheres = granxr.open_trajectory(clump_run.outputs["particles"]).isel(frame=[1, 2])
    every = spheres.gran.contacts()
    between = spheres.gran.contacts(body="mol")
    # every dimer's two spheres overlap by 2r - d = 0.4 mm: one pair per body per frame
    assert every.sizes["contact"] - between.sizes["contact"] == 2 * N_BODIES
    last = spheres.isel(frame=-1)
    mol = dict(zip(last.particle.values.tolist(), last.mol.values.tolist(), strict=True))
    assert all(mol[i] != mol[j] for i, j in zip(between.i.values, between.j.values, strict=True))
    assert int(between.ncontacts.isel(step=-1)) > 0  # the settled dimers touch
    zb = spheres.gran.body_coordination()
    assert zb.sizes["body"] == N_BODIES and float(zb.isel(frame=-1).sum()) > 0
    z = spheres.gran.coordination(body="mol")
    assert float(z.isel(frame=-1).sum()) == 2 * int(between.ncontacts.isel(step=-1))


# -- clumps beside plain spheres (fix multisphere and fix nve/sphere in one scene) ------------

N_MIXED = 40  # bodies: LIGGGHTS splits them by the number fractions, 20 dimers and 20 balls


def mixed_scene(**changes):
    from granxr.simulation.distributions import Constant
    from granxr.simulation.parts import Species

    base = clump_scene()
    ball = Species("ball", base.species[0].material, Constant(0.001))
    stage = dataclasses.replace(base.stages[0], steps=6000, outputs=(
        Output("particles", 2000, columns=("id", "type", "x", "y", "z", "vz", "radius", "mol")),
        Output("bodies", 2000)))  # fmt: skip
    out = base.replace(
        species=(base.species[0], ball),
        insertion=dataclasses.replace(base.insertion, count=N_MIXED),
        stages=(stage,),
    )
    return out.replace(**changes) if changes else out


def test_mixed_scene_deck_writes_both_templates_and_both_integrators():
    lines = mixed_scene().to_deck().splitlines()
    (ms,) = [x for x in lines if "particletemplate/multisphere" in x]
    (sphere,) = [x for x in lines if "particletemplate/sphere" in x]
    assert "atom_type 1 " in ms and ms.endswith(" type 1")
    assert sphere.startswith("fix pts_ball_0 all particletemplate/sphere ")
    assert "atom_type 2 density constant 2500.0 radius constant 0.001" in sphere
    (pdd,) = [x for x in lines if "particledistribution" in x]
    assert pdd.endswith(" 2 pts_dimer_0 0.5 pts_ball_0 0.5")
    # nve/sphere first: multisphere then sets each body's spheres from the body again
    assert lines.index("fix integrate all nve/sphere") + 1 == lines.index("fix ms all multisphere")
    # a clump-only scene keeps its one integrator
    assert "nve/sphere" not in clump_scene().to_deck()


def test_two_clump_species_get_consecutive_multisphere_types():
    from granxr.simulation.parts import Clump, Species

    base = mixed_scene()
    trimer = Clump(((-0.0016, 0, 0, 0.001), (0, 0, 0, 0.001), (0.0016, 0, 0, 0.001)), ntry=20000)
    scene = base.replace(species=(*base.species, Species("trimer", base.species[0].material,
                                                         None, clump=trimer)))  # fmt: skip
    templates = [x for x in scene.to_deck().splitlines() if "particletemplate/" in x]
    assert [x.split()[-1] for x in templates if "multisphere" in x] == ["1", "2"]
    assert [x.split()[1] for x in templates] == ["pts_dimer_0", "pts_ball_0", "pts_trimer_0"]


def test_clumps_refuse_heat():
    from granxr.errors import SceneError
    from granxr.simulation.scene import Heat

    with pytest.raises(SceneError, match=r"clump species \['dimer'\].*does not support heat"):
        mixed_scene(heat=Heat(1.0, 10.0, 300.0))


def test_contacts_treat_mol_minus_one_as_no_body():
    # LIGGGHTS writes mol -1 for the free spheres of a mixed scene: touching free spheres
    # are contacts, however many share the -1
    ds = make_trajectory(n_particles=150, n_frames=2, seed=0)
    every = contacts(ds)
    ds["mol"] = (ds["particle"] * 0 - 1).astype(np.int32)
    assert every.sizes["contact"] > 0
    assert contacts(ds, body="mol").sizes["contact"] == every.sizes["contact"]
    assert body_coordination(ds).sizes["body"] == 0


@pytest.mark.liggghts
def test_mixed_clumps_and_spheres_run(tmp_path):
    from granxr.simulation import run

    result = run(mixed_scene(), tmp_path / "run", progress=False)
    assert result.status == "ok", result.error
    ds = granxr.open_trajectory(result.outputs["particles"]).load()
    bodies = granxr.open_bodies(result.outputs["bodies"])
    last, first = ds.isel(frame=-1), ds.isel(frame=1)
    balls = last.type == 2
    n_balls = int(balls.sum())
    n_dimers = bodies.sizes["body"]
    assert n_dimers + n_balls == N_MIXED and n_dimers > 5 and n_balls > 5
    assert ds.natoms.values.tolist() == [0, *[2 * n_dimers + n_balls] * 3]
    # the free spheres have no body (mol -1), every body has its two spheres
    assert set(last.mol.values[balls.values].tolist()) == {-1}
    mol = last.mol.values[~balls.values]
    assert sorted(set(mol.tolist())) == bodies.body.values.tolist()
    assert all((mol == b).sum() == 2 for b in bodies.body.values)
    # the free spheres fell and came to rest on the floor or on other grains (fix
    # nve/sphere moved them: alone, fix multisphere leaves them where they were inserted)
    z0, z1 = first.z.values[balls.values], last.z.values[balls.values]
    assert (np.abs(z1 - z0) > 1e-4).sum() > n_balls // 2 and z1.mean() < z0.mean()
    assert z1.max() < 0.008  # inserted up to z = 20 mm: all in the bed of a few layers
    # the dimers stayed rigid: their two spheres 1.6 mm apart (fix nve/sphere ran first,
    # so fix multisphere set the spheres from the bodies after it)
    for b in bodies.body.values:
        pair = last.where(last.mol == b, drop=True)
        d = np.sqrt(sum(float(pair[c].diff("particle")[0]) ** 2 for c in "xyz"))
        assert abs(d - 0.0016) < 2e-6
    # contacts between the grains, without the pair inside each dimer
    every = ds.isel(frame=[-1]).gran.contacts()
    between = ds.isel(frame=[-1]).gran.contacts(body="mol")
    assert every.sizes["contact"] - between.sizes["contact"] == n_dimers
    ids = dict(zip(last.particle.values.tolist(), last.type.values.tolist(), strict=True))
    kinds = {tuple(sorted((ids[i], ids[j])))
             for i, j in zip(between.i.values, between.j.values, strict=True)}  # fmt: skip
    assert (2, 2) in kinds or (1, 2) in kinds  # free spheres take part in contacts


@pytest.mark.liggghts
def test_nve_sphere_before_multisphere_leaves_a_clump_run_unchanged(tmp_path):
    # the mixed deck's premise: with fix nve/sphere written before fix multisphere, the
    # bodies move exactly as under fix multisphere alone (same dump, digit for digit)
    from granxr.simulation import run

    stage = dataclasses.replace(clump_scene().stages[0], steps=3000, outputs=(
        Output("particles", 1000, columns=("id", "x", "y", "z", "vx", "vy", "vz")),))  # fmt: skip
    deck = clump_scene(stages=(stage,)).to_deck()
    both = deck.replace("fix ms all multisphere\n",
                        "fix integrate all nve/sphere\nfix ms all multisphere\n")  # fmt: skip
    assert both != deck
    texts = []
    for name, text in (("alone", deck), ("both", both)):
        result = run(text, tmp_path / name, progress=False)
        assert result.status == "ok", result.error
        texts.append((tmp_path / name / "post" / "particles_fill.dump").read_text())
    assert texts[0] == texts[1] and texts[0].count("ITEM: TIMESTEP") == 4
    assert len(texts[0].splitlines()) > 3 * 2 * N_BODIES
