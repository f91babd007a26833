"""Time-step advice of a Scene: walls and meshes are flat partners, not particles; dt="auto" and
the unsafe-dt warning come from one rule (issue 14, item 5)."""

from __future__ import annotations

import math
import re
import warnings
from pathlib import Path

import pytest

from granxr import params
from granxr.simulation.deck import resolve_timestep
from granxr.simulation.scene import Mesh, Wall, example_scene
from granxr.simulation.timestep import check_timestep, recommend_timestep, steps_for_accuracy

DATA = Path(__file__).parent / "data" / "sim"
# example_scene's soft grains overlap 13 % of a radius at v_max: recommend_timestep says so
pytestmark = pytest.mark.filterwarnings("ignore:elastic overlap:UserWarning")
SOFT = params.glass.replace(youngs_modulus=5e6)  # example_scene's grains


def steps(accuracy, **kw):
    """The advice's steps per contact for the grains' own restitution (e = 0.9)."""
    return steps_for_accuracy(accuracy, restitution=SOFT.restitution, **kw)


def steel_floor_scene(**changes):
    sides = (Wall("plane", axis, position=p) for axis in "xy" for p in (-0.01, 0.01))
    walls = (Wall("plane", "z", position=0.0, material=params.steel), *sides)
    return example_scene(walls=walls, **changes)


def hertz_on_rigid_flat(material, radius, speed):
    """Closed form: a sphere (E, nu, rho, r) on a rigid flat, R* = r, m* = m, E* = E/(1-nu^2):
    t_c = 2.9432 (15 m / (16 E* sqrt(r)))^(2/5) v^(-1/5)."""
    m = 4.0 / 3.0 * math.pi * radius**3 * material.density
    e_star = material.youngs_modulus / (1.0 - material.poisson_ratio**2)
    return 2.9432 * (15.0 * m / (16.0 * e_star * math.sqrt(radius))) ** 0.4 * speed**-0.2


def test_steel_floor_is_a_flat_partner_not_a_particle():
    dt, info = resolve_timestep(steel_floor_scene(dt="auto"))
    v = info["v_max"]
    floor = info["contact_times"][((0, 0), ("wall", 0))]
    # the grain on the steel floor: the closed form on a rigid flat (steel is 4e4 times stiffer)
    assert floor == pytest.approx(hertz_on_rigid_flat(SOFT, 1e-3, v), rel=1e-4)
    # every wall considered (5 planes), and the grain-grain pair; no "steel particle"
    walls = [lab for lab in info["contact_times"] if lab[1][0] == "wall"]
    assert sorted(lab[1][1] for lab in walls) == [0, 1, 2, 3, 4]
    assert len(info["contact_times"]) == 6
    # identical grains at 2 v against each other last as long as one on a rigid flat at v;
    # the steel floor is slightly softer than rigid, so the grain pair limits
    pair = info["contact_times"][((0, 0), (0, 0))]
    assert pair == pytest.approx(hertz_on_rigid_flat(SOFT, 1e-3, v), rel=1e-4)
    assert pair <= floor and info["limiting_pair"] == ((0, 0), (0, 0))
    assert dt == pytest.approx(pair / steps(1e-3), rel=1e-12)
    # about 7.8e-6 s at e = 0.9, not the 4.2e-8 s of a grain against a "steel particle"
    assert 6e-6 < dt < 9e-6
    assert "steel" not in info["limit"] and "against species 'grain'" in info["limit"]
    # the floor's material does not make the advice stricter
    same, _ = resolve_timestep(example_scene(dt="auto"))
    assert dt == pytest.approx(same, rel=1e-4)


def test_wall_without_material_and_meshes():
    # walls of no material are of the first species' material; a wall mesh counts, a face not
    scene = example_scene(
        dt="auto",
        walls=(Wall("plane", "z", position=0.0),),
        meshes=(Mesh("hopper", str(DATA / "hopper.stl"), material=params.steel),
                Mesh("face", str(DATA / "face.stl"), wall=False)),
    )  # fmt: skip
    _, info = resolve_timestep(scene)
    times = info["contact_times"]
    assert set(times) == {((0, 0), (0, 0)), ((0, 0), ("wall", 0)), ((0, 0), ("wall", 1))}
    own = recommend_timestep(SOFT, 1e-3, info["v_max"])[1]["contact_times"][((0, 0), "wall")]
    assert times[((0, 0), ("wall", 0))] == pytest.approx(own, rel=1e-12)
    assert times[((0, 0), ("wall", 1))] == pytest.approx(
        hertz_on_rigid_flat(SOFT, 1e-3, info["v_max"]), rel=1e-4
    )


@pytest.mark.parametrize("make", [example_scene, steel_floor_scene])
def test_auto_equals_the_advice(make):
    scene = make(dt="auto")
    dt, info = resolve_timestep(scene)
    walls = [w.material or SOFT for w in scene.walls]
    expected, _ = recommend_timestep([SOFT], [1e-3], scene.estimated_v_max(), walls=walls)
    assert dt == expected and info["source"] == "recommend_timestep"
    assert f"timestep {dt!r}\n" in scene.to_deck()
    assert f"{steps(1e-3):.3g} steps per contact" in info["criterion"]
    assert info["criterion"].startswith("Hertz contact time")


@pytest.mark.parametrize("make", [example_scene, steel_floor_scene])
@pytest.mark.parametrize("factor", [0.3, 1.0 - 1e-9, 1.0 + 1e-9, 1.5, 40.0])
def test_warning_fires_exactly_above_the_same_rule(make, factor):
    _, auto = resolve_timestep(make(dt="auto"))
    # the limit: the same contact time as dt="auto", fewer steps per contact (1e-2 vs 1e-3)
    limit, rule = recommend_timestep(
        [SOFT], [1e-3], auto["v_max"], walls=[w.material or SOFT for w in make().walls],
        accuracy=1e-2,
    )  # fmt: skip
    assert rule["contact_time"] == auto["contact_time"]
    assert limit / auto["dt_auto"] == pytest.approx(steps(1e-3) / steps(1e-2))
    dt = limit * factor
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        _, info = resolve_timestep(make(dt=dt))
    unsafe = [w for w in caught if "unsafe" in str(w.message)]
    assert len(unsafe) == (1 if dt > limit else 0)
    assert info["ok"] is (dt <= limit) and info["dt_max"] == limit
    if unsafe:
        msg = str(unsafe[0].message)
        # names the limiting contact, the criterion and both numbers of the one rule
        assert "species 'grain' (r = 0.001 m) against species 'grain'" in msg
        assert f"keep dt <= {limit:.3g} s" in msg and f"/ {steps(1e-2):.3g} steps" in msg
        assert f'dt="auto" gives {auto["dt_auto"]:.3g} s' in msg
        assert re.search(r"T_Rayleigh = [0-9.]+ \(reported, not a limit\)", msg)


def test_check_timestep_walls_and_models():
    # a given min_steps keeps its meaning; the default is the steps for a 1e-2 COR error
    rep = check_timestep(1e-6, SOFT, 1e-3, 1.0, walls=[params.steel])
    assert rep["min_steps"] == pytest.approx(steps(1e-2))
    assert rep["limiting_pair"] == ((0, 0), (0, 0))
    hooke = check_timestep(1e-6, SOFT, 1e-3, 1.0, walls=[params.steel], model="hooke")
    assert hooke["min_steps"] == pytest.approx(steps(1e-2, model="hooke"))
    fixed = check_timestep(1e-6, SOFT, 1e-3, 1.0, walls=(), min_steps=50)
    assert fixed["dt_max"] == pytest.approx(fixed["contact_time"] / 50)
    assert "/ 50 steps per contact" in fixed["criterion"]
    # no walls: only the pair
    _, none = recommend_timestep(SOFT, 1e-3, 1.0, walls=())
    assert list(none["contact_times"]) == [((0, 0), (0, 0))]


@pytest.mark.parametrize("dt", ["auto", 1e-5, 1e-3])
def test_deck_time_step_leaves_warning_filters_alone(monkeypatch, dt):
    # sweeps write decks in worker threads, and catch_warnings is not thread-safe: one thread
    # leaving it restores the filters under another (the overlap warning then escaped)
    import sys

    scene = example_scene(dt=dt)
    callers = []

    def recording(original):
        def wrapper(*args, **kwargs):
            callers.append(sys._getframe(1).f_code.co_filename)
            return original(*args, **kwargs)

        return wrapper

    for name in ("catch_warnings", "simplefilter", "filterwarnings"):
        monkeypatch.setattr(warnings, name, recording(getattr(warnings, name)))
    if dt == 1e-3:  # the test suite turns warnings into errors (pyproject filterwarnings)
        with pytest.raises(UserWarning, match="unsafe"):
            resolve_timestep(scene)
    else:
        assert resolve_timestep(scene)[1]["source"] in ("given", "recommend_timestep")
    monkeypatch.undo()
    ours = [f for f in callers if f.endswith(("deck.py", "timestep.py"))]
    assert ours == []
