"""Start states (issue 15, item 1): a Scene that starts from a LIGGGHTS data file
(``read_data``) or a frame of a dump (written as a data file), checked against the scene's
species; real LIGGGHTS runs from a poured bed."""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest

import granxr
from granxr import params
from granxr.errors import FormatError, SceneError
from granxr.regions import Box
from granxr.simulation import run
from granxr.simulation.distributions import Constant
from granxr.simulation.scene import (
    Insertion,
    Output,
    Species,
    Stage,
    Wall,
    example_scene,
    load_scene,
)
from granxr.simulation.start import StartState, read_data_file
from granxr.testing import make_trajectory, write_dump

needs_liggghts = pytest.mark.skipif(shutil.which("liggghts") is None, reason="no LIGGGHTS")
COLUMNS = ("id", "type", "x", "y", "z", "vx", "vy", "vz", "omegax", "omegay", "omegaz",
           "radius", "mass")  # fmt: skip
OUT = (Output("particles", 500, columns=COLUMNS),)
BOX = "-0.01 0.01 xlo xhi\n-0.01 0.01 ylo yhi\n0.0 0.03 zlo zhi\n"


def data_file(path, rows, *, ntypes=1, box=BOX, velocities=None):
    text = f"t\n\n{len(rows)} atoms\n{ntypes} atom types\n\n{box}\nAtoms\n\n" + "\n".join(rows)
    if velocities is not None:
        text += "\n\nVelocities\n\n" + "\n".join(velocities)
    path.write_text(text + "\n")
    return path


def bed(**changes):
    """The example box, continued from a start state for 2000 steps."""
    return example_scene(insertion=None, stages=(Stage("run", 2000, outputs=OUT, name="go"),),
                         **changes)  # fmt: skip


ROWS = ["1 1 0.002 2500 0.0 0.0 0.001", "2 1 0.002 2500.0 0.005 0.0 0.004"]


def test_start_deck_reads_the_data_file_and_inserts_nothing(tmp_path):
    start = StartState.from_data(data_file(tmp_path / "a.data", ROWS))
    deck = bed(start=start).to_deck()
    assert f'read_data "{tmp_path / "a.data"}"' in deck.splitlines()
    assert "create_box" not in deck and "fix ins" not in deck and "unfix ins" not in deck
    assert "insertion_region" not in deck and "\nrun 2000\n" in deck
    assert read_data_file(start.path)["type"].tolist() == [1, 1]
    # the minimal deck keeps create_box
    assert "create_box 1 domain" in example_scene().to_deck()
    # with an insertion, its insert stage adds grains to the file's
    scene = example_scene(start=start, stages=(Stage("insert", 1000), Stage("run", 500)))
    assert "fix ins all insert/pack" in scene.to_deck() and "read_data" in scene.to_deck()


def test_start_scene_round_trips_through_toml(tmp_path):
    start = StartState.from_data(data_file(tmp_path / "a.data", ROWS))
    scene = bed(start=start)
    assert load_scene(scene.save(tmp_path / "s.toml")) == scene
    assert "insertion" not in scene.to_dict()
    assert "start" not in example_scene().to_dict()


def test_start_state_must_fit_the_scene(tmp_path):
    def fails(rows, match, scene=None, **kw):
        path = data_file(tmp_path / "x.data", rows, **kw)
        with pytest.raises(SceneError, match=match) as info:
            bed(start=StartState.from_data(path), **(scene or {}))
        assert str(path) in str(info.value)

    fails(ROWS, r"declares 2 atom types, the scene has 1", ntypes=2)
    # a steel wall is type 2: no species has it
    steel = {"walls": (Wall("plane", "z", position=0.0, material=params.steel),)}
    fails(["1 2 0.002 2500 0 0 0.001"], r"atom 1 has type 2, which is no species'",
          scene=steel, ntypes=2)  # fmt: skip
    fails(["1 1 0.002 2500 0 0 0.001", "7 1 0.002 1000 0 0 0.004"],
          r"atom 7 \(type 1\) has density 1000.0, species 'grain' 2500.0")  # fmt: skip
    fails(["1 1 0.003 2500 0 0 0.001"], r"atom 1 \(type 1\) has radius 0.0015")
    fails(ROWS, r"box along z is 0.0..0.04", box=BOX.replace("0.03 zlo", "0.04 zlo"))
    path = data_file(tmp_path / "ok.data", ROWS)
    with pytest.raises(SceneError, match="needs an insertion, or a start state"):
        bed()
    with pytest.raises(SceneError, match="an 'insert' stage needs Scene.insertion"):
        example_scene(insertion=None, start=StartState.from_data(path))
    two = (Species("cold", params.glass, Constant(0.001)),
           Species("hot", params.glass, Constant(0.001)))  # fmt: skip
    from granxr.simulation.scene import Heat

    with pytest.raises(SceneError, match="starts at one temperature"):
        bed(species=two, heat=Heat(1.0, 10.0, {"cold": 300.0, "hot": 400.0}),
            start=StartState.from_data(data_file(tmp_path / "2.data", ROWS, ntypes=2)))  # fmt: skip


def test_bad_data_files_name_the_file_and_line(tmp_path):
    with pytest.raises(SceneError, match=r"data file '.*nope.data' does not exist"):
        StartState.from_data(tmp_path / "nope.data")
    cases = [
        (["1 1 0.002 2500 0 0"], r"\(line 12\): an Atoms row .* found 6 values"),
        (["1 1 0.002 2500 0 0 x"], r"\(line 12\): not a number"),
        (["1 1 -0.002 2500 0 0 0"], r"\(line 12\): an atom needs diameter > 0"),
        (["1 3 0.002 2500 0 0 0"], r"\(line 12\): .*a type from 1 to 1"),
    ]
    for rows, match in cases:
        path = data_file(tmp_path / "bad.data", rows)
        with pytest.raises(FormatError, match=r"bad\.data " + match):
            StartState.from_data(path)
    path = data_file(tmp_path / "bad.data", ROWS, velocities=["1 0 0 0"])
    with pytest.raises(FormatError, match=r"line 17\): a Velocities row"):
        StartState.from_data(path)
    path.write_text("t\n\n3 atoms\n1 atom types\n" + BOX + "\nAtoms\n\n" + "\n".join(ROWS))
    with pytest.raises(FormatError, match="says 3 atoms, the Atoms section has 2"):
        StartState.from_data(path)
    path.write_text("t\n\n2 atoms\n1 atom types\n" + BOX + "\nMasses\n\n1 1.0\n")
    with pytest.raises(FormatError, match=r"\(line 9\): section 'Masses' is not read"):
        StartState.from_data(path)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_from_dump_writes_the_frame_exactly(tmp_path, seed):
    ds = make_trajectory(n_particles=20, n_frames=3, seed=seed, n_types=1,
                         columns=("type", "x", "y", "z", "vx", "vy", "vz", "radius",
                                  "mass"))  # fmt: skip
    dump = write_dump(ds, tmp_path / "t.dump")
    start = StartState.from_dump(dump, tmp_path / "t.data", frame=1)
    assert (start.dump, start.frame, start.natoms) == (str(dump), 1, 20)
    data = read_data_file(start.path)
    frame = granxr.open_trajectory(dump).isel(frame=1).load()
    np.testing.assert_array_equal(data["id"], frame.particle.values)
    np.testing.assert_array_equal(data["diameter"], 2 * frame.radius.values)
    volume = np.pi / 6 * data["diameter"] ** 3
    np.testing.assert_allclose(data["density"] * volume, frame.mass.values, rtol=1e-12)
    text = Path(start.path).read_text()
    rows = [r.split() for r in text.split("Atoms\n\n")[1].split("\n\nVelocities")[0].splitlines()]
    np.testing.assert_array_equal([float(r[6]) for r in rows], frame.z.values)
    with pytest.raises(FormatError, match=r"t\.dump: frame 3 is out of range \(3 frames\)"):
        StartState.from_dump(dump, tmp_path / "u.data", frame=3)


def test_from_dump_needs_its_columns(tmp_path):
    ds = make_trajectory(n_particles=4, n_frames=2, seed=0, n_types=1)
    dump = write_dump(ds, tmp_path / "t.dump", columns=["id", "type", "x", "y", "z", "radius"])
    with pytest.raises(FormatError, match=r"t\.dump frame 1: a start state needs the column "
                                          r"mass \(or density=...\)"):  # fmt: skip
        StartState.from_dump(dump, tmp_path / "t.data")
    start = StartState.from_dump(dump, tmp_path / "t.data", density=2500.0)
    assert read_data_file(start.path)["density"].tolist() == [2500.0] * 4
    dump = write_dump(ds, tmp_path / "n.dump", columns=["id", "x", "y", "z", "radius"])
    with pytest.raises(FormatError, match=r"n\.dump frame 1: a start state needs the column type"):
        StartState.from_dump(dump, tmp_path / "n.data", density=2500.0)


@pytest.fixture(scope="module")
def poured(tmp_path_factory):
    """The example pour, settled (50 grains, 8000 steps), with every column a start state
    uses."""
    scene = example_scene(stages=(Stage("insert", 8000, outputs=OUT, name="fill"),))
    return run(scene, tmp_path_factory.mktemp("pour") / "run", progress=False)


@needs_liggghts
def test_a_run_starts_from_the_last_frame_of_a_dump(poured, tmp_path):
    dump = poured.outputs["particles"][0]
    start = StartState.from_dump(dump, tmp_path / "bed.data")
    result = run(bed(start=start), tmp_path / "go", progress=False)
    assert result.status == "ok", result.error
    assert "read_data" in result.deck.read_text()
    ds = result.open()["particles"]
    last = granxr.open_trajectory(dump).isel(frame=-1).load()
    first = ds.isel(frame=0).load()
    assert int(ds.timestep[0]) == 0 and int(ds.natoms[-1]) == 50 and result.lost == 0
    # step 0 of the new run is the frame: the same grains, positions, velocities, sizes
    for name in ("x", "y", "z", "vx", "vz", "omegax", "radius", "type"):
        np.testing.assert_array_equal(first[name].values, last[name].values, err_msg=name)
    np.testing.assert_allclose(first.mass.values, last.mass.values, rtol=1e-5)
    assert float(abs(ds.z.isel(frame=-1) - first.z).max()) > 0  # and it moves on


@needs_liggghts
def test_a_start_state_with_an_insertion_adds_grains(poured, tmp_path):
    start = StartState.from_dump(poured.outputs["particles"][0], tmp_path / "bed.data")
    # LIGGGHTS' insert/pack counts the grains already in its region: above the bed, none
    assert read_data_file(start.path)["type"].size == 50
    bed_top = granxr.open_trajectory(poured.outputs["particles"][0]).z.isel(frame=-1).max()
    assert float(bed_top) < 0.014
    more = Insertion("pack", region=Box((-0.008, -0.008, 0.015), (0.008, 0.008, 0.028)), count=20)
    scene = example_scene(start=start, insertion=more, restart_at_stage_ends=True, stages=(
        Stage("insert", 1000, outputs=OUT, name="top"),
        Stage("run", 1000, outputs=OUT, name="rest"),
        Stage("run", 500, outputs=OUT, name="end"),
    ))  # fmt: skip
    result = run(scene, tmp_path / "top", progress=False)
    assert result.status == "ok", result.error
    assert (result.inserted, result.requested, int(result.atoms[-1])) == (20, 20, 70)
    # a start-state run continues from its restart files like any other (no read_data)
    from granxr.simulation.restart import restart_deck, restart_files

    step, path = restart_files(result.workdir)[1]
    deck = restart_deck(scene, path, step)
    assert step == 2000 and "read_data" not in deck and "read_restart" in deck
