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
from granxr.simulation.runner import PARTS, execute_run, prepare_workdir, run_record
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
    assert (part.inserted, part.requested, part.lost, int(part.atoms.step[-1])) == (
        50, 50, 0, 4000)  # fmt: skip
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
    # the counts are the whole run's: its insertion before it died, atoms from step 0
    assert (part.inserted, part.requested, part.lost) == (50, 50, 0)
    assert int(part.atoms.step[0]) == 0 and int(part.atoms.step[-1]) == 4000
    assert run_record(part.workdir)["inserted"] == 50
    assert resume_point(dead) is None  # complete now
    with pytest.raises(SimulationError, match="nothing to resume"):
        resume_run(dead)
    ds = open_run(dead)["particles"]
    assert ds.timestep.values.tolist() == ref.timestep.values.tolist()
    # resumed, with settle's dt and gravity replayed: the same trajectory as one run
    np.testing.assert_allclose(ds.z.values, ref.z.values, rtol=0, atol=1e-12)
    np.testing.assert_allclose(ds.vx.values, ref.vx.values, rtol=0, atol=1e-12)


@needs_liggghts
def test_a_resumed_run_that_lost_grains_before_its_restart_is_not_ok(tmp_path):
    # "cut" deletes the grains above z = 4 mm (the count drops) before the restart at 2000;
    # the part alone keeps every grain it read, the whole run did not
    cut = ("region top block -0.01 0.01 -0.01 0.01 0.004 0.03", "delete_atoms region top")
    scene = example_scene(restart_every=500, stages=(
        Stage("insert", 1000, outputs=OUT, name="fill"),
        Stage("run", 500, outputs=OUT, name="cut", extra_commands=cut),
        Stage("run", 1000, outputs=OUT, name="last"),
        Stage("run", 500, outputs=OUT, name="more"),
    ))  # fmt: skip
    dead = died_before(scene, "more", tmp_path / "dead")
    assert resume_point(dead)[0] == 2000
    part = resume_run(dead, progress=False)
    left = int(part.atoms[-1])
    assert 0 < left < 50 and int(part.atoms.step[0]) == 0
    assert (part.inserted, part.requested, part.lost) == (50, 50, 50 - left)
    assert part.status == "lost_particles" and not part.ok and part.complete
    assert f"lost {50 - left} particles" in part.error
    assert run_record(part.workdir)["status"] == "lost_particles"
    # the part's own log shows no loss: the judgement is the whole run's
    from granxr.simulation.runner import _counts

    assert _counts(part.workdir / "log.liggghts", None)["lost"] == 0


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


def test_restart_deck_gives_again_what_extra_commands_define(tmp_path):
    restart = tmp_path / "r.restart"
    restart.write_bytes(b"")
    scene = staged()
    stages = list(scene.stages)
    stages[1] = dataclasses.replace(
        stages[1],
        extra_commands=("compute ke1 all ke", "velocity all set 0.0 0.0 0.0", "variable h equal 2"),
    )
    stages[2] = dataclasses.replace(stages[2], extra_commands=(
        "set type 1 density 2000.0", "fix visc all viscous 0.1", "unfix visc"))  # fmt: skip
    scene = scene.replace(stages=tuple(stages))
    # inside "last" (2000-3000): settle's and last's definitions again, in order, in the
    # resumed stage; their velocity and set are in the restart file, not repeated
    deck = restart_deck(scene, restart, 2500)
    block = deck.split("# stage last:")[1].split("\nrun ")[0]
    again = ["compute ke1 all ke", "variable h equal 2", "fix visc all viscous 0.1",
             "unfix visc"]  # fmt: skip
    lines = block.splitlines()
    assert [x for x in lines if x in again] == again
    assert "velocity all" not in deck and "set type 1" not in deck
    # at the start of "last" its own commands run as written, velocity and set included
    deck = restart_deck(scene, restart, 2000)
    assert "set type 1 density 2000.0" in deck and "velocity all" not in deck
    # a command granxr cannot place is refused, naming it
    stages[1] = dataclasses.replace(stages[1], extra_commands=("atom_modify sort 0 0.0",))
    with pytest.raises(DeckValueError, match=r"'atom_modify sort 0 0.0' of stage 'settle'"):
        restart_deck(scene.replace(stages=tuple(stages)), restart, 2500)
    deck = restart_deck(scene.replace(stages=tuple(stages)), restart, 1000)  # not yet run
    assert "atom_modify sort 0 0.0" in deck


def test_restart_deck_refuses_clumps(tmp_path):
    from test_sim_clumps import clump_scene

    restart = tmp_path / "r.restart"
    restart.write_bytes(b"")
    scene = clump_scene(stages=(Stage("insert", 1000, name="fill"), Stage("run", 500)))
    with pytest.raises(DeckValueError, match="multisphere clumps.*keeps no fix multisphere"):
        restart_deck(scene, restart, 1000)


@needs_liggghts
def test_resume_gives_extra_commands_again(tmp_path):
    # settle defines a compute, a region and a group (kept in the restart file), last a
    # variable and sets every velocity to zero at its start (in the restart file: not
    # repeated when the run resumes inside last); more dumps the computes and the variable
    cols = OUT[0].columns
    more = (Output("particles", 500, columns=cols, extra_columns=("c_ke_at", "v_zz", "c_ke_low")),)
    scene = example_scene(restart_every=500, stages=(
        Stage("insert", 1000, outputs=OUT, name="fill"),
        Stage("settle", 1000, outputs=OUT, name="settle", extra_commands=(
            "compute ke_at all ke/atom", "region low block -0.01 0.01 -0.01 0.01 0.0 0.004",
            "group low region low", "compute ke_low low ke/atom")),
        Stage("run", 1000, outputs=OUT, name="last", extra_commands=(
            "variable zz atom 2*z", "velocity all set 0.0 0.0 0.0")),
        Stage("run", 1000, outputs=more, name="more"),
    ))  # fmt: skip
    ref = run(scene, tmp_path / "ref", progress=False)
    dead = died_before(scene, "more", tmp_path / "dead")
    assert resume_point(dead)[0] == 2500  # inside "last", after its velocity command
    part = resume_run(dead, progress=False)
    assert part.status == "ok", part.error
    import granxr

    a = granxr.open_trajectory(ref.workdir / "post" / "particles_more.dump").load()
    b = granxr.open_trajectory(part.workdir / "post" / "particles_more.dump").load()
    assert b.timestep.values.tolist() == [3000, 3500, 4000]
    for name in ("z", "vz", "c_ke_at", "v_zz", "c_ke_low"):
        assert float(abs(a[name]).max()) > 0
        np.testing.assert_allclose(b[name].values, a[name].values, rtol=0, atol=1e-12)


@needs_liggghts
def test_resume_a_heat_run_keeps_its_temperatures(tmp_path):
    # cold and hot grains (test_sim_heat); the run dies before "more" and resumes at the
    # end of "fill" (step 2000): LIGGGHTS takes every grain's Temp from the restart file
    # (fix heat/gran/conduction given again with its ID), not the initial temperatures
    from test_sim_heat import HOT_COLD, heat_scene

    out = (Output("particles", 500, columns=("id", "type", "z", "vz", "f_Temp")),)
    scene = heat_scene(HOT_COLD).replace(restart_every=1000, stages=(
        Stage("insert", 2000, outputs=out, name="fill"),
        Stage("run", 1000, outputs=out, name="last"),
        Stage("run", 1000, outputs=out, name="more"),
    ))  # fmt: skip
    ref = run(scene, tmp_path / "ref", progress=False).open()["particles"]
    dead = died_before(scene, "more", tmp_path / "dead")
    assert resume_point(dead)[0] == 2000
    part = resume_run(dead, progress=False)
    assert part.status == "ok", part.error
    assert "set type" not in (part.workdir / "in.granxr").read_text()
    ds = open_run(dead)["particles"]
    assert ds.timestep.values.tolist() == ref.timestep.values.tolist()
    temp = ds.f_Temp.values
    np.testing.assert_allclose(temp, ref.f_Temp.values, rtol=0, atol=1e-12)
    np.testing.assert_allclose(ds.z.values, ref.z.values, rtol=0, atol=1e-12)
    # heat flowed after the restart step: neither the initial values nor those at 2000
    after = ds.timestep.values > 2000
    assert np.nanmax(np.abs(temp[after] - temp[ds.timestep.values == 2000])) > 0.1
    assert not np.isin(temp[-1][~np.isnan(temp[-1])], (300.0, 400.0)).all()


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
