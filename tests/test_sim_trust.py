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
        species=(Species("grain", params.glass, Constant(0.001)),), walls=walls, dt="auto",
        stages=(Stage("insert", 2000, outputs=(Output("particles", 1000),), name="fill"),),
    )


def test_hard_particles_only_when_a_material_needs_it():
    assert "hard_particles" not in example_scene().to_deck()
    assert "soft_particles" not in example_scene().to_deck()
    deck = _stiff_scene().to_deck()
    assert deck.count("hard_particles yes\n") == 1
    assert deck.index("hard_particles yes") < deck.index("pair_style")
    # a stiff wall alone needs it too
    steel_wall = example_scene(walls=(Wall("plane", "z", position=0.0, material=params.steel),),
                               dt="auto")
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
