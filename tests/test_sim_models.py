"""The full LIGGGHTS 3.8 contact-model set in the Scene (issue 15, item 3): every normal,
rolling and cohesion model with its ``fix property/global`` values, validated, written into
the deck only when used, and run for real."""

from __future__ import annotations

import numpy as np
import pytest

from granxr.errors import DeckValueError, SceneError
from granxr.regions import Box
from granxr.simulation.parts import Contact
from granxr.simulation.scene import Insertion, Output, Scene, Stage, Wall, example_scene

CAPILLARY = {
    "surfaceLiquidContentInitial": 0.5, "surfaceTension": 0.07, "fluidViscosity": 0.001,
    "contactAngle": 0.5, "minSeparationDistanceRatio": 1.01, "maxSeparationDistanceRatio": 1.1,
}  # fmt: skip
HYSTERESIS = {"coefficientMaxElasticStiffness": 1.5, "coefficientAdhesionStiffness": 0.1,
              "coefficientPlasticityDepth": 0.5}  # fmt: skip
LUDING = {"LoadingStiffness": 500.0, "UnloadingStiffness": 2.0,
          "coefficientAdhesionStiffness": 0.1, "coefficientPlasticityDepth": 0.05,
          "pullOffForce": 0.0}  # fmt: skip
STIFFNESS = {"kn": 500.0, "kt": 400.0, "gamman": 20.0, "gammat": 20.0}

# (Contact arguments, dt or None for the scene's own 1e-5)
CASES = {
    "hooke/hysteresis": (dict(model="hooke/hysteresis", properties=HYSTERESIS), 2e-6),
    "luding": (dict(model="luding", properties=LUDING), 2e-6),
    "thornton_ning": (dict(model="thornton_ning", properties={
        "surfaceEnergy": 0.0, "coefficientYieldRatio": 0.02}), None),
    "hooke/stiffness": (dict(model="hooke/stiffness", properties=STIFFNESS), 2e-6),
    "hertz/stiffness": (dict(model="hertz/stiffness", properties={**STIFFNESS, "kn": 1e6,
                                                                  "kt": 8e5}), 2e-6),
    "epsd": (dict(rolling="epsd"), None),
    "epsd3": (dict(rolling="epsd3", properties={"rollingStiffness": 2.0}), None),
    "rolling luding": (dict(rolling="luding", properties={"coeffRollingStiffness": 0.5}), None),
    "easo": (dict(cohesion="easo/capillary/viscous", properties=CAPILLARY), None),
    "washino": (dict(cohesion="washino/capillary/viscous", properties=CAPILLARY), None),
}  # fmt: skip


def model_scene(contact: dict, dt: float | None, steps: int = 4000) -> Scene:
    """The example box, grains thrown down at 1 m/s so they hit the floor and each other."""
    dt = dt or 1e-5
    n = int(steps * 1e-5 / dt)
    ins = Insertion("pack", region=Box((-0.008, -0.008, 0.002), (0.008, 0.008, 0.028)),
                    count=50, velocity=(0.0, 0.0, -1.0))  # fmt: skip
    base = example_scene()
    # a lid: a grain that bounces out of a fixed (f) boundary can crash LIGGGHTS' binning
    walls = (*base.walls, Wall("plane", "z", position=0.03))
    return base.replace(
        contact=Contact(**contact), dt=dt, insertion=ins, walls=walls,
        stages=(Stage("insert", n, outputs=(Output("particles", n // 20, columns=("id", "z")),),
                      name="fill"),),
    )  # fmt: skip


def test_minimal_deck_has_no_model_property_lines():
    deck = example_scene().to_deck()
    for name in ("surfaceEnergy", "kn", "rollingStiffness", "LoadingStiffness",
                 "surfaceTension", "coefficientRollingViscousDamping"):  # fmt: skip
        assert name not in deck


@pytest.mark.parametrize("case", list(CASES))
def test_each_model_writes_its_properties(case):
    contact, dt = CASES[case]
    scene = model_scene(contact, dt)
    deck = scene.to_deck()
    for name in contact.get("properties", {}):
        assert f"property/global {name} " in deck
    pair = next(line for line in deck.splitlines() if line.startswith("pair_style"))
    wall = next(line for line in deck.splitlines() if "wall/gran" in line)
    for key in ("model", "rolling", "cohesion"):
        if key in contact:
            assert contact[key] in pair
    if "cohesion" in contact:  # LIGGGHTS refuses the capillary models on walls
        assert "cohesion" not in wall
    if contact.get("rolling") in ("epsd", "epsd3", "luding"):
        assert "coefficientRollingViscousDamping" in deck
    if contact.get("model") == "hooke/hysteresis":
        assert "characteristicVelocity" in deck
    # the scene survives TOML
    assert Scene.from_dict(scene.to_dict()) == scene


def test_property_tables_are_checked():
    with pytest.raises(SceneError, match="needs properties surfaceEnergy, coefficientYieldRatio"):
        Contact("thornton_ning")
    with pytest.raises(SceneError, match="does not read properties kn"):
        Contact("hertz", properties={"kn": 1.0})
    with pytest.raises(SceneError, match=r"rollingStiffness.*must be >= 1, got 0.5"):
        Contact(rolling="epsd3", properties={"rollingStiffness": 0.5})
    with pytest.raises(SceneError, match=r"'kn'.*must be > 0"):
        Contact("hooke/stiffness", properties={**STIFFNESS, "kn": 0.0})
    with pytest.raises(SceneError, match="must be a number"):
        Contact("hooke/stiffness", properties={**STIFFNESS, "kt": "1"})
    with pytest.raises(SceneError, match="maxSeparationDistanceRatio must exceed"):
        Contact(
            cohesion="easo/capillary/viscous",
            properties={**CAPILLARY, "maxSeparationDistanceRatio": 1.005},
        )
    with pytest.raises(SceneError, match="Contact.model must be one of"):
        Contact("hertz/mindlin")


def test_stiffness_models_need_a_given_dt():
    scene = model_scene(*CASES["luding"]).replace(dt="auto")
    with pytest.raises(DeckValueError, match=r"'luding'.*give Scene.dt"):
        scene.to_deck()
    from granxr.simulation.deck import resolve_timestep

    dt, info = resolve_timestep(model_scene(*CASES["luding"]))
    assert dt == 2e-6 and info["checked"] is False


@pytest.mark.liggghts
@pytest.mark.parametrize("case", list(CASES))
def test_each_model_runs_in_liggghts(case, tmp_path):
    from granxr.simulation import run

    result = run(model_scene(*CASES[case]), tmp_path, progress=False)
    assert result.status == "ok", result.error
    ds = result.open()["particles"].ds.load()
    z = ds.z.isel(frame=slice(1, None)).values  # frame 0: step 0, before the insertion
    # thrown down at 1 m/s from z <= 28 mm for 40 ms: grains reached the floor (r = 1 mm)
    # and all 50 stay in the box (no model let them through or blew them apart)
    assert ds.sizes["particle"] == 50 and np.all(np.isfinite(z))
    assert 0.0 < z.min() < 0.0012 and z.max() < 0.03
    assert np.all(z[-1] < 0.03)
    assert int(result.log.Atoms[-1]) == 50


# --------------------------------------------------------------------------- two-body match

TWO_SPHERES = """\
atom_style granular
atom_modify map array
boundary f f f
newton off
communicate single vel yes
units si
processors 1 1 1
region reg block -0.01 0.01 -0.01 0.01 -0.01 0.01 units box
create_box 1 reg
neighbor 0.001 bin
neigh_modify delay 0 every 1 check no
fix m1 all property/global youngsModulus peratomtype 1e8
fix m2 all property/global poissonsRatio peratomtype 0.3
fix m3 all property/global coefficientRestitution peratomtypepair 1 0.5
fix m4 all property/global coefficientFriction peratomtypepair 1 0.5
fix m5 all property/global surfaceEnergy peratomtypepair 1 {w}
fix m6 all property/global coefficientYieldRatio peratomtype {ratio}
pair_style gran model thornton_ning tangential history
pair_coeff * *
timestep 2e-7
create_atoms 1 single -0.00101 0 0 units box
create_atoms 1 single 0.00101 0 0 units box
set atom 1 diameter 0.002 density 2500
set atom 2 diameter 0.002 density 2500
group p1 id 1
group p2 id 2
velocity p1 set 0.5 0 0 units box
velocity p2 set -0.5 0 0 units box
fix integr all nve/sphere
dump d all custom 1 out.dump id x vx fx
dump_modify d sort id format "%d %.17e %.17e %.17e"
thermo 100000
run 1500
"""


def _two_sphere_trace(tmp_path, w, ratio):
    import os
    import subprocess

    (tmp_path / "in.tn").write_text(TWO_SPHERES.format(w=w, ratio=ratio))
    env = {**os.environ, "OMPI_ALLOW_RUN_AS_ROOT": "1", "OMPI_ALLOW_RUN_AS_ROOT_CONFIRM": "1"}
    subprocess.run(["liggghts", "-in", "in.tn", "-log", "log.tn", "-screen", "none"],
                   cwd=tmp_path, check=True, timeout=120, env=env, stdin=subprocess.DEVNULL,
                   capture_output=True)  # fmt: skip
    lines = (tmp_path / "out.dump").read_text().splitlines()
    starts = [i for i, line in enumerate(lines) if line.startswith("ITEM: ATOMS")]
    return np.array([[[float(v) for v in lines[i + k].split()] for k in (1, 2)] for i in starts])


@pytest.mark.liggghts
@pytest.mark.parametrize(("w", "ratio"), [(0.0, 0.005), (0.05, 0.02)],
                         ids=["plastic", "adhesive"])  # fmt: skip
def test_thornton_ning_two_spheres_match_liggghts(tmp_path, w, ratio):
    from granxr.simulation.contact import ThorntonNing, ThorntonNingLIGGGHTS, collide

    trace = _two_sphere_trace(tmp_path, w, ratio)  # (step, atom, [id, x, vx, fx])
    values = dict(radius=1e-3, youngs_modulus=1e8, poisson_ratio=0.3, density=2500.0,
                  restitution=0.5, friction=0.5, surface_energy=w, yield_ratio=ratio,
                  tangential=None)  # fmt: skip
    out = collide(ThorntonNingLIGGGHTS(**values), 1.0, dt=2e-7, gap=2e-5, record=True)
    n = min(out.sizes["step"], len(trace))
    assert n > 1000 and np.abs(trace[:, 1, 3]).max() > 0.05  # the whole contact, real forces
    # body i is LIGGGHTS atom 2 (at +x): its velocity, step by step
    np.testing.assert_allclose(out.v_i.values[:n, 0], trace[:n, 1, 2], rtol=0, atol=1e-12)
    e_liggghts = trace[-1, 1, 2] - trace[-1, 0, 2]  # relative speed after / before (1 m/s)
    assert abs(float(out.restitution) - e_liggghts) < 1e-12
    # granxr's exact Thornton-Ning is a different (dt -> 0) discretisation: not this curve
    exact = collide(ThorntonNing(**values), 1.0, dt=2e-7, gap=2e-5)
    assert abs(float(exact.restitution) - e_liggghts) > 1e-3


LUDING_TWO = {"LoadingStiffness": 1000.0, "UnloadingStiffness": 2.0,
              "coefficientPlasticityDepth": 0.05, "pullOffForce": 0.0}  # fmt: skip


def _luding_deck(adhesion: float) -> str:
    """The two-sphere deck with model luding (restitution 0.9, dt 1e-6 s)."""
    props = {**LUDING_TWO, "coefficientAdhesionStiffness": adhesion}
    lines = [line for line in TWO_SPHERES.splitlines()
             if "surfaceEnergy" not in line and "coefficientYieldRatio" not in line]  # fmt: skip
    deck = "\n".join(lines) + "\n"
    extra = "".join(f"fix p_{k} all property/global {k} peratomtypepair 1 {v}\n"
                    for k, v in props.items())  # fmt: skip
    pair = "pair_style gran model "
    return (deck.replace(pair + "thornton_ning", extra + pair + "luding")
            .replace("coefficientRestitution peratomtypepair 1 0.5",
                     "coefficientRestitution peratomtypepair 1 0.9")
            .replace("timestep 2e-7", "timestep 1e-6").replace("run 1500", "run 600"))  # fmt: skip


@pytest.mark.liggghts
@pytest.mark.parametrize("adhesion", [0.0, 0.5], ids=["plastic", "adhesive"])
def test_luding_two_spheres_match_liggghts(tmp_path, adhesion):
    import os
    import subprocess

    from granxr.simulation.contact import LudingLIGGGHTS, collide

    (tmp_path / "in.lu").write_text(_luding_deck(adhesion))
    env = {**os.environ, "OMPI_ALLOW_RUN_AS_ROOT": "1", "OMPI_ALLOW_RUN_AS_ROOT_CONFIRM": "1"}
    subprocess.run(["liggghts", "-in", "in.lu", "-log", "log.lu", "-screen", "none"],
                   cwd=tmp_path, check=True, timeout=120, env=env, stdin=subprocess.DEVNULL,
                   capture_output=True)  # fmt: skip
    lines = (tmp_path / "out.dump").read_text().splitlines()
    starts = [i for i, line in enumerate(lines) if line.startswith("ITEM: ATOMS")]
    trace = np.array([[[float(v) for v in lines[i + k].split()] for k in (1, 2)] for i in starts])
    model = LudingLIGGGHTS(radius=1e-3, youngs_modulus=1e8, poisson_ratio=0.3, density=2500.0,
                           restitution=0.9, friction=0.5, loading_stiffness=1000.0,
                           unloading_ratio=2.0, adhesion_ratio=adhesion, plasticity_depth=0.05,
                           tangential=None)  # fmt: skip
    out = collide(model, 1.0, dt=1e-6, gap=2e-5, record=True)
    n = min(out.sizes["step"], len(trace))
    assert n > 200 and np.abs(trace[:, 1, 3]).max() > 0.05
    np.testing.assert_allclose(out.v_i.values[:n, 0], trace[:n, 1, 2], rtol=0, atol=1e-12)
    e_liggghts = trace[-1, 1, 2] - trace[-1, 0, 2]
    assert abs(float(out.restitution) - e_liggghts) < 1e-12
    assert float(out.restitution) < 0.8  # plastic: well below the dashpot's 0.9


@pytest.mark.liggghts
def test_hooke_stiffness_two_spheres_is_granxr_hooke(tmp_path):
    # model hooke/stiffness: F = kn delta + m* gamman (approach speed); granxr's Hooke with
    # k_n = kn and gamma_n = m* gamman is the same law
    import os
    import subprocess

    from granxr.simulation.contact import Hooke, collide

    kn, gamman = 1000.0, 500.0
    props = {"kn": kn, "kt": kn, "gamman": gamman, "gammat": gamman}
    lines = [line for line in TWO_SPHERES.splitlines()
             if "surfaceEnergy" not in line and "coefficientYieldRatio" not in line]  # fmt: skip
    extra = "".join(f"fix p_{k} all property/global {k} peratomtypepair 1 {v}\n"
                    for k, v in props.items())  # fmt: skip
    pair = "pair_style gran model "
    deck = "\n".join(lines) + "\n"
    deck = deck.replace(pair + "thornton_ning", extra + pair + "hooke/stiffness")
    deck = deck.replace("timestep 2e-7", "timestep 1e-6").replace("run 1500", "run 600")
    (tmp_path / "in.hs").write_text(deck)
    env = {**os.environ, "OMPI_ALLOW_RUN_AS_ROOT": "1", "OMPI_ALLOW_RUN_AS_ROOT_CONFIRM": "1"}
    subprocess.run(["liggghts", "-in", "in.hs", "-log", "log.hs", "-screen", "none"],
                   cwd=tmp_path, check=True, timeout=120, env=env, stdin=subprocess.DEVNULL,
                   capture_output=True)  # fmt: skip
    text = (tmp_path / "out.dump").read_text().splitlines()
    starts = [i for i, line in enumerate(text) if line.startswith("ITEM: ATOMS")]
    trace = np.array([[[float(v) for v in text[i + k].split()] for k in (1, 2)] for i in starts])
    m_eff = 0.5 * 2500.0 * 4.0 / 3.0 * np.pi * 1e-9
    model = Hooke(radius=1e-3, youngs_modulus=1e8, poisson_ratio=0.3, density=2500.0,
                  k_n=kn, gamma_n=m_eff * gamman, tangential=None)  # fmt: skip
    out = collide(model, 1.0, dt=1e-6, gap=2e-5, record=True)
    n = min(out.sizes["step"], len(trace))
    assert n > 200 and np.abs(trace[:, 1, 3]).max() > 0.05
    np.testing.assert_allclose(out.v_i.values[:n, 0], trace[:n, 1, 2], rtol=0, atol=1e-12)
    assert abs(float(out.restitution) - (trace[-1, 1, 2] - trace[-1, 0, 2])) < 1e-12


@pytest.mark.liggghts
@pytest.mark.parametrize("adhesion", [0.0, 0.5], ids=["plastic", "adhesive"])
def test_hooke_hysteresis_two_spheres_match_liggghts(tmp_path, adhesion):
    import os
    import subprocess

    from granxr.simulation.contact import HookeHysteresisLIGGGHTS, collide

    props = {
        "characteristicVelocity": None,
        "coefficientMaxElasticStiffness": 2.0,
        "coefficientAdhesionStiffness": adhesion,
        "coefficientPlasticityDepth": 0.05,
    }
    extra = "fix p_vc all property/global characteristicVelocity scalar 1.0\n" + "".join(
        f"fix p_{k} all property/global {k} peratomtypepair 1 {v}\n"
        for k, v in props.items() if v is not None)  # fmt: skip
    lines = [line for line in TWO_SPHERES.splitlines()
             if "surfaceEnergy" not in line and "coefficientYieldRatio" not in line]  # fmt: skip
    pair = "pair_style gran model "
    deck = "\n".join(lines) + "\n"
    deck = deck.replace(pair + "thornton_ning", extra + pair + "hooke/hysteresis")
    deck = deck.replace("timestep 2e-7", "timestep 5e-7").replace("run 1500", "run 800")
    (tmp_path / "in.hh").write_text(deck)
    env = {**os.environ, "OMPI_ALLOW_RUN_AS_ROOT": "1", "OMPI_ALLOW_RUN_AS_ROOT_CONFIRM": "1"}
    subprocess.run(["liggghts", "-in", "in.hh", "-log", "log.hh", "-screen", "none"],
                   cwd=tmp_path, check=True, timeout=120, env=env, stdin=subprocess.DEVNULL,
                   capture_output=True)  # fmt: skip
    text = (tmp_path / "out.dump").read_text().splitlines()
    starts = [i for i, line in enumerate(text) if line.startswith("ITEM: ATOMS")]
    trace = np.array([[[float(v) for v in text[i + k].split()] for k in (1, 2)] for i in starts])
    model = HookeHysteresisLIGGGHTS(
        radius=1e-3, youngs_modulus=1e8, poisson_ratio=0.3, density=2500.0, restitution=0.5,
        characteristic_velocity=1.0, max_stiffness_ratio=2.0, adhesion_ratio=adhesion,
        plasticity_depth=0.05, tangential=None)  # fmt: skip
    out = collide(model, 1.0, dt=5e-7, gap=2e-5, record=True)
    n = min(out.sizes["step"], len(trace))
    assert n > 150 and np.abs(trace[:, 1, 3]).max() > 0.05
    np.testing.assert_allclose(out.v_i.values[:n, 0], trace[:n, 1, 2], rtol=0, atol=1e-12)
    assert abs(float(out.restitution) - (trace[-1, 1, 2] - trace[-1, 0, 2])) < 1e-12


@pytest.mark.liggghts
def test_hertz_stiffness_two_spheres_match_liggghts(tmp_path):
    import os
    import subprocess

    from granxr.simulation.contact import HertzStiffnessLIGGGHTS, collide

    props = {"kn": 1e9, "kt": 8e8, "gamman": 2e8, "gammat": 2e8}
    extra = "".join(f"fix p_{k} all property/global {k} peratomtypepair 1 {v}\n"
                    for k, v in props.items())  # fmt: skip
    lines = [line for line in TWO_SPHERES.splitlines()
             if "surfaceEnergy" not in line and "coefficientYieldRatio" not in line]  # fmt: skip
    pair = "pair_style gran model "
    deck = "\n".join(lines) + "\n"
    deck = deck.replace(pair + "thornton_ning", extra + pair + "hertz/stiffness")
    deck = deck.replace("timestep 2e-7", "timestep 5e-7").replace("run 1500", "run 800")
    (tmp_path / "in.hz").write_text(deck)
    env = {**os.environ, "OMPI_ALLOW_RUN_AS_ROOT": "1", "OMPI_ALLOW_RUN_AS_ROOT_CONFIRM": "1"}
    subprocess.run(["liggghts", "-in", "in.hz", "-log", "log.hz", "-screen", "none"],
                   cwd=tmp_path, check=True, timeout=120, env=env, stdin=subprocess.DEVNULL,
                   capture_output=True)  # fmt: skip
    text = (tmp_path / "out.dump").read_text().splitlines()
    starts = [i for i, line in enumerate(text) if line.startswith("ITEM: ATOMS")]
    trace = np.array([[[float(v) for v in text[i + k].split()] for k in (1, 2)] for i in starts])
    model = HertzStiffnessLIGGGHTS(radius=1e-3, youngs_modulus=1e8, poisson_ratio=0.3,
                                   density=2500.0, tangential=None, **props)  # fmt: skip
    out = collide(model, 1.0, dt=5e-7, gap=2e-5, record=True)
    n = min(out.sizes["step"], len(trace))
    assert n > 90 and np.abs(trace[:, 1, 3]).max() > 0.05
    np.testing.assert_allclose(out.v_i.values[:n, 0], trace[:n, 1, 2], rtol=0, atol=1e-12)
    e = float(out.restitution)
    assert abs(e - (trace[-1, 1, 2] - trace[-1, 0, 2])) < 1e-12 and 0.2 < e < 0.99


OBLIQUE_PROPS = {
    "luding": ("LoadingStiffness 1000.0", "UnloadingStiffness 2.0",
               "coefficientAdhesionStiffness 0.0", "coefficientPlasticityDepth 0.05",
               "pullOffForce 0.0"),
    "thornton_ning": ("surfaceEnergy 0.0",),
}  # fmt: skip


@pytest.mark.liggghts
@pytest.mark.parametrize("model", ["luding", "thornton_ning"])
def test_oblique_collisions_match_liggghts(tmp_path, model):
    # tangential history, its dashpot and the spins (mu = 0.5, v_t / v_n = 0.3)
    import math
    import os
    import subprocess
    from pathlib import Path

    from granxr.simulation.contact import LudingLIGGGHTS, ThorntonNingLIGGGHTS, collide

    deck = (Path(__file__).parent / "data" / "golden" / "in.oblique").read_text()
    extra = "".join(f"fix p{k} all property/global {p.split()[0]} peratomtypepair 1 "
                    f"{p.split()[1]}\n" for k, p in enumerate(OBLIQUE_PROPS[model]))  # fmt: skip
    if model == "thornton_ning":
        extra += "fix pyr all property/global coefficientYieldRatio peratomtype 0.005\n"
    deck = deck.replace(
        "pair_style gran model ${model} tangential history limitForce off",
        extra + f"pair_style gran model {model} tangential history",
    )
    (tmp_path / "in.obl").write_text(deck)
    args = {"e": 0.5, "mu": 0.5, "dt": 5e-7, "x0": 0.00101, "vt1": -0.15, "vt2": 0.15, "n": 800}
    cmd = ["liggghts", "-in", "in.obl", "-log", "log.obl", "-screen", "none"]
    for key, value in args.items():
        cmd += ["-var", key, str(value)]
    env = {**os.environ, "OMPI_ALLOW_RUN_AS_ROOT": "1", "OMPI_ALLOW_RUN_AS_ROOT_CONFIRM": "1"}
    subprocess.run(cmd, cwd=tmp_path, check=True, timeout=120, env=env,
                   stdin=subprocess.DEVNULL, capture_output=True)  # fmt: skip
    text = (tmp_path / "out.dump").read_text().splitlines()
    starts = [i for i, line in enumerate(text) if line.startswith("ITEM: ATOMS")]
    trace = np.array([[[float(v) for v in text[i + k].split()] for k in (1, 2)] for i in starts])
    common = dict(radius=1e-3, youngs_modulus=1e8, poisson_ratio=0.3, density=2500.0,
                  restitution=0.5, friction=0.5)  # fmt: skip
    m = (LudingLIGGGHTS(loading_stiffness=1000.0, unloading_ratio=2.0, plasticity_depth=0.05,
                        **common)
         if model == "luding" else
         ThorntonNingLIGGGHTS(surface_energy=0.0, yield_ratio=0.005, **common))  # fmt: skip
    out = collide(m, math.hypot(1.0, 0.3), angle=math.atan2(0.3, 1.0), dt=5e-7, gap=2e-5,
                  record=True)  # fmt: skip
    n = min(out.sizes["step"], len(trace))
    w_max = np.abs(trace[:, :, 5]).max()
    assert n > 300 and w_max > 10.0  # the contact spun the spheres up
    # atom 2 (at +x) is body i: velocity (x, y) and spin, step by step
    np.testing.assert_allclose(out.v_i.values[:n, :2], trace[:n, 1, 3:5], rtol=0, atol=1e-13)
    np.testing.assert_allclose(out.omega_i.values[:n], trace[:n, 1, 5], rtol=0,
                               atol=1e-13 * w_max)  # fmt: skip


# --------------------------------------------------------------------------- pair values


def pair_scene(pairs=None, **changes) -> Scene:
    """Two grain species (glass at e = 0.9, a softer one at e = 0.5) on a steel floor."""
    from granxr import params
    from granxr.simulation.distributions import Constant
    from granxr.simulation.parts import Pair
    from granxr.simulation.scene import Species

    base = example_scene()
    glass = params.glass.replace(youngs_modulus=5e6, restitution=0.9, friction=0.5)
    soft = glass.replace(restitution=0.5, friction=0.3)
    floor = Wall("plane", "z", position=0.0, material=params.steel, name="floor")
    pairs = [Pair(**p) if isinstance(p, dict) else p for p in (pairs or ())]
    fields = dict(
        species=(Species("a", glass, Constant(0.001)), Species("b", soft, Constant(0.001))),
        walls=(floor, *base.walls[1:]),
        contact=Contact(pairs=pairs or None),
        dt=2e-6,  # safe down to e = 0.1 (the time-step rule takes the pairs' restitution)
    )
    return base.replace(**{**fields, **changes})


def _matrix(deck: str, name: str) -> list[float]:
    line = next(x for x in deck.splitlines() if f"property/global {name} peratomtypepair" in x)
    n, *values = line.split()[6:]
    assert len(values) == int(n) ** 2
    return [float(v) for v in values]


def test_pair_values_replace_the_mixing_rule_in_the_matrices():
    from granxr import params

    e_steel, mu_steel = params.steel.restitution, params.steel.friction
    mixed = pair_scene().to_deck()
    assert _matrix(mixed, "coefficientRestitution") == [
        0.9, 0.7, (0.9 + e_steel) / 2,
        0.7, 0.5, (0.5 + e_steel) / 2,
        (0.9 + e_steel) / 2, (0.5 + e_steel) / 2, e_steel,
    ]  # fmt: skip
    scene = pair_scene([dict(a="a", b="b", restitution=0.2, friction=0.1),
                        dict(a="floor", b="b", restitution=0.4),
                        dict(a="a", b="a", friction=0.05)])  # fmt: skip
    deck = scene.to_deck()
    assert _matrix(deck, "coefficientRestitution") == [
        0.9, 0.2, (0.9 + e_steel) / 2,
        0.2, 0.5, 0.4,
        (0.9 + e_steel) / 2, 0.4, e_steel,
    ]  # fmt: skip
    assert _matrix(deck, "coefficientFriction") == [
        0.05, 0.1, (0.5 + mu_steel) / 2,
        0.1, 0.3, (0.3 + mu_steel) / 2,
        (0.5 + mu_steel) / 2, (0.3 + mu_steel) / 2, mu_steel,
    ]  # fmt: skip
    assert "(or Contact.pairs)" in deck and "(or Contact.pairs)" not in mixed
    # only the pair lines change
    changed = [x for x, y in zip(deck.splitlines(), mixed.splitlines(), strict=True) if x != y]
    assert len(changed) == 3 and all(x[0] == "#" or "peratomtypepair" in x for x in changed)
    # the scene survives TOML, its pairs as a list of tables
    assert Scene.from_dict(scene.to_dict()) == scene
    from granxr.simulation._scene_data import toml_dumps

    assert '{ a = "floor", b = "b", restitution = 0.4 }' in toml_dumps(scene.to_dict())


def test_pair_values_are_checked():
    from granxr import params
    from granxr.simulation.parts import Pair

    with pytest.raises(SceneError, match=r"Pair\('a', 'b'\).restitution must be in \(0, 1\]"):
        Pair("a", "b", restitution=1.5)
    with pytest.raises(SceneError, match=r"Pair\('a', 'b'\).friction must be >= 0"):
        Pair("a", "b", friction=-0.1)
    with pytest.raises(SceneError, match=r"Pair\('a', 'b'\) gives no value"):
        Pair("a", "b")
    with pytest.raises(SceneError, match="names a pair twice"):
        Contact(pairs=[Pair("a", "b", friction=0.1), Pair("b", "a", friction=0.2)])
    with pytest.raises(SceneError, match=r"'sand' is no species, wall or wall mesh"):
        pair_scene([Pair("a", "sand", friction=0.1)])
    # wall1 has no material: atom type 1, species a's; its pair would be a's own pair
    with pytest.raises(SceneError, match=r"wall 'wall1' has the atom type of species 'a'"):
        pair_scene([Pair("b", "wall1", friction=0.1)])
    with pytest.raises(SceneError, match=r"rolling_friction: the deck writes no such matrix"):
        pair_scene([Pair("a", "b", rolling_friction=0.1)])
    rolling = pair_scene().replace(contact=Contact(
        rolling="cdt", pairs=[Pair("a", "b", rolling_friction=0.1)]))  # fmt: skip
    assert _matrix(rolling.to_deck(), "coefficientRollingFriction")[1] == 0.1
    # two walls of one material are one atom type: their values must agree
    steel = Wall("plane", "z", position=0.03, material=params.steel, name="lid")
    walls = (*pair_scene().walls, steel)
    with pytest.raises(SceneError, match=r"two restitution values for one pair.*0.3 and 0.4"):
        pair_scene([Pair("a", "floor", restitution=0.3), Pair("a", "lid", restitution=0.4)],
                   walls=walls)  # fmt: skip
    pair_scene([Pair("a", "floor", restitution=0.3), Pair("a", "lid", restitution=0.3)],
               walls=walls)  # fmt: skip


def test_a_lower_pair_restitution_lowers_the_auto_time_step():
    from granxr.simulation.deck import resolve_timestep
    from granxr.simulation.parts import Pair

    dt_mean, _ = resolve_timestep(pair_scene(dt="auto"))
    dt_pair, info = resolve_timestep(pair_scene([Pair("a", "b", restitution=0.1)], dt="auto"))
    assert dt_pair < dt_mean and info["restitution"] == pytest.approx(0.1)
    # a higher pair value leaves the rule on the materials' own (lower) values
    dt_high, _ = resolve_timestep(pair_scene([Pair("a", "b", restitution=0.95)], dt="auto"))
    assert dt_high == dt_mean


@pytest.mark.liggghts
def test_a_grain_bounces_off_the_floor_with_the_pair_restitution(tmp_path):
    # one grain of species a thrown onto the steel floor: it leaves with e times its impact
    # speed, e the (a, floor) pair's 0.3, not the mixing rule's mean of glass and steel
    from granxr import params
    from granxr.simulation import run
    from granxr.simulation.parts import Pair

    e_pair = 0.3
    ins = Insertion("pack", region=Box((-0.003, -0.003, 0.002), (0.003, 0.003, 0.006)),
                    count=1, velocity=(0.0, 0.0, -1.0))  # fmt: skip
    out = Output("particles", 10, columns=("id", "type", "z", "vz"))
    scene = pair_scene([Pair("a", "floor", restitution=e_pair)], insertion=ins,
                       species=pair_scene().species[:1],
                       stages=(Stage("insert", 3000, name="drop", outputs=(out,)),))  # fmt: skip
    e_mean = (0.9 + params.steel.restitution) / 2
    assert abs(e_mean - e_pair) > 0.3
    result = run(scene, tmp_path, progress=False)
    assert result.status == "ok", result.error
    ds = result.open()["particles"].ds.load()
    assert ds.sizes["particle"] == 1 and int(ds.type.isel(frame=-1).item()) == 1
    vz, z = ds.vz.isel(particle=0).values[1:], ds.z.isel(particle=0).values[1:]
    # the speeds as the grain meets and leaves the floor (z = r = 1 mm: the contact lasts
    # ~150 steps; inside it the damping force first speeds it up beyond the rebound speed)
    start = int(np.argmax(z < 0.001))
    end = start + int(np.argmax(z[start:] > 0.001))
    assert 0 < start < end and vz[end] > 0
    impact, rebound = -vz[start - 1], vz[end]
    assert impact > 0.99
    # granxr's Hertz on a wall at e = 0.3 gives 0.299 at this dt; gravity over the contact
    # (~2e-4 s) and the 10-step dump interval cost a few 1e-3
    assert rebound / impact == pytest.approx(e_pair, abs=0.01)


def test_pair_properties_replace_the_contact_value_in_their_matrix():
    from granxr.simulation.parts import Pair
    from granxr.simulation.scene import Scene

    plain = Contact("hooke/stiffness", properties=STIFFNESS)
    contact = Contact("hooke/stiffness", properties=STIFFNESS, pairs=[
        Pair("a", "floor", properties={"kn": 50}), Pair("a", "b", friction=0.1)])  # fmt: skip
    scene = pair_scene(contact=contact, dt=1e-5)
    deck = scene.to_deck()
    # types a, b, floor: only the (a, floor) entries of kn change; kt keeps its one value
    assert _matrix(deck, "kn") == [500, 500, 50, 500, 500, 500, 50, 500, 500]
    assert _matrix(deck, "kt") == [400.0] * 9
    mixed = pair_scene(contact=plain, dt=1e-5).to_deck()
    changed = [x for x, y in zip(deck.splitlines(), mixed.splitlines(), strict=True) if x != y]
    assert len(changed) == 3 and all(x[0] == "#" or "peratomtypepair" in x for x in changed)
    assert Scene.from_dict(scene.to_dict()) == scene
    from granxr.simulation._scene_data import toml_dumps

    assert '{ a = "a", b = "floor", properties = { kn = 50.0 } }' in toml_dumps(scene.to_dict())
    thornton = {"surfaceEnergy": 0.0, "coefficientYieldRatio": 0.02}
    tn = pair_scene(contact=Contact("thornton_ning", properties=thornton, pairs=[
        Pair("a", "a", properties={"surfaceEnergy": 0.2})])).to_deck()  # fmt: skip
    assert _matrix(tn, "surfaceEnergy") == [0.2] + [0.0] * 8


def test_pair_properties_are_checked():
    from granxr.simulation.parts import Pair

    def contact(model, props, pair_props):
        return Contact(model, properties=props, pairs=[Pair("a", "b", properties=pair_props)])

    thornton = {"surfaceEnergy": 0.0, "coefficientYieldRatio": 0.02}
    with pytest.raises(SceneError, match=r"'coefficientYieldRatio'\] is a peratomtype prop"):
        contact("thornton_ning", thornton, {"coefficientYieldRatio": 0.1})
    with pytest.raises(SceneError, match=r"\['rollingStiffness'\] is a scalar property"):
        Contact(rolling="epsd3", properties={"rollingStiffness": 2.0},
                pairs=[Pair("a", "b", properties={"rollingStiffness": 3.0})])  # fmt: skip
    with pytest.raises(SceneError, match=r"\['kn'\]: contact model thornton_ning does not"):
        contact("thornton_ning", thornton, {"kn": 5.0})
    with pytest.raises(
        SceneError,
        match=r"\['kn'\]: contact model hertz does not read it; it"
        " reads none",
    ):
        Contact(pairs=[Pair("a", "b", properties={"kn": 5.0})])
    # the bounds of Contact.properties, named for the pair
    with pytest.raises(SceneError, match=r"Pair\('a', 'b'\).properties: .*\['kn'\].* > 0"):
        contact("hooke/stiffness", STIFFNESS, {"kn": 0.0})
    with pytest.raises(SceneError, match=r"\['UnloadingStiffness'\].* > 1"):
        contact("luding", LUDING, {"UnloadingStiffness": 1.0})
    with pytest.raises(SceneError, match=r"properties\['kn'\] must be finite"):
        Pair("a", "b", properties={"kn": float("inf")})
    with pytest.raises(SceneError, match="non-empty table"):
        Pair("a", "b", properties={})
    with pytest.raises(SceneError, match=r"kn: the deck writes no such matrix|does not read"):
        pair_scene([Pair("a", "b", properties={"kn": 5.0})])


@pytest.mark.liggghts
def test_grains_rest_on_the_floor_with_their_pair_stiffness(tmp_path):
    # hooke/stiffness: kn = 500 N/m for every pair but (a, floor), 50 N/m; a layer of grains
    # of both species dropped on the steel floor comes to rest (damped) at an overlap of
    # m g / kn with it: ten times deeper for species a than for b
    from granxr.simulation import run
    from granxr.simulation.parts import Pair

    props = {**STIFFNESS, "gamman": 1e4, "gammat": 1e4}
    contact = Contact("hooke/stiffness", properties=props,
                      pairs=[Pair("a", "floor", properties={"kn": 50.0})])  # fmt: skip
    ins = Insertion("pack", region=Box((-0.008, -0.008, 0.0015), (0.008, 0.008, 0.0045)),
                    count=12)  # fmt: skip
    out = Output("particles", 1000, columns=("id", "type", "z", "mass"))
    scene = pair_scene(contact=contact, insertion=ins, dt=1e-5,
                       stages=(Stage("insert", 6000, name="drop", outputs=(out,)),))  # fmt: skip
    result = run(scene, tmp_path, progress=False)
    assert result.status == "ok", result.error
    last = result.open()["particles"].ds.isel(frame=-1).load()
    overlap = 0.001 - last.z.values
    mg = last.mass.values * 9.81
    on_floor = (overlap > 0) & (overlap < 1e-4)  # touching the floor, not on another grain
    for t, kn in ((1, 50.0), (2, 500.0)):
        mine = on_floor & (last.type.values == t)
        assert mine.sum() >= 2
        np.testing.assert_allclose(overlap[mine], mg[mine] / kn, rtol=0.02)
