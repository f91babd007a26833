"""Restarts and continuation (issue 15, item 1): restart files every N steps and at stage
ends, continue_run after a run, resume_run of a run that died, open_run over the parts;
real LIGGGHTS runs compared with uninterrupted ones."""

from __future__ import annotations

import dataclasses
import json
import shutil

import numpy as np
import pytest

from granxr.errors import DeckValueError, SimulationError
from granxr.simulation import run
from granxr.simulation.restart import (
    continue_run,
    open_run,
    restart_deck,
    restart_files,
    resume_point,
    resume_run,
)
from granxr.simulation.runner import PARTS, execute_run, prepare_workdir
from granxr.simulation.scene import Output, Stage, example_scene

needs_liggghts = pytest.mark.skipif(shutil.which("liggghts") is None, reason="no LIGGGHTS")
OUT = (Output("particles", 500, columns=("id", "x", "y", "z", "vx", "vy", "vz")),)


def staged(**changes):
    """fill, settle (weaker gravity, smaller dt), last, more: 4000 steps."""
    return example_scene(stages=(
        Stage("insert", 1000, outputs=OUT, name="fill"),
        Stage("settle", 1000, outputs=OUT, name="settle", gravity=(0, 0, -5), dt=5e-6),
        Stage("run", 1000, outputs=OUT, name="last"),
        Stage("run", 1000, outputs=OUT, name="more", gravity=(0, 0, -9.81)),
    ), **changes)  # fmt: skip


def died_before(scene, stage: str, workdir):
    """Run ``scene`` so that LIGGGHTS fails just before ``stage`` (as a killed run: its
    outputs so far, no record), with the scene saved as a run of it would."""
    deck = scene.to_deck()
    marker = f"# stage {stage}:"
    assert marker in deck
    result = execute_run(deck.replace(marker, "run 10 upto nonsense\n" + marker), workdir,
                         progress=False)  # fmt: skip
    assert result.status == "failed"
    scene.save(result.workdir / "scene.toml")
    (result.workdir / "in.granxr").write_text(deck)  # what a run of the scene had
    return result.workdir


def test_restart_deck_lines():
    plain = example_scene().to_deck()
    assert "restart" not in plain
    every = example_scene(restart_every=500).to_deck()
    assert "\nrestart 500 post/restart.*\n" in every and "write_restart" not in every
    ends = staged(restart_at_stage_ends=True).to_deck()
    for name in ("fill", "settle", "last", "more"):
        block = ends.split(f"# stage {name}:")[1].split("# stage ")[0]
        assert block.rstrip().endswith(f"write_restart post/restart_{name}.restart")


def test_restart_deck_refuses_a_step_in_the_insertion(tmp_path):
    restart = tmp_path / "r.restart"
    restart.write_bytes(b"")
    with pytest.raises(DeckValueError, match="insert"):
        restart_deck(staged(), restart, 500)
    with pytest.raises(DeckValueError, match="cannot continue"):
        restart_deck(staged(), restart, 4000)


def test_restart_deck_replays_earlier_stage_actions(tmp_path):
    restart = tmp_path / "r.restart"
    restart.write_bytes(b"")
    deck = restart_deck(staged(restart_every=500), restart, 2500)
    replay, rest = deck.split("# stage last:")
    assert "create_box" not in deck and "insert/pack" not in deck
    assert f'read_restart "{restart}"' in replay
    # settle's actions (before the restart step) are replayed, without its run
    assert "timestep 5e-06" in replay and "fix gravity all gravity 5.0" in replay
    assert "run 500" in rest and "run 1000" in rest  # the rest of "last", then "more"
    assert deck.count("\nrun ") == 2
    assert deck.count("restart 500 post/restart.*") == 1


def test_prepare_workdir_removes_stale_restarts(tmp_path):
    deck = staged(restart_every=500, restart_at_stage_ends=True).to_deck()
    (tmp_path / "post").mkdir()
    for name in ("restart.1500", "restart_fill.restart", "notes.txt"):
        (tmp_path / "post" / name).write_text("old")
    (tmp_path / PARTS).write_text("[]")
    prepare_workdir(tmp_path, deck)
    assert sorted(p.name for p in (tmp_path / "post").iterdir()) == ["notes.txt"]
    assert not (tmp_path / PARTS).exists()


@needs_liggghts
def test_continue_run_matches_one_long_run(tmp_path):
    scene = example_scene(restart_at_stage_ends=True)
    first = run(scene, tmp_path / "a", progress=False)
    part = continue_run(first.workdir, 1000, progress=False)
    assert part.status == "ok" and part.workdir == tmp_path / "a" / "part-1"
    assert [s for s, _ in restart_files(first.workdir)] == [3000, 4000]
    part2 = continue_run(first.workdir, 500, progress=False)
    assert part2.workdir.name == "part-2"
    ds = open_run(first.workdir)["particles"]
    steps = ds.timestep.values
    assert steps.tolist() == list(range(0, 4501, 500))  # one trajectory, no step twice
    # the same 4500 steps in one run
    fill = scene.stages[0]
    straight = example_scene(
        stages=(
            fill,
            Stage("run", 1000, outputs=fill.outputs, name="b"),
            Stage("run", 500, outputs=fill.outputs, name="c"),
        )
    )
    ref = run(straight, tmp_path / "b", progress=False).open()["particles"]
    assert ref.timestep.values.tolist() == steps.tolist()
    np.testing.assert_allclose(ds.z.values, ref.z.values, rtol=0, atol=1e-12)
    np.testing.assert_allclose(ds.vz.values, ref.vz.values, rtol=0, atol=1e-12)


@needs_liggghts
def test_continue_run_needs_a_restart_at_the_end(tmp_path):
    d = run(example_scene(restart_every=700), tmp_path / "a", progress=False).workdir
    with pytest.raises(SimulationError, match="no restart file at its last step"):
        continue_run(d, 100)
    dead = died_before(staged(restart_at_stage_ends=True), "more", tmp_path / "dead")
    with pytest.raises(SimulationError, match="did not complete"):
        continue_run(dead, 100)


@needs_liggghts
def test_resume_a_run_that_died(tmp_path):
    scene = staged(restart_every=500)
    ref = run(scene, tmp_path / "ref", progress=False).open()["particles"]
    dead = died_before(scene, "more", tmp_path / "dead")
    step, path = resume_point(dead)
    # the log reached step 3000: the newest restart it went past is 2500 (in "last")
    assert (step, path.name) == (2500, "restart.2500")
    part = resume_run(dead, progress=False)
    assert part.status == "ok" and part.workdir == dead / "part-1"
    assert json.loads((dead / PARTS).read_text())[0]["step"] == 2500
    assert resume_point(dead) is None  # complete now
    with pytest.raises(SimulationError, match="nothing to resume"):
        resume_run(dead)
    ds = open_run(dead)["particles"]
    assert ds.timestep.values.tolist() == ref.timestep.values.tolist()
    # resumed, with settle's dt and gravity replayed: the same trajectory as one run
    np.testing.assert_allclose(ds.z.values, ref.z.values, rtol=0, atol=1e-12)
    np.testing.assert_allclose(ds.vx.values, ref.vx.values, rtol=0, atol=1e-12)


@needs_liggghts
def test_a_run_that_died_while_inserting_is_not_resumable(tmp_path):
    scene = example_scene(restart_every=500, stages=(
        Stage("insert", 1000, outputs=OUT, name="fill"),
        Stage("insert", 1000, outputs=OUT, name="fill2"),
        Stage("run", 500, outputs=OUT, name="after"),
    ))  # fmt: skip
    dead = died_before(scene, "fill2", tmp_path / "dead")
    assert resume_point(dead) is None  # restarts at 500 and 1000: inside the insertion
    with pytest.raises(SimulationError, match="nothing to resume"):
        resume_run(dead)


@needs_liggghts
def test_resume_keeps_mesh_motion(tmp_path):
    # the piston of test_sim_staged: pressed, stopped, shaken; the run dies before the shake
    # and resumes from step 3000 (motion started and stopped before it, replayed)
    from test_sim_staged import piston_scene

    scene = piston_scene().replace(restart_every=500)
    ref = run(scene, tmp_path / "ref", progress=False).open()["meshes/walls"]
    dead = died_before(scene, "shake", tmp_path / "dead")
    assert resume_point(dead)[0] == 3000
    assert resume_run(dead, progress=False).status == "ok"
    mesh = open_run(dead)["meshes/walls"]
    assert mesh.timestep.values.tolist() == ref.timestep.values.tolist()
    np.testing.assert_allclose(mesh.points.values, ref.points.values, rtol=0, atol=1e-12)


def test_restart_deck_refuses_extra_commands_before_the_step(tmp_path):
    restart = tmp_path / "r.restart"
    restart.write_bytes(b"")
    scene = staged()
    stages = list(scene.stages)
    if "extra_commands" not in {f.name for f in dataclasses.fields(Stage)}:
        pytest.skip("Stage.extra_commands is not there")
    stages[1] = dataclasses.replace(stages[1], extra_commands=("compute ke1 all ke",))
    with pytest.raises(DeckValueError, match="extra commands"):
        restart_deck(scene.replace(stages=tuple(stages)), restart, 2500)
    # in the stage being resumed (or later) they are written as usual
    deck = restart_deck(scene.replace(stages=tuple(stages)), restart, 1500)
    assert "compute ke1 all ke" in deck


@needs_liggghts
def test_resume_before_a_stage_insertion(tmp_path):
    # the layered scene of test_sim_staged dies before its last stage: it resumes from step
    # 9000 (10500 lies inside fines_rain, which inserts) and rains the fines in again. The
    # particle templates' random state is not in the restart file, so the fines are placed
    # otherwise than in one uninterrupted run: same counts and species, other positions.
    from test_sim_staged import layered_scene

    scene = layered_scene().replace(restart_every=1500)
    ref = run(scene, tmp_path / "ref", progress=False).open()["particles"]
    dead = died_before(scene, "settle", tmp_path / "dead")
    assert resume_point(dead)[0] == 9000  # 10500 is inside fines_rain, which inserts
    part = resume_run(dead, progress=False)
    assert part.status == "ok"
    assert "fix ins_fines_rain" in (part.workdir / "in.granxr").read_text()
    ds = open_run(dead)["particles"]
    assert ds.timestep.values.tolist() == ref.timestep.values.tolist()
    before = ds.timestep.values <= 9000
    np.testing.assert_allclose(ds.z.values[before], ref.z.values[before], rtol=0, atol=1e-12)
    assert (ds.type.isel(frame=-1).values == ref.type.isel(frame=-1).values).all()
    assert int(ds.z.isel(frame=-1).notnull().sum()) == 90


@needs_liggghts
def test_resume_refuses_another_deck(tmp_path):
    scene = staged(restart_every=500)
    dead = died_before(scene, "more", tmp_path / "dead")
    scene.replace(seed=99).save(dead / "scene.toml")  # the scene changed since
    with pytest.raises(SimulationError, match="is not the deck of"):
        resume_run(dead)
