"""Staged actions (issue 15, item 2): walls and meshes removed between stages, mesh motion
started, changed and stopped at a stage (a piston, a vibrating plate), dt and gravity per
stage; real LIGGGHTS runs checked on what the run wrote."""

from __future__ import annotations

import dataclasses
import shutil
from pathlib import Path

import numpy as np
import pytest

from granxr.errors import DeckValueError, SceneError
from granxr.simulation import run
from granxr.simulation.scene import (
    Box,
    Insertion,
    Mesh,
    Motion,
    Output,
    Scene,
    Servo,
    Stage,
    Wall,
    example_scene,
    load_scene,
)

FACE = Path(__file__).parent / "data" / "sim" / "face.stl"
needs_liggghts = pytest.mark.skipif(shutil.which("liggghts") is None, reason="no LIGGGHTS")
# face.stl: a flat 24-gon (r = 15 mm) at z = 75 mm; halved and moved down: r = 7.5 mm, z = 29 mm
PISTON = Mesh("piston", str(FACE), scale=0.5, translate=(0, 0, -0.0085))


def piston_scene() -> Scene:
    return example_scene(meshes=(PISTON,), stages=(
        Stage("insert", 500, name="fill", outputs=(Output("mesh", 500),)),
        Stage("run", 2000, name="press", outputs=(Output("mesh", 500),),
              motion={"piston": Motion("linear", velocity=(0, 0, -0.2))}),
        Stage("run", 1000, name="hold", stop_motion=("piston",), outputs=(Output("mesh", 500),)),
        Stage("run", 1000, name="shake", dt=5e-6, outputs=(Output("mesh", 250),),
              motion={"piston": Motion("viblin", axis=(0, 0, 1), amplitude=5e-4, period=0.005)}),
    ))  # fmt: skip


def stopper_scene() -> Scene:
    walls = (Wall("plane", "z", position=0.0),
             *(Wall("plane", axis, position=p) for axis in "xy" for p in (-0.01, 0.01)),
             Wall("plane", "z", position=0.012, name="stopper"))  # fmt: skip
    out = (Output("particles", 1000, columns=("id", "z", "vz", "radius")),)
    return example_scene(
        walls=walls,
        insertion=Insertion("pack", region=Box((-0.008, -0.008, 0.014), (0.008, 0.008, 0.028)),
                            count=30),
        stages=(Stage("insert", 8000, name="fill", outputs=out),
                Stage("run", 6000, name="release", remove=("stopper",), outputs=out),
                Stage("run", 3000, name="lift", gravity=(0, 0, 9.81), outputs=out)),
    )  # fmt: skip


def test_staged_deck_lines():
    deck = piston_scene().to_deck()
    assert "fix move_piston_press all move/mesh mesh piston linear 0.0 0.0 -0.2" in deck
    hold = deck.split("# stage hold")[1].split("# stage shake")[0]
    assert "unfix move_piston_press" in hold and "move/mesh" not in hold
    shake = deck.split("# stage shake")[1]
    assert ("fix move_piston_shake all move/mesh mesh piston viblin axis 0.0 0.0 1.0 order 1 "
            "amplitude 0.0005 phase 0.0 period 0.005") in shake  # fmt: skip
    assert "timestep 5e-06" in shake
    deck = stopper_scene().to_deck()
    release = deck.split("# stage release")[1].split("# stage lift")[0]
    assert "unfix wall5" in release
    lift = deck.split("# stage lift")[1]
    assert "unfix gravity\nfix gravity all gravity 9.81 vector 0.0 0.0 1.0" in lift
    # nothing staged: no action lines
    plain = example_scene().to_deck()
    assert "unfix wall" not in plain and plain.count("timestep") == 1


def test_staged_scene_round_trip(tmp_path):
    for scene in (piston_scene(), stopper_scene(), servo_scene()):
        assert load_scene(scene.save(tmp_path / "s.toml")) == scene


@pytest.mark.parametrize(
    "stages, match",
    [
        ((Stage("insert", 10), Stage("run", 10, remove=("nothing",))), "removes 'nothing'"),
        ((Stage("insert", 10, remove=("piston",)), Stage("run", 10, remove=("piston",))),
         "removes 'piston'"),
        ((Stage("insert", 10), Stage("run", 10, stop_motion=("piston",))), "does not move"),
        ((Stage("insert", 10, remove=("piston",)),
          Stage("run", 10, motion={"piston": Motion("linear", velocity=(0, 0, 1))})),
         "no wall mesh"),
        ((Stage("insert", 10, remove=("piston",), outputs=(Output("mesh", 5),)),),
         "mesh output while"),
        ((Stage("insert", 10, outputs=(Output("mesh", 5),)), Stage("run", 10, add=("piston",))),
         "mesh output while"),
        ((Stage("insert", 10, add=("lid",)),), "adds 'lid'"),
        ((Stage("insert", 10, add=("piston",)), Stage("run", 10, add=("piston",))),
         "one stage only"),
        ((Stage("insert", 10, add=("piston",), remove=("piston",)),), "removes 'piston'"),
        ((Stage("insert", 10), Stage("run", 10, add=("piston",), remove=("piston",))),
         "removes 'piston'"),
    ],
)  # fmt: skip
def test_staged_actions_checked(stages, match):
    with pytest.raises(SceneError, match=match):
        example_scene(meshes=(PISTON,), stages=stages)


def test_stage_action_values_checked():
    with pytest.raises(SceneError, match="Stage.dt"):
        Stage("run", 10, dt=-1.0)
    with pytest.raises(SceneError, match="sequence of names"):
        Stage("run", 10, remove="stopper")
    with pytest.raises(SceneError, match="viblin.*needs axis"):
        Motion("viblin", amplitude=1e-3, period=0.1)
    with pytest.raises(SceneError, match="does not take phase"):
        Motion("linear", velocity=(0, 0, 1), phase=0.5)


@needs_liggghts
def test_piston_press_hold_shake(tmp_path):
    result = run(piston_scene(), tmp_path / "piston", progress=False)
    assert result.status == "ok"
    tree = result.open()
    z = tree["meshes/walls"].points.sel(spatial="z").mean(["cell", "vertex"])
    steps = z.timestep.values
    zs = dict(zip(steps.tolist(), z.values.tolist(), strict=True))
    assert zs[0] == pytest.approx(0.029) and zs[500] == pytest.approx(0.029)  # fill: still
    assert zs[2500] == pytest.approx(0.029 - 0.2 * 2000 * 1e-5)  # press: 0.2 m/s for 20 ms
    assert zs[3500] == pytest.approx(zs[2500])  # hold: stopped
    shake = z.values[steps >= 3500]
    assert np.ptp(shake) == pytest.approx(2 * 5e-4, rel=1e-3)  # peak to peak
    assert zs[4500] == pytest.approx(zs[3500], abs=1e-9)  # one full period (1000 * 5e-6 s)
    # dt per stage: LIGGGHTS' own log of each run
    assert result.log["timestep"].values.tolist() == [1e-5, 1e-5, 1e-5, 5e-6]


@needs_liggghts
@pytest.mark.parametrize("seed", [7, 2])
def test_stopper_removed_then_gravity_reversed(tmp_path, seed):
    result = run(stopper_scene().replace(seed=seed), tmp_path / "stopper", progress=False)
    assert result.status == "ok"
    ds = result.open()["particles"]
    bottom = (ds.z - ds.radius).min("particle")
    at = dict(zip(ds.timestep.values.tolist(), bottom.values.tolist(), strict=True))
    assert at[8000] >= 0.012 - 1e-4  # held by the stopper while filling
    assert at[14000] < 0.012 - 0.002  # fell through once it was removed
    # gravity reversed in the last stage (30 ms): the grains rise
    assert float(ds.vz.isel(frame=-1).mean()) > 0.1
    assert float(ds.z.isel(frame=-1).mean()) > float(ds.z.sel(frame=14).mean())


@needs_liggghts
@pytest.mark.parametrize("seed", [7, 3])
def test_mesh_stopper_removed(tmp_path, seed):
    # a stopper plate (r = 9.75 mm) at z = 12 mm under the grains, the piston above; the plate
    # is removed after filling, the piston (moving) stays a wall
    plate = Mesh("plate", str(FACE), scale=0.65, translate=(0, 0, -0.03675))
    piston = Mesh("piston", str(FACE), scale=0.5, translate=(0, 0, -0.0085),
                  motion=Motion("linear", velocity=(0, 0, -0.05)))  # fmt: skip
    out = (Output("particles", 1000, columns=("id", "z", "radius")),)
    scene = example_scene(
        seed=seed,
        meshes=(plate, piston),
        insertion=Insertion("pack", region=Box((-0.004, -0.004, 0.014), (0.004, 0.004, 0.024)),
                            count=15),
        stages=(Stage("insert", 8000, name="fill", outputs=out),
                Stage("run", 5000, name="release", remove=("plate",), outputs=out)),
    )  # fmt: skip
    deck = scene.to_deck()
    release = deck.split("# stage release")[1]
    assert release.index("unfix mesh_walls") < release.index("unfix plate")
    assert ("fix mesh_walls_release all wall/gran model hertz tangential history mesh "
            "n_meshes 1 meshes piston") in release  # fmt: skip
    assert "unfix move_piston" not in release  # the piston keeps moving
    result = run(scene, tmp_path / "plate", progress=False)
    assert result.status == "ok"
    ds = result.open()["particles"]
    below = ((ds.z - ds.radius) < 0.012 - 1e-4).sum("particle")  # grains under the plate
    at = dict(zip(ds.timestep.values.tolist(), below.values.tolist(), strict=True))
    assert at[8000] <= 2 and at[13000] >= 13


def servo_scene(target=-0.05) -> Scene:
    # the piston as a servo wall: held still while the grains settle, started at "press"
    # (it comes down at vel_max and holds 0.05 N), pressed harder (0.2 N) at "harder"
    servo = Servo(target_force=target, axis=(0, 0, 1), com=(0, 0, 0.029), vel_max=0.2, kp=5.0)
    out = (Output("mesh", 1000, fields=("id", "area", "stress")),)
    piston = dataclasses.replace(PISTON, servo=servo)
    return example_scene(meshes=(piston,), stages=(
        Stage("insert", 6000, name="fill", outputs=out, servo={"piston": "stop"}),
        Stage("run", 16000, name="press", outputs=out, servo={"piston": "start"}),
        Stage("run", 4000, name="harder", outputs=out, servo={"piston": -0.2}),
    ))  # fmt: skip


def test_servo_deck_and_checks():
    deck = servo_scene().to_deck()
    assert (
        "fix piston all mesh/surface/stress/servo file" in deck
        and " com 0.0 0.0 0.029 ctrlPV force axis 0.0 0.0 1.0 target_val -0.05 vel_max 0.2 kp 5.0\n"
        in deck
    )
    assert "fix_modify piston servo/integrate stop" in deck.split("# stage fill")[1]
    assert "fix_modify piston servo/target_val -0.2" in deck.split("# stage harder")[1]
    servo = servo_scene().meshes[0].servo
    with pytest.raises(SceneError, match="servo wall is a wall mesh without motion"):
        dataclasses.replace(PISTON, servo=servo, motion=Motion("linear", velocity=(0, 0, 1)))
    with pytest.raises(SceneError, match="no servo wall"):
        example_scene(meshes=(PISTON,), stages=(Stage("insert", 10, servo={"piston": 1.0}),))
    with pytest.raises(SceneError, match="or a servo wall"):
        servo_scene().replace_path("stages[1].stop_motion", ("piston",))
    fast = servo_scene().replace_path("meshes[0].servo.vel_max", 60.0)  # skin / 2 dt = 50
    with pytest.raises(DeckValueError, match="vel_max"):
        fast.to_deck()


@needs_liggghts
def test_servo_wall_holds_its_target_force(tmp_path):
    result = run(servo_scene(), tmp_path / "servo", progress=False)
    assert result.status == "ok"
    walls = result.open()["meshes/walls"]
    z = walls.points.sel(spatial="z").mean(["cell", "vertex"])
    force = (walls.normal_stress_average * walls.area).sum("cell")
    at = {int(s): (float(zz), float(f)) for s, zz, f in
          zip(walls.timestep.values, z.values, force.values, strict=True)}  # fmt: skip
    assert at[6000][0] == pytest.approx(0.029)  # stopped while filling
    assert at[8000][0] == pytest.approx(0.029 - 0.2 * 2000 * 1e-5, abs=1e-5)  # at vel_max
    assert at[22000][1] == pytest.approx(0.05, rel=0.05)  # holds the first target
    assert at[26000][1] == pytest.approx(0.2, rel=0.05)  # and the second
    assert at[26000][0] < at[22000][0]  # pressed further down


@needs_liggghts
@pytest.mark.parametrize("kind", ["wall", "mesh"])
def test_lid_added_when_gravity_reverses(tmp_path, kind):
    # the stopper scene; at "lift" (gravity up) a lid appears at z = 28 mm, under the top of
    # the domain (30 mm): a primitive plane or a mesh plate (r = 15 mm, it covers the box's
    # corners). Without it the
    # grains fly out of the domain (LIGGGHTS loses them); with it they gather under it.
    scene = stopper_scene()
    if kind == "wall":
        scene = scene.replace(walls=(*scene.walls, Wall("plane", "z", position=0.028,
                                                         name="lid")))  # fmt: skip
    else:
        scene = scene.replace(meshes=(Mesh("lid", str(FACE), translate=(0, 0, -0.047)),))
    scene = scene.replace_path("stages[2].add", ("lid",)).replace_path("stages[2].steps", 5000)
    deck = scene.to_deck()
    before, lift = deck.split("# stage lift")
    if kind == "wall":
        assert "zplane 0.028" not in before and "fix wall6 all wall/gran" in lift
    else:
        assert "fix lid all mesh/surface" not in before
        assert "fix mesh_walls_lift all wall/gran model hertz tangential history mesh " \
               "n_meshes 1 meshes lid" in lift  # fmt: skip
    result = run(scene, tmp_path / kind, progress=False)
    assert result.status == "ok" and result.lost == 0
    ds = result.open()["particles"]
    top = (ds.z + ds.radius).max("particle")
    at = dict(zip(ds.timestep.values.tolist(), top.values.tolist(), strict=True))
    assert at[14000] < 0.027  # under where the lid will be
    assert max(v for s, v in at.items() if s > 0) <= 0.028 + 1e-4  # never above it
    mean_z = dict(zip(ds.timestep.values.tolist(), ds.z.mean("particle").values.tolist(),
                      strict=True))  # fmt: skip
    assert mean_z[19000] > mean_z[14000] + 0.005  # they rose towards it


def layered_scene() -> Scene:
    # 50 grains of two species poured; then a layer of 10 coarse grains (a pack insertion of
    # that stage), then 30 fines rained in (a rate insertion of the next stage), then settling
    from granxr import params
    from granxr.simulation.scene import Constant, Species

    glass = params.glass.replace(youngs_modulus=5e6)
    species = (Species("fine", glass, Constant(0.0008)), Species("coarse", glass, Constant(0.0012)))
    out = (Output("particles", 1000, columns=("id", "type", "z", "radius")),)
    top = Box((-0.008, -0.008, 0.018), (0.008, 0.008, 0.028))
    return example_scene(species=species, stages=(
        Stage("insert", 6000, name="fill", outputs=out),
        Stage("run", 3000, name="coarse_layer", outputs=out,
              insertion=Insertion("pack", region=top, count=10, species=("coarse",))),
        Stage("run", 3000, name="fines_rain", outputs=out,
              insertion=Insertion("rate", region=top, count=30, rate=3000, species=("fine",))),
        Stage("run", 2000, name="settle", outputs=out),
    ))  # fmt: skip


def test_stage_insertion_deck_and_checks(tmp_path):
    deck = layered_scene().to_deck()
    coarse = deck.split("# stage coarse_layer")[1].split("# stage fines_rain")[0]
    assert "fix pdd_coarse_layer all particledistribution/discrete/numberbased" in coarse
    assert " 1 pts_coarse_0 1.0\n" in coarse  # only the coarse template
    assert "distributiontemplate pdd_coarse_layer" in coarse
    assert coarse.index("run 3000") < coarse.index("unfix ins_coarse_layer")
    # the scene's own seeds do not change with stage insertions
    plain = layered_scene().replace(stages=layered_scene().stages[:1]).to_deck()
    assert plain.split("# stage fill")[0] == deck.split("# stage fill")[0]
    assert load_scene(layered_scene().save(tmp_path / "s.toml")) == layered_scene()
    with pytest.raises(SceneError, match="no species"):
        layered_scene().replace_path("stages[1].insertion.species", ("gravel",))
    with pytest.raises(SceneError, match="for a stage's own insertion"):
        layered_scene().replace_path("insertion.species", ("fine",))


@needs_liggghts
def test_stage_insertions_per_species(tmp_path):
    result = run(layered_scene(), tmp_path / "layers", progress=False)
    assert result.status == "ok"
    assert (result.inserted, result.requested) == (90, 90)
    ds = result.open()["particles"]

    def counts(step):
        frame = ds.isel(frame=int(np.flatnonzero(ds.timestep.values == step)[0]))
        types = frame.type.values[~np.isnan(frame.z.values)]
        return int((types == 1).sum()), int((types == 2).sum())

    fine, coarse = counts(6000)
    assert fine + coarse == 50
    assert counts(9000) == (fine, coarse + 10)  # the coarse layer only
    assert counts(12000) == (fine + 30, coarse + 10)  # then the fines
    assert counts(14000) == counts(12000)  # nothing inserted while settling
