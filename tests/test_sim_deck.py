"""Scenes and decks: validation, only-what-is-used, determinism, seeds, safety, TOML."""

import re
import shutil
import warnings
from pathlib import Path

import pytest

from granxr import params
from granxr.errors import DeckValueError, SceneError
from granxr.simulation.deck import derive_seeds, is_prime
from granxr.simulation.scene import (
    Box,
    Constant,
    Contact,
    Cylinder,
    Discrete,
    Gaussian,
    Insertion,
    Lognormal,
    Mesh,
    Motion,
    Output,
    Scene,
    Species,
    Stage,
    Wall,
    example_scene,
    load_scene,
)

DATA = Path(__file__).parent / "data" / "sim"


def hopper_scene(tmp_path=None, **changes):
    """Stearic-acid grains streamed into an STL hopper (every feature the deck has)."""
    sa = params.stearic_acid.replace(youngs_modulus=5e6)
    scene = Scene(
        domain=Cylinder.from_bounds("z", (0, 0), 0.025, -0.02, 0.085),
        species=(
            Species("small", sa, Gaussian(0.0012, 0.0001), fraction=0.5),
            Species("large", sa.replace(friction=0.3), Discrete((0.0015, 0.0018), (1, 1)), 0.5),
        ),
        insertion=Insertion("stream", face="face", count=300, rate=30000,
                            velocity=(0, 0, -0.5), extrude_length=0.01),
        meshes=(
            Mesh("hopper", str(DATA / "hopper.stl"), material=params.steel.replace(youngs_modulus=5e6),  # noqa: E501
                 stress=True, motion=Motion("wiggle", amplitude=(0.001, 0, 0), period=0.05)),
            Mesh("face", str(DATA / "face.stl"), wall=False),
        ),
        walls=(Wall("plane", "z", position=-0.02),),
        contact=Contact("hooke", cohesion="sjkr", rolling="epsd2", limit_force=True),
        stages=(
            Stage("insert", 3000, outputs=(Output("particles", 1000),), name="fill"),
            Stage("run", 2000, name="flow", outputs=(
                Output("particles", 1000, format="vtk", columns=("id", "type", "x", "y", "z", "radius")),  # noqa: E501
                Output("mesh", 1000, fields=("id", "area", "stress")),
                Output("contacts", 1000),
            )),
        ),
        dt=2e-6, seed=11, thermo_every=500,
    )  # fmt: skip
    return scene.replace(**changes) if changes else scene


def seeds_in(deck):
    found = re.findall(r"particletemplate/sphere (\d+)", deck)
    found += re.findall(r"particledistribution/discrete/numberbased (\d+)", deck)
    found += re.findall(r" seed (\d+)", deck)
    return [int(s) for s in found]


def test_deck_has_only_what_the_scene_uses():
    deck = example_scene().to_deck()
    for absent in ("mesh/surface", "wall/gran model hertz tangential history mesh",
                   "cohesionEnergyDensity", "characteristicVelocity", "coefficientRollingFriction",
                   "coefficientRollingViscousDamping", "pair/gran/local", "move/mesh",
                   "limitForce", "insert/stream", "dump_modify particles_fill binary"):  # fmt: skip
        assert absent not in deck
    assert deck.count("particletemplate/sphere") == 1
    assert "create_box 1 domain" in deck
    assert "zplane 0.0" in deck
    assert "insert/pack" in deck and "particles_in_region 50" in deck
    assert "fix gravity all gravity 9.81 vector 0.0 0.0 -1.0" in deck
    assert example_scene(gravity=(0, 0, 0)).to_deck().count("gravity") == 0


def test_deck_with_every_feature():
    deck = hopper_scene().to_deck()
    assert (
        "pair_style gran model hooke tangential history cohesion sjkr rolling_friction epsd2 limitForce on"  # noqa: E501
        in deck
    )
    # limitForce is refused by LIGGGHTS on walls
    assert all("limitForce" not in line for line in deck.splitlines() if "wall/gran" in line)
    for present in ("characteristicVelocity scalar 0.1", "cohesionEnergyDensity peratomtypepair 3",
                    "coefficientRollingFriction", "coefficientRollingViscousDamping",
                    "mesh/surface/stress", "move/mesh mesh hopper wiggle amplitude 0.001 0.0 0.0 period 0.05",  # noqa: E501
                    "insert/stream", "insertion_face face extrude_length 0.01",
                    "compute contacts all pair/gran/local pos vel id force force_normal force_tangential torque history contactArea delta",  # noqa: E501
                    "c_contacts[32]", "dump mesh_flow all mesh/vtk 1000 post/mesh_flow_*.vtk id area stress hopper",  # noqa: E501
                    "region domain cylinder z 0.0 0.0 0.025 -0.02 0.085 units box"):  # fmt: skip
        assert present in deck, present
    # species types 1, 2 and a third type for the steel hopper
    assert "create_box 3 domain" in deck
    assert "mesh/surface/stress file" in deck and "type 3" in deck
    # gaussian -> 5 classes, discrete -> 2 classes, number-based weights summing to 1
    assert deck.count("particletemplate/sphere") == 7
    pdd = next(line for line in deck.splitlines() if "particledistribution" in line).split()
    weights = [float(w) for w in pdd[7::2]]
    assert len(weights) == 7 and sum(weights) == pytest.approx(1.0)
    assert "c_contacts[33]" not in deck
    no_history = hopper_scene(contact=Contact("hooke", tangential="no_history")).to_deck()
    assert "c_contacts[29]" in no_history and "c_contacts[30]" not in no_history
    assert " history " not in no_history.split("pair/gran/local")[1].splitlines()[0]


def test_pair_matrix_mixing_rule():
    soft = params.glass.replace(youngs_modulus=5e6)
    a = soft.replace(restitution=0.5, friction=0.2)
    b = soft.replace(restitution=0.9, friction=0.6)
    scene = example_scene(
        species=(Species("a", a, Constant(0.001)), Species("b", b, Constant(0.001)))
    )
    deck = scene.to_deck()
    assert "coefficientRestitution peratomtypepair 2 0.5 0.7 0.7 0.9" in deck
    assert "coefficientFriction peratomtypepair 2 0.2 0.4 0.4 0.6" in deck
    assert "youngsModulus peratomtype 5000000.0 5000000.0" in deck


def test_deck_is_deterministic_and_seeds_are_primes():
    scene = hopper_scene()
    deck = scene.to_deck()
    assert deck == hopper_scene().to_deck()
    seeds = seeds_in(deck)
    assert len(seeds) == 9 and len(set(seeds)) == 9
    assert all(s > 10000 and is_prime(s) for s in seeds)
    other = hopper_scene(seed=12).to_deck()
    assert set(seeds_in(other)).isdisjoint(seeds)
    # only the seeds change with the seed
    strip = lambda d: re.sub(r"\b\d{5,}\b", "S", d)  # noqa: E731
    assert strip(deck) == strip(other)
    assert sorted(derive_seeds(11, 9)) == sorted(seeds)


def test_dt_auto_and_unsafe_dt_warning():
    scene = example_scene(dt="auto")
    from granxr.simulation.deck import resolve_timestep

    dt, info = resolve_timestep(scene)
    assert 0 < dt < 1e-4
    assert f"timestep {dt!r}" in scene.to_deck()
    assert info["source"] in ("recommend_timestep", "rayleigh_hertz")
    with pytest.warns(UserWarning, match="unsafe"):
        example_scene(dt=1e-3).to_deck()
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        example_scene(dt=1e-6).to_deck()


@pytest.mark.parametrize(
    "make",
    [
        lambda: Species("grain\nshell rm -rf /", params.glass, Constant(0.001)),
        lambda: (
            Species("py_thon", params.glass, Constant(0.001))
            and Species("python", params.glass, 0.001)
        ),
        lambda: Species("a b", params.glass, Constant(0.001)),
        lambda: Species("grain#", params.glass, Constant(0.001)),
        lambda: Mesh("m", "hopper.stl & shell ls"),
        lambda: Mesh("m", "${evil}.stl"),
        lambda: Mesh("m", "x.stl\ninclude other.in"),
        lambda: Mesh("m", 'x.stl" type 1'),
        lambda: Mesh("include", "x.stl"),
        lambda: example_scene(name="x$y"),
        lambda: Stage("run", 10, name="a&b"),
    ],
)
def test_injection_is_refused(make):
    with pytest.raises(DeckValueError):
        make()


def test_values_are_validated():
    # regions are granxr.regions values: their own checks raise ValueError (SceneError is one)
    with pytest.raises(ValueError, match="finite"):
        Box((0, 0, float("nan")), (1, 1, 1))
    with pytest.raises(SceneError, match="finite"):
        example_scene(dt=float("inf"))
    with pytest.raises(SceneError, match="exceed"):  # a flat box is a region, not a domain
        example_scene(domain=Box((0, 0, 1), (1, 1, 1)))
    with pytest.raises(SceneError, match="Insertion.region.*exceed"):
        Insertion("pack", region=Box((0, 0, 0), (1, 0, 1)), count=1)
    with pytest.raises(SceneError, match="integer"):
        Stage("run", 10.5)
    with pytest.raises(SceneError, match="boundary"):
        example_scene(boundary="f f x")
    with pytest.raises(SceneError, match="column"):
        Output("particles", 10, columns=("id", "c_ke"))
    with pytest.raises(SceneError, match="face"):
        example_scene(insertion=Insertion("stream", face="nope", count=1, rate=1.0))
    with pytest.raises(DeckValueError, match="does not exist"):
        example_scene(meshes=(Mesh("m", "no/such/file.stl"),)).to_deck()
    with pytest.raises(DeckValueError, match="relative folder"):
        example_scene().to_deck(output_prefix="../elsewhere/")


def test_replace_path():
    scene = hopper_scene()
    s2 = scene.replace_path("species[1].material.friction", 0.1)
    assert s2.species[1].material.friction == 0.1 and scene.species[1].material.friction == 0.3
    assert scene.replace_path("species[0].material", "glass").species[0].material is params.glass
    assert scene.get_path("stages[1].outputs[2].kind") == "contacts"
    with pytest.raises(SceneError, match="no field"):
        scene.replace_path("species[0].material.colour", 1)
    with pytest.raises(SceneError, match="out of range"):
        scene.replace_path("species[5].fraction", 1.0)
    with pytest.raises(SceneError, match="out of range"):
        scene.replace_path("species[0].material.restitution", 2.0)


def test_toml_round_trip(tmp_path):
    scene = hopper_scene()
    path = scene.save(tmp_path / "scene.toml")
    text = path.read_text()
    assert 'material = "cohesionless"' not in text and "[[species]]" in text
    back = load_scene(path)
    assert back == scene
    assert back.to_deck() == scene.to_deck()
    # mesh paths in TOML are relative to the TOML file
    shutil.copy(DATA / "hopper.stl", tmp_path / "hopper.stl")
    shutil.copy(DATA / "face.stl", tmp_path / "face.stl")
    moved = text.replace(str(DATA / "hopper.stl"), "hopper.stl").replace(
        str(DATA / "face.stl"), "face.stl"
    )
    (tmp_path / "moved.toml").write_text(moved)
    assert load_scene(tmp_path / "moved.toml").meshes[0].path == str(tmp_path / "hopper.stl")
    simple = example_scene(species=(Species("g", "glass", Constant(0.001)),))
    assert 'material = "glass"' in simple.save(tmp_path / "s.toml").read_text()
    assert load_scene(tmp_path / "s.toml") == simple


def test_bad_toml_names_the_file(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("domain = [1, 2\n")
    with pytest.raises(SceneError, match="bad.toml"):
        load_scene(bad)
    bad.write_text('name = "x"\n')
    with pytest.raises(SceneError, match="bad.toml"):
        load_scene(bad)
    bad.write_text(
        example_scene()
        .save(tmp_path / "ok.toml")
        .read_text()
        .replace('name = "grain"', 'name = "a;shell"')
    )
    with pytest.raises(DeckValueError, match="bad.toml"):
        load_scene(bad)


@pytest.mark.liggghts
def test_deck_runs_in_liggghts_unchanged(tmp_path):
    from granxr.simulation import run
    from granxr.simulation.runner import RunWarning

    scene = hopper_scene()
    # the 6 ms fill stage streams in fewer than the 300 grains asked for: said, not hidden
    with pytest.warns(RunWarning, match="inserted .* of the 300 particles"):
        result = run(scene, tmp_path / "hopper", progress=False)
    assert result.status == "short_insertion" and not result.ok and result.complete
    assert (tmp_path / "hopper" / "in.granxr").read_text() == scene.to_deck()
    log = result.log
    assert int(log["step"][-1]) == 5000 and int(log["Atoms"][-1]) > 50
    assert result.inserted == int(log["Atoms"][-1]) < 300 and result.lost == 0
    assert [p.name for p in result.outputs["particles"]][:2] == [
        "particles_fill.dump",
        "particles_flow_3000.vtk",
    ]
    assert [p.name for p in result.outputs["mesh"]] == [
        "mesh_flow_3000.vtk",
        "mesh_flow_4000.vtk",
        "mesh_flow_5000.vtk",
    ]
    assert [p.name for p in result.outputs["contacts"]] == ["contacts_flow.local"]


def test_outputs_continue_across_stages():
    out = Output("particles", 500)
    scene = example_scene(stages=(
        Stage("insert", 1000, outputs=(out,), name="a"),
        Stage("settle", 1000, outputs=(Output("particles", 250), Output("contacts", 500)), name="b"),  # noqa: E501
        Stage("run", 1000, outputs=(Output("particles", 250, columns=("id", "x", "y", "z")),),
              name="c"),
        Stage("run", 1000, name="d"),
    ))  # fmt: skip
    deck = scene.to_deck()
    assert deck.count("dump particles_a all custom 500 post/particles_a.dump") == 1
    assert "dump_modify particles_a every 250" in deck
    assert "undump particles_a" in deck and "undump contacts_b" in deck
    assert "dump particles_c all custom 250 post/particles_c.dump id x y z" in deck
    assert deck.index("undump particles_a") < deck.index("dump particles_c")
    assert "undump particles_c" in deck.split("# stage d")[1]
    from granxr.simulation.deck import output_files

    assert output_files(scene) == {"particles": ["post/particles_a.dump", "post/particles_c.dump"],
                                   "mesh": [], "contacts": ["post/contacts_b.local"],
                                   "bodies": []}  # fmt: skip


def _variant(kind):
    grain = params.glass.replace(youngs_modulus=5e6)
    disc = str(DATA / "face.stl")
    if kind == "rate-rotate-sjkr2-cdt":
        return example_scene(
            insertion=Insertion("rate", region=Box((-0.008, -0.008, 0.015), (0.008, 0.008, 0.028)),
                                count=60, rate=20000.0, insert_every=200),
            meshes=(Mesh("paddle", disc, scale=0.3, translate=(0.0, 0.0, -0.01),
                         motion=Motion("rotate", origin=(0, 0, 0), axis=(0, 0, 1), period=0.05)),),
            contact=Contact("hertz", cohesion="sjkr2", rolling="cdt"),
        )  # fmt: skip
    return example_scene(
        domain=Cylinder.from_bounds("z", (0.0, 0.0), 0.012, 0.0, 0.03),
        species=(Species("grain", grain, Lognormal(-6.9, 0.1)),),
        insertion=Insertion("pack", volume_fraction=0.1,
                            region=Cylinder.from_bounds("z", (0.0, 0.0), 0.009, 0.003, 0.027)),
        walls=(Wall("plane", "z", position=0.0), Wall("cylinder", "z", radius=0.012)),
        meshes=(Mesh("lid", disc, scale=0.5, translate=(0.0, 0.0, -0.01),
                     motion=Motion("linear", velocity=(0.0, 0.0, -0.05))),),
        contact=Contact("hooke", tangential="no_history"),
        stages=(Stage("insert", 2000, outputs=(Output("contacts", 1000),), name="fill"),),
    )  # fmt: skip


@pytest.mark.liggghts
@pytest.mark.parametrize("kind", ["rate-rotate-sjkr2-cdt", "pack-linear-lognormal-cylinder"])
def test_deck_variants_run_in_liggghts(tmp_path, kind):
    from granxr.simulation import run

    scene = _variant(kind)
    deck = scene.to_deck()
    result = run(scene, tmp_path, progress=False)
    atoms = int(result.log["Atoms"][-1])
    if kind.startswith("rate"):
        assert "insert/rate/region" in deck and "rotate origin" in deck and "sjkr2" in deck
        assert 0 < atoms <= 60
    else:
        assert "zcylinder 0.012 0.0 0.0" in deck and "linear 0.0 0.0 -0.05" in deck
        assert "volumefraction_region 0.1" in deck and deck.count("particletemplate") == 5
        assert atoms > 50
        assert "c_contacts[29]" in deck


# --------------------------------------------------------------------------- golden decks
# tests/data/decks/*.in were written by the deck writer before it was split into one function
# per deck section (mesh paths replaced by {DATA}); the decks must stay byte for byte the same.
DECKS = Path(__file__).parent / "data" / "decks"


def _stages_scene():
    return example_scene(stages=(
        Stage("insert", 1000, outputs=(Output("particles", 500),), name="a"),
        Stage("settle", 1000, outputs=(Output("particles", 250), Output("contacts", 500)), name="b"),  # noqa: E501
        Stage("run", 1000, outputs=(Output("particles", 250, columns=("id", "x", "y", "z")),),
              name="c"),
        Stage("run", 1000, name="d"),
    ))  # fmt: skip


def _golden_scene(name):
    from granxr.demo import demo_scene

    return {
        "example": example_scene,
        "hopper": hopper_scene,
        "hopper-prefix": hopper_scene,
        "rate-rotate-sjkr2-cdt": lambda: _variant("rate-rotate-sjkr2-cdt"),
        "pack-linear-lognormal-cylinder": lambda: _variant("pack-linear-lognormal-cylinder"),
        "stages": _stages_scene,
        "demo": demo_scene,
    }[name]()


@pytest.mark.parametrize(
    "name",
    [
        "example",
        "hopper",
        "hopper-prefix",
        "rate-rotate-sjkr2-cdt",
        "pack-linear-lognormal-cylinder",
        "stages",
        "demo",
    ],
)
def test_example_decks_are_byte_identical(name):
    prefix = "r1/" if name.endswith("-prefix") else ""
    deck = _golden_scene(name).to_deck(output_prefix=prefix)
    assert deck.replace(str(DATA), "{DATA}") == (DECKS / f"{name}.in").read_text()


def test_scene_toml_written_before_still_loads():
    # tests/data/decks/hopper.toml: hopper_scene() saved by the hand-written TOML writer
    back = load_scene(DECKS / "hopper.toml")
    assert back == hopper_scene()
    assert back.to_deck().replace(str(DATA), "{DATA}") == (DECKS / "hopper.in").read_text()


# --------------------------------------------------------------------------- one family of regions


def test_scene_takes_granxr_regions():
    import granxr.regions
    from granxr.simulation import scene as scene_module

    assert scene_module.Box is granxr.regions.Box
    assert scene_module.Cylinder is granxr.regions.Cylinder
    box = granxr.regions.Box([-0.01, -0.01, 0.0], [0.01, 0.01, 0.03])
    assert example_scene(domain=box).to_deck() == (DECKS / "example.in").read_text()
    assert example_scene(domain=box) == example_scene() and hash(example_scene(domain=box))
    # the analysis constructor (centre, radius, axis, height) works as well as from_bounds
    cyl = granxr.regions.Cylinder([0.0, 0.0, 0.015], 0.012, "z", 0.03)
    deck = _variant("pack-linear-lognormal-cylinder").replace(domain=cyl).to_deck()
    assert "region domain cylinder z 0.0 0.0 0.012 0.0 0.03 units box" in deck
    # the same region selects particles of the run's output
    assert box.contains_points([[0.0, 0.0, 0.01], [0.0, 0.0, 0.04]]).tolist() == [True, False]


@pytest.mark.parametrize(
    "region, match",
    [
        (lambda r: r.Sphere([0, 0, 0], 0.01), "must be a granxr.regions.Box or Cylinder"),
        (lambda r: r.Cylinder([0, 0, 0], 0.01, axis=[1, 1, 0], height=0.1), "along x, y or z"),
        (lambda r: r.Cylinder([0, 0, 0], 0.01, "z"), "finite height"),
        (lambda r: r.Cylinder([0, 0, 0], 0.0, "z", 0.1), "radius > 0"),
        (lambda r: r.Box([0, 0, 0], [1, 1, 1]) & r.Sphere([0, 0, 0], 1), "Box or Cylinder"),
    ],
)
def test_scene_refuses_regions_a_deck_cannot_write(region, match):
    import granxr.regions

    with pytest.raises(SceneError, match=match):
        example_scene(domain=region(granxr.regions))


def test_old_cylinder_constructor_gives_a_migration_error():
    migrate = r"Cylinder\.from_bounds\(dim, \(c1, c2\), radius, lo, hi\)"
    with pytest.raises(TypeError, match=migrate):
        Cylinder("z", (0, 0), 0.05, 0.0, 0.2)
    with pytest.raises(TypeError, match=migrate):
        Cylinder("z", (0, 0), 0.05)


def test_region_parameters_are_paths():
    scene = example_scene()
    assert scene.get_path("domain.hi") == (0.01, 0.01, 0.03)
    taller = scene.replace_path("domain.hi[2]", 0.05)
    assert taller.domain.hi.tolist() == [0.01, 0.01, 0.05] and scene.domain.hi[2] == 0.03
    assert "region domain block -0.01 0.01 -0.01 0.01 0.0 0.05 units box" in taller.to_deck()
    moved = scene.replace_path("insertion.region.lo", (-0.005, -0.005, 0.01))
    assert moved.insertion.region.lo.tolist() == [-0.005, -0.005, 0.01]
    cyl = hopper_scene().replace_path("domain.radius", 0.03)
    assert cyl.domain.axis_bounds() == ("z", (0.0, 0.0), -0.02, 0.085) and cyl.domain.radius == 0.03
    with pytest.raises(SceneError, match="no field 'radius'"):
        scene.replace_path("domain.radius", 0.1)
    with pytest.raises(SceneError, match=r"domain\.hi\[2\].*lo <= hi"):
        scene.replace_path("domain.hi[2]", -1.0)
    with pytest.raises(ValueError, match="read-only"):
        scene.domain.lo[0] = 1.0  # a scene's regions cannot change under it
