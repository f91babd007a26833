"""Simulations you can trust (issue 14): stiff materials run, a run owns its output, lost
particles and short insertions are reported, saved scenes run from anywhere, names are
checked token by token."""

from __future__ import annotations

from pathlib import Path

import pytest

from granxr import params
from granxr.errors import DeckValueError
from granxr.simulation.scene import Constant, Mesh, Output, Species, Stage, Wall, example_scene

DATA = Path(__file__).parent / "data" / "sim"


# --------------------------------------------------------------------------- stiff materials


def _stiff_scene():
    walls = (Wall("plane", "z", position=0.0, material=params.steel),
             *(Wall("plane", a, position=p, material=params.steel)
               for a in "xy" for p in (-0.01, 0.01)))  # fmt: skip
    return example_scene(
        species=(Species("grain", params.glass, Constant(0.001)),),
        walls=walls,
        dt="auto",
        stages=(Stage("insert", 2000, outputs=(Output("particles", 1000),), name="fill"),),
    )


def test_hard_particles_only_when_a_material_needs_it():
    assert "hard_particles" not in example_scene().to_deck()
    assert "soft_particles" not in example_scene().to_deck()
    deck = _stiff_scene().to_deck()
    assert deck.count("hard_particles yes\n") == 1
    assert deck.index("hard_particles yes") < deck.index("pair_style")
    # a stiff wall alone needs it too
    steel_wall = example_scene(
        walls=(Wall("plane", "z", position=0.0, material=params.steel),), dt="auto"
    )
    assert "hard_particles yes" in steel_wall.to_deck()
    soft = example_scene(species=(Species("g", params.organic.replace(youngs_modulus=1e6),
                                          Constant(0.001)),))  # fmt: skip
    assert "soft_particles yes" in soft.to_deck() and "hard_particles" not in soft.to_deck()


@pytest.mark.liggghts
def test_glass_particles_and_steel_walls_run(tmp_path):
    from granxr.simulation.runner import execute_run, run

    scene = _stiff_scene()
    # without the line LIGGGHTS refuses the bundled materials (what this guards against)
    bare = scene.to_deck().replace("hard_particles yes\n", "")
    refused = execute_run(bare, tmp_path / "bare", progress=False)
    assert refused.status == "failed" and "hard_particles yes" in refused.error
    result = run(scene, tmp_path / "run", progress=False)
    assert result.status == "ok" and result.ok
    assert int(result.log.Atoms[-1]) == 50 and int(result.log.step[-1]) == 2000


# --------------------------------------------------------------------------- names


@pytest.mark.parametrize(
    "make",
    [
        lambda: Species("seashell", params.glass, Constant(0.001)),
        lambda: Species("include_fines", params.glass, Constant(0.001)),
        lambda: Species("pythonic", params.glass, Constant(0.001)),
        lambda: example_scene(name="shellfish"),
    ],
)
def test_innocent_names_pass(make):
    make()


def test_a_mesh_under_a_folder_named_include_runs_into_the_deck(tmp_path):
    folder = tmp_path / "include" / "shell"
    folder.mkdir(parents=True)
    stl = folder / "hopper.stl"
    stl.write_bytes((DATA / "hopper.stl").read_bytes())
    deck = example_scene(meshes=(Mesh("hopper", str(stl)),)).to_deck()
    assert f'file "{stl}"' in deck


@pytest.mark.parametrize(
    "make",
    [
        lambda: Mesh("m", "x.stl shell rm -rf /"),
        lambda: Mesh("m", "x.stl\nrun 10"),
        lambda: Mesh("m", "x.stl include evil.in"),
        lambda: Mesh("m", "x.stl\tInclude evil.in"),
        lambda: Species("python", params.glass, Constant(0.001)),
        lambda: Species("a\nshell", params.glass, Constant(0.001)),
        lambda: example_scene(name="include"),
    ],
)
def test_real_injections_are_still_refused(make):
    with pytest.raises(DeckValueError):
        make()


# --------------------------------------------------------------------------- saved scenes


def test_saved_mesh_paths_relative_under_the_folder_else_absolute(tmp_path):
    from granxr.simulation.scene import load_scene

    inside = tmp_path / "project" / "meshes"
    inside.mkdir(parents=True)
    (inside / "disc.stl").write_bytes((DATA / "face.stl").read_bytes())
    scene = example_scene(meshes=(Mesh("disc", str(inside / "disc.stl"), scale=0.3),
                                  Mesh("face", str(DATA / "face.stl"), wall=False)))  # fmt: skip
    text = scene.save(tmp_path / "project" / "scene.toml").read_text()
    assert 'path = "meshes/disc.stl"' in text
    assert f'path = "{DATA / "face.stl"}"' in text
    assert load_scene(tmp_path / "project" / "scene.toml") == scene
    # the folder moved whole still loads; the absolute path still points at the same file
    (tmp_path / "project").rename(tmp_path / "moved")
    moved = load_scene(tmp_path / "moved" / "scene.toml")
    assert moved.meshes[0].path == str(tmp_path / "moved" / "meshes" / "disc.stl")
    assert moved.meshes[1].path == str(DATA / "face.stl")


@pytest.mark.liggghts
def test_a_saved_scene_runs_again_from_another_directory(tmp_path):
    import subprocess
    import sys

    project = tmp_path / "project"
    (project / "meshes").mkdir(parents=True)
    (project / "meshes" / "disc.stl").write_bytes((DATA / "face.stl").read_bytes())
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    code = (
        "from granxr.simulation.scene import Mesh, Stage, Output, example_scene\n"
        "s = example_scene(meshes=(Mesh('disc', 'meshes/disc.stl', scale=0.3),),\n"
        "    stages=(Stage('insert', 500, outputs=(Output('particles', 250),), name='fill'),))\n"
        "s.save('scene.toml')\n"
    )
    subprocess.run([sys.executable, "-c", code], cwd=project, check=True)  # a relative path
    granxr = [sys.executable, "-m", "granxr", "run", "--no-progress"]
    first = subprocess.run([*granxr, "project/scene.toml", "--workdir", "runs/serial"],
                           cwd=tmp_path, capture_output=True, text=True)  # fmt: skip
    assert first.returncode == 0, first.stderr
    saved = tmp_path / "runs" / "serial" / "scene.toml"
    assert str(project / "meshes" / "disc.stl") in saved.read_text()  # outside: absolute
    again = subprocess.run([*granxr, str(saved), "--workdir", "again"], cwd=elsewhere,
                           capture_output=True, text=True)  # fmt: skip
    assert again.returncode == 0, again.stderr
    deck = (elsewhere / "again" / "in.granxr").read_text()
    assert f'file "{project / "meshes" / "disc.stl"}"' in deck


# --------------------------------------------------------------------------- run status

POUR = (Stage("insert", 1000, outputs=(Output("particles", 500),), name="fill"),)


def _pour(count, **changes):
    from granxr.simulation.scene import Box, Insertion

    region = Box((-0.008, -0.008, 0.002), (0.008, 0.008, 0.028))
    return example_scene(insertion=Insertion("pack", region=region, count=count), stages=POUR,
                         **changes)  # fmt: skip


def _lost_scene():
    # dt = 5e-4 s is far above the Rayleigh time: the grains fly through the walls
    return _pour(300, dt=5e-4)


@pytest.mark.liggghts
def test_lost_particles_are_not_ok(tmp_path):
    from granxr.simulation.runner import RunWarning, execute_run, is_complete, run, run_record

    scene = _lost_scene()
    with pytest.warns(UserWarning, match="unsafe"):  # the deck writer says why
        result = execute_run(scene, tmp_path / "a", progress=False)
    assert result.status == "lost_particles" and not result.ok and result.complete
    assert result.inserted == 300 and result.lost == 300 and int(result.atoms[-1]) == 0
    assert result.atoms.dims == ("step",) and int(result.atoms.step[-1]) == 1000
    assert "lost 300 particles" in result.error
    assert run_record(tmp_path / "a")["status"] == "lost_particles"
    assert not is_complete(tmp_path / "a")
    with pytest.warns(UserWarning) as caught:
        again = run(scene, tmp_path / "b", progress=False)  # returns, and warns
    assert again.status == "lost_particles"
    assert any(isinstance(w.message, RunWarning) for w in caught)
    with pytest.raises(Exception, match="lost 300 particles"):
        again.raise_for_status()


@pytest.mark.liggghts
def test_short_insertion_is_not_ok_and_keeps_the_warning(tmp_path):
    from granxr.simulation.runner import execute_run

    result = execute_run(_pour(1000), tmp_path, progress=False)  # ~480 fit in the region
    assert result.status == "short_insertion" and not result.ok and result.complete
    assert 0 < result.inserted < 1000 and result.requested == 1000 and result.lost == 0
    assert int(result.atoms[-1]) == result.inserted
    assert any("Less insertions than requested" in w for w in result.warnings)
    assert all(w.startswith("WARNING") for w in result.warnings)
    ok = execute_run(_pour(100), tmp_path / "ok", progress=False)
    assert ok.status == "ok" and ok.inserted == 100 and ok.lost == 0


@pytest.mark.liggghts
def test_a_sweep_shows_lost_runs_and_a_resume_does_not_call_them_cached(tmp_path):
    from granxr.simulation import sweep
    from granxr.simulation.runner import MARKER

    root = tmp_path / "runs"
    with pytest.warns(UserWarning, match="unsafe"):
        tree = sweep(_pour(300), {"dt": [1e-5, 5e-4]}, root=root, progress=False)
    assert list(tree.ds.status.values) == ["ok", "lost_particles"]
    assert "lost 300 particles" in str(tree.ds.error.values[1])
    assert float(tree["final"].ds.Atoms.values[1]) == 0  # shown, with its status
    stamp = (root / "dt=0.0005" / MARKER).stat().st_mtime_ns
    with pytest.warns(UserWarning, match="unsafe"):
        again = sweep(_pour(300), {"dt": [1e-5, 5e-4]}, root=root, progress=False)
    assert list(again.ds.status.values) == ["cached", "lost_particles"]
    assert (root / "dt=0.0005" / MARKER).stat().st_mtime_ns != stamp  # it ran again


# --------------------------------------------------------------------------- reruns


def _vtk_scene(steps):
    out = Output("particles", 500, format="vtk", columns=("id", "type", "x", "y", "z", "radius"))
    return example_scene(stages=(Stage("insert", steps, outputs=(out,), name="fill"),))


@pytest.mark.liggghts
def test_a_shorter_rerun_in_the_same_directory_ingests_only_its_own_steps(tmp_path):
    import xarray as xr

    from granxr.simulation.ingestion import ingest
    from granxr.simulation.runner import run

    d = tmp_path / "run"
    (d / "post").mkdir(parents=True)
    (d / "post" / "notes.txt").write_text("not an output")
    long = run(_vtk_scene(3000), d, progress=False)
    assert long.outputs["particles"][-1].name == "particles_fill_3000.vtk"
    short = run(_vtk_scene(1000), d, progress=False)
    steps = [0, 500, 1000]
    written = [f"particles_fill_{s}.vtk" for s in steps]
    written += [f"particles_fill_boundingBox_{s}.vtk" for s in steps]  # custom/vtk writes both
    assert sorted(p.name for p in (d / "post").iterdir()) == sorted(["notes.txt", *written])
    assert short.open()["particles"].timestep.values.tolist() == steps
    out = ingest(d, tmp_path / "run.nc", progress=False)
    with xr.open_datatree(out) as tree:
        assert tree["particles"].timestep.values.tolist() == steps


def test_a_deck_that_dumps_outside_its_run_directory_is_refused(tmp_path):
    from granxr.errors import SimulationError
    from granxr.simulation.runner import execute_run, prepare_workdir

    deck = example_scene().to_deck().replace("post/particles_fill.dump", "../elsewhere.dump")
    with pytest.raises(SimulationError, match="outside the run directory"):
        prepare_workdir(tmp_path / "run", deck)
    with pytest.raises(SimulationError, match="outside the run directory"):
        execute_run(deck, tmp_path / "run", progress=False)
    # a raw deck's own dumps (a variable in the name included) are removed before it runs
    (tmp_path / "run" / "post" / "d_7_100.txt").write_text("old")
    (tmp_path / "run" / "post" / "keep.txt").write_text("mine")
    prepare_workdir(tmp_path / "run", "dump d all custom 100 post/d_${seed}_*.txt id x\n")
    assert sorted(p.name for p in (tmp_path / "run" / "post").iterdir()) == ["keep.txt"]


@pytest.mark.liggghts
def test_changing_nprocs_reruns_and_the_record_names_the_executables(tmp_path):
    import json
    import os
    import shutil

    from granxr.simulation import sweep
    from granxr.simulation.runner import MARKER, is_complete

    root = tmp_path / "runs"
    scene = _pour(50)
    first = sweep(scene, {"seed": [3]}, root=root, progress=False)
    assert list(first.ds.status.values) == ["ok"]
    record = json.loads((root / "seed=3" / MARKER).read_text())
    assert record["nprocs"] == 1 and record["mpirun"] is None
    assert record["liggghts"] == os.path.realpath(shutil.which("liggghts"))
    deck = scene.replace(seed=3).to_deck()
    assert is_complete(root / "seed=3", deck, nprocs=1)
    assert not is_complete(root / "seed=3", deck, nprocs=2)
    two = sweep(scene, {"seed": [3]}, root=root, nprocs_per_run=2, progress=False)
    assert list(two.ds.status.values) == ["ok"]  # rerun, not cached
    assert json.loads((root / "seed=3" / MARKER).read_text())["nprocs"] == 2
    again = sweep(scene, {"seed": [3]}, root=root, nprocs_per_run=2, progress=False)
    assert list(again.ds.status.values) == ["cached"]
    # a record made with another LIGGGHTS binary does not count
    record = json.loads((root / "seed=3" / MARKER).read_text())
    (root / "seed=3" / MARKER).write_text(json.dumps({**record, "liggghts": "/other/liggghts"}))
    assert not is_complete(root / "seed=3", deck, nprocs=2)


@pytest.mark.liggghts
def test_ingest_marks_a_run_that_is_not_ok(tmp_path):
    import xarray as xr

    from granxr.simulation.ingestion import ingest
    from granxr.simulation.runner import execute_run

    with pytest.warns(UserWarning, match="unsafe"):
        lost = execute_run(_lost_scene(), tmp_path / "lost", progress=False)
    assert lost.status == "lost_particles"
    with xr.open_datatree(ingest(lost.workdir, tmp_path / "lost.nc", progress=False)) as tree:
        assert tree.attrs["granxr_run_status"] == "lost_particles"
        assert "lost 300 particles" in tree.attrs["granxr_run_error"]
    short = execute_run(_pour(1000), tmp_path / "short", progress=False)
    with xr.open_datatree(ingest(short.workdir, tmp_path / "short.nc", progress=False)) as tree:
        assert tree.attrs["granxr_run_status"] == "short_insertion"
        assert "Less insertions than requested" in tree.attrs["granxr_run_warnings"]
    ok = execute_run(_pour(50), tmp_path / "ok", progress=False)
    with xr.open_datatree(ingest(ok.workdir, tmp_path / "ok.nc", progress=False)) as tree:
        assert tree.attrs["granxr_run_status"] == "ok"
        assert "granxr_run_warnings" not in tree.attrs
    # a run that stopped on an error leaves no record: its partial output is "incomplete"
    bad = example_scene().to_deck().replace("run 3000", "run 3000\nfrobnicate 1")
    failed = execute_run(bad, tmp_path / "failed", progress=False)
    assert failed.status == "failed"
    with xr.open_datatree(ingest(failed.workdir, tmp_path / "f.nc", progress=False)) as tree:
        assert tree.attrs["granxr_run_status"] == "incomplete"
