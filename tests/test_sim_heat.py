"""Heat transfer (issue 15, item 4): ``Scene.heat`` writes ``fix heat/gran/conduction`` with
per-type conductivity and capacity and per-species initial temperatures; dumps write
``f_Temp`` (K), which granxr reads with its units; ``mean_temperature`` per species."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

import granxr
from granxr import params
from granxr.analysis.thermal import mean_temperature
from granxr.errors import SceneError
from granxr.regions import Box
from granxr.simulation.distributions import Constant
from granxr.simulation.scene import Heat, Insertion, Output, Scene, Species, Stage, example_scene

COLUMNS = ("id", "type", "z", "f_Temp", "f_heatFlux")


def heat_scene(heat: Heat, steps: int = 8000, insertion: Insertion | None = None) -> Scene:
    """Cold grains and hot grains (same glass, same size) poured into the example box."""
    base = example_scene()
    glass = params.glass.replace(youngs_modulus=5e6)
    species = (base.species[0], Species("hot", glass, Constant(0.001)))
    return base.replace(
        species=species, heat=heat, insertion=insertion or base.insertion,
        stages=(Stage("insert", steps, outputs=(Output("particles", 1000, columns=COLUMNS),),
                      name="fill"),),
    )  # fmt: skip


HOT_COLD = Heat(conductivity=10.0, capacity={"grain": 10.0, "hot": 10.0},
                temperature={"grain": 300.0, "hot": 400.0})  # fmt: skip


def _lines(scene):
    return scene.to_deck().splitlines()


def test_heat_writes_its_fixes_and_sets_the_species_temperatures():
    lines = _lines(heat_scene(HOT_COLD))
    assert "fix m_kth all property/global thermalConductivity peratomtype 10.0 10.0" in lines
    assert "fix m_cth all property/global thermalCapacity peratomtype 10.0 10.0" in lines
    assert "fix heat all heat/gran/conduction initial_temperature 300.0" in lines
    k = lines.index("run 1")
    assert lines[k + 2 : k + 5] == [
        "set type 1 property/atom Temp 300.0",
        "set type 2 property/atom Temp 400.0",
        "run 7999",
    ]
    assert lines.index("fix heat all heat/gran/conduction initial_temperature 300.0") < k


def test_one_temperature_needs_no_set_and_minimal_deck_has_no_heat():
    lines = _lines(heat_scene(Heat(1.0, 800.0, 350.0)))
    assert "fix heat all heat/gran/conduction initial_temperature 350.0" in lines
    assert "run 8000" in lines and not any(x.startswith("set type") for x in lines)
    assert not any("heat" in x or "thermal" in x for x in example_scene().to_deck().splitlines())


def test_heat_values_are_checked():
    with pytest.raises(SceneError, match=r"Heat.capacity has no value for species 'hot'"):
        heat_scene(Heat(1.0, {"grain": 10.0}))
    with pytest.raises(SceneError, match=r"names species \['sand'\]"):
        heat_scene(Heat(1.0, 10.0, {"grain": 300.0, "hot": 400.0, "sand": 1.0}))
    with pytest.raises(SceneError, match=r"Heat.conductivity must be > 0"):
        Heat(0.0, 10.0)
    with pytest.raises(SceneError, match=r"need Scene.heat"):
        heat_scene(Heat(1.0, 10.0)).replace(heat=None)
    rate = Insertion("rate", region=Box((-0.008, -0.008, 0.002), (0.008, 0.008, 0.028)),
                     count=20, rate=1000.0)  # fmt: skip
    with pytest.raises(SceneError, match=r"need a 'pack' insertion.*'rate'"):
        heat_scene(HOT_COLD, insertion=rate)
    heat_scene(Heat(1.0, 10.0, 300.0), insertion=rate)  # one temperature: any insertion


def test_heat_survives_toml(tmp_path):
    scene = heat_scene(HOT_COLD)
    assert Scene.from_dict(scene.to_dict()) == scene
    path = scene.save(tmp_path / "scene.toml")
    assert granxr.simulation.scene.load_scene(path) == scene


def test_mean_temperature_skips_absent_particles():
    import xarray as xr

    fill = granxr.conventions.INT_FILL
    ds = xr.Dataset(
        {"f_Temp": (("frame", "particle"), [[np.nan, 400.0, 500.0], [300.0, 410.0, np.nan]],
                    {"units": "K"}),
         "type": (("frame", "particle"), [[fill, 2, 2], [1, 2, fill]])},
        coords={"timestep": ("frame", [0, 10])},
    )  # fmt: skip
    assert mean_temperature(ds).values.tolist() == [450.0, 355.0]
    per = mean_temperature(ds, species=["cold", "hot"])
    assert per.dims == ("frame", "type") and per.attrs["units"] == "K"
    assert per.sel(type=2).values.tolist() == [450.0, 410.0]
    assert np.isnan(per.sel(type=1).values[0]) and per.sel(type=1).values[1] == 300.0
    assert per.timestep.values.tolist() == [0, 10]
    with pytest.raises(ValueError, match="species names 1 types"):
        mean_temperature(ds, species=["cold"])


@pytest.mark.liggghts
def test_heat_flows_from_hot_to_cold_grains(tmp_path):
    from granxr.simulation import run

    result = run(heat_scene(HOT_COLD), tmp_path, progress=False)
    assert result.status == "ok", result.error
    ds = result.open()["particles"].ds.load()
    assert ds.f_Temp.attrs["units"] == "K" and ds.f_heatFlux.attrs["units"] == "W"
    per = ds.gran.mean_temperature(species=["grain", "hot"])
    cold, hot = per.sel(type=1).values[1:], per.sel(type=2).values[1:]
    # right after the insertion each species has its own temperature exactly
    assert cold[0] == 300.0 and hot[0] == 400.0
    # the grains settle into contact: the cold ones warm, the hot ones cool, monotonically
    assert cold[-1] > 300.5 and hot[-1] < 399.5
    assert np.all(np.diff(cold) >= 0) and np.all(np.diff(hot) <= 0)
    # equal m c for every grain and adiabatic walls: the sum of temperatures is conserved
    # (to the dump's 6 significant digits)
    total = ds.f_Temp.isel(frame=slice(1, None)).sum("particle").values
    np.testing.assert_allclose(total, total[0], rtol=1e-5)


def test_per_species_temperatures_refuse_stage_insertions():
    ins = Insertion("pack", region=Box((-0.008, -0.008, 0.002), (0.008, 0.008, 0.028)),
                    count=10)  # fmt: skip
    stages = (Stage("insert", 1000, name="fill"),
              Stage("run", 1000, name="more", insertion=ins))  # fmt: skip
    with pytest.raises(SceneError, match=r"stage insertions of \['more'\]"):
        heat_scene(HOT_COLD).replace(stages=stages)
    heat_scene(Heat(1.0, 10.0, 300.0)).replace(stages=stages)  # one temperature: fine


# -- walls and meshes at a fixed temperature --------------------------------------------------

FACE = str(Path(__file__).parent / "data" / "sim" / "face.stl")
HOT_FLOOR, WARM_SHELF = 400.0, 350.0


def hot_wall_scene(**changes) -> Scene:
    """Three floors, three heaps of grains at 300 K (10 K per J/kg: they warm fast): on the hot
    primitive floor (400 K, 15 grains), on a warm mesh shelf at z = 13 mm (350 K, 10 grains)
    and on an adiabatic mesh shelf at z = 26 mm (10 grains); face.stl is a flat 24-gon of
    r = 15 mm at z = 75 mm."""
    from granxr.simulation.scene import Mesh, Wall

    base = example_scene()
    walls = (Wall("plane", "z", position=0.0, temperature=HOT_FLOOR),
             *(Wall("plane", a, position=p) for a in "xy" for p in (-0.02, 0.02)))  # fmt: skip
    meshes = (Mesh("warm", FACE, translate=(0, 0, -0.062), temperature=WARM_SHELF),
              Mesh("shelf", FACE, translate=(0, 0, -0.049)))  # fmt: skip

    def region(z):
        return Box((-0.008, -0.008, z), (0.008, 0.008, z + 0.008))

    cols = ("id", "type", "z", "f_Temp")
    out = (Output("particles", 500, columns=cols),)
    scene = base.replace(
        domain=Box((-0.02, -0.02, 0.0), (0.02, 0.02, 0.04)), walls=walls, meshes=meshes,
        heat=Heat(conductivity=10.0, capacity=0.5, temperature=300.0),
        insertion=Insertion("pack", region=region(0.002), count=15),
        stages=(Stage("insert", 500, name="fill", outputs=out),
                Stage("run", 500, name="middle", outputs=out,
                      insertion=Insertion("pack", region=region(0.015), count=10)),
                Stage("run", 6000, name="top", outputs=out,
                      insertion=Insertion("pack", region=region(0.028), count=10))),
    )  # fmt: skip
    return scene.replace(**changes) if changes else scene


def test_wall_and_mesh_temperatures_write_their_keywords():
    lines = _lines(hot_wall_scene())
    assert ("fix wall0 all wall/gran model hertz tangential history primitive type 1 zplane "
            "0.0 temperature 400.0") in lines  # fmt: skip
    (warm,) = [x for x in lines if x.startswith("fix warm all mesh/surface ")]
    (shelf,) = [x for x in lines if x.startswith("fix shelf all mesh/surface ")]
    assert warm.endswith(" move 0.0 0.0 -0.062 temperature 350.0")
    assert "temperature" not in shelf
    assert sum(" temperature " in x for x in lines if not x.startswith("#")) == 2
    # the heat fix comes before the walls that exchange heat with the grains
    heat = lines.index("fix heat all heat/gran/conduction initial_temperature 300.0")
    assert heat < min(i for i, x in enumerate(lines) if "wall/gran" in x)
    # no temperature, no keyword: the minimal decks stay as they were
    assert not any(" temperature " in x and x[0] != "#" for x in _lines(heat_scene(HOT_COLD)))
    scene = hot_wall_scene()
    assert Scene.from_dict(scene.to_dict()) == scene


def test_wall_temperatures_are_checked():
    from granxr.simulation.scene import Mesh, Wall

    with pytest.raises(SceneError, match=r"wall 'floor' temperature \(K\) must be > 0"):
        Wall("plane", "z", position=0.0, name="floor", temperature=0.0)
    with pytest.raises(SceneError, match=r"mesh 'warm' temperature \(K\) must be finite"):
        Mesh("warm", FACE, temperature=float("inf"))
    with pytest.raises(SceneError, match="only a wall mesh can have a temperature"):
        Mesh("face", FACE, wall=False, temperature=300.0)
    with pytest.raises(SceneError, match=r"temperature of wall 'wall0', mesh 'warm' needs Scene."
                                         "heat"):  # fmt: skip
        hot_wall_scene(heat=None, stages=(Stage("insert", 100),))


@pytest.mark.liggghts
def test_grains_on_hot_walls_warm_and_grains_on_an_adiabatic_shelf_do_not(tmp_path):
    from granxr.simulation import run

    result = run(hot_wall_scene(), tmp_path, progress=False)
    assert result.status == "ok", result.error
    ds = result.open()["particles"].ds.load()
    z, ids = ds.z.isel(frame=-1).values, ds.particle.values
    heaps = {"floor": ids[z < 0.013], "warm": ids[(z > 0.013) & (z < 0.026)],
             "shelf": ids[z > 0.026]}  # fmt: skip
    # each heap stayed on its floor (the ids: the scene's insertion, then each stage's)
    assert [h.tolist() for h in heaps.values()] == [list(range(1, 16)), list(range(16, 26)),
                                                   list(range(26, 36))]  # fmt: skip
    for name, wall_t in (("floor", HOT_FLOOR), ("warm", WARM_SHELF)):
        temp = ds.f_Temp.sel(particle=heaps[name])
        mean = ds.sel(particle=heaps[name]).gran.mean_temperature().dropna("frame").values
        assert mean[0] == 300.0  # inserted at 300 K, before touching the wall
        # they warm, monotonically, towards the wall's temperature and never beyond it
        assert np.all(np.diff(mean) >= 0)
        assert mean[-1] - 300.0 > 0.25 * (wall_t - 300.0)
        assert float(temp.max()) <= wall_t
    # the grains on the adiabatic shelf touch no hot part: exactly 300 K throughout
    shelf = ds.f_Temp.sel(particle=heaps["shelf"]).dropna("frame", how="all")
    assert shelf.sizes["frame"] > 10 and bool((shelf == 300.0).all())


# -- the conductivity of a wall ---------------------------------------------------------------


def conducting_floor_scene(conductivity: float | None, **changes) -> Scene:
    """15 grains (300 K, conductivity 10) on a steel floor at 400 K, whose atom type has
    ``conductivity`` (None: the grains' 10, the first species')."""
    from granxr.simulation.scene import Wall

    base = example_scene()
    floor = Wall("plane", "z", position=0.0, material=params.steel, temperature=400.0,
                 conductivity=conductivity, name="floor")  # fmt: skip
    out = (Output("particles", 250, columns=("id", "type", "z", "f_Temp")),)
    scene = base.replace(
        walls=(floor, *base.walls[1:]), heat=Heat(conductivity=10.0, capacity=100.0,
                                                  temperature=300.0),
        insertion=Insertion("pack", region=Box((-0.008, -0.008, 0.002), (0.008, 0.008, 0.01)),
                            count=15),
        stages=(Stage("insert", 5000, name="fill", outputs=out),),
    )  # fmt: skip
    return scene.replace(**changes) if changes else scene


def test_wall_conductivity_sets_its_atom_type():
    line = "fix m_kth all property/global thermalConductivity peratomtype "
    assert line + "10.0 100.0" in _lines(conducting_floor_scene(100.0))
    assert line + "10.0 10.0" in _lines(conducting_floor_scene(None))  # the first species'
    # the capacity of the wall's type stays the first species' (a wall has no heat balance)
    assert ("fix m_cth all property/global thermalCapacity peratomtype 100.0 100.0"
            in _lines(conducting_floor_scene(100.0)))  # fmt: skip
    scene = conducting_floor_scene(100.0)
    assert Scene.from_dict(scene.to_dict()) == scene
    # a mesh's too; no conductivity, no change: the other heat decks stay as they were
    from granxr.simulation.scene import Mesh

    mesh = Mesh("plate", FACE, translate=(0, 0, -0.06), material=params.steel.replace(
        poisson_ratio=0.25), temperature=350.0, conductivity=0.5)  # fmt: skip
    # (types: species, then the materials of meshes and walls as Scene.type_materials orders them)
    assert line + "10.0 0.5 100.0" in _lines(conducting_floor_scene(100.0, meshes=(mesh,)))


def test_wall_conductivities_are_checked():
    from granxr.simulation.scene import Mesh, Wall

    with pytest.raises(SceneError, match=r"wall 'f' conductivity \(W m-1 K-1\) must be > 0"):
        Wall("plane", "z", position=0.0, name="f", material=params.steel, temperature=400.0,
             conductivity=0.0)  # fmt: skip
    with pytest.raises(SceneError, match=r"wall 'f': a conductivity needs a temperature"):
        Wall("plane", "z", position=0.0, name="f", material=params.steel, conductivity=5.0)
    with pytest.raises(SceneError, match=r"mesh 'm': a conductivity needs a material"):
        Mesh("m", FACE, temperature=400.0, conductivity=5.0)
    # a species' material: the species' atom type, whose conductivity is Heat's
    glass = example_scene().species[0].material
    with pytest.raises(SceneError, match=r"wall 'floor': its material is species 'grain'"):
        conducting_floor_scene(None, walls=(Wall("plane", "z", position=0.0, material=glass,
                                                 temperature=400.0, conductivity=5.0,
                                                 name="floor"),))  # fmt: skip
    # two hot walls of one material share their type's one conductivity
    lid = Wall("plane", "z", position=0.03, material=params.steel, temperature=300.0,
               name="lid")  # fmt: skip
    with pytest.raises(SceneError, match=r"wall 'lid' and wall 'floor' are one atom type.*"
                                         r"None and 100.0"):  # fmt: skip
        scene = conducting_floor_scene(100.0)
        conducting_floor_scene(100.0, walls=(*scene.walls, lid))
    scene = conducting_floor_scene(100.0)
    adiabatic = Wall("plane", "z", position=0.03, material=params.steel, name="lid")
    conducting_floor_scene(100.0, walls=(*scene.walls, adiabatic))  # exchanges no heat: fine


@pytest.mark.liggghts
def test_a_better_conducting_floor_warms_the_grains_faster(tmp_path):
    # the same grains on the same hot floor (heat does not move them: the same contacts in
    # every run); LIGGGHTS' contact conductance is 4 k_p k_w / (k_p + k_w) sqrt(A): with the
    # grains' k_p = 10, a floor of k_w = 100 passes 10 times the heat of one of k_w = 1
    from granxr.simulation import run

    gained = {}
    for k in (1.0, 100.0, None, 10.0):
        result = run(conducting_floor_scene(k), tmp_path / str(k), progress=False)
        assert result.status == "ok", result.error
        temp = result.open()["particles"].ds.f_Temp.load()
        assert float(temp.min()) >= 300.0 and float(temp.max()) <= 400.0
        gained[k] = (temp - 300.0).sum("particle").values  # K summed over the grains
    assert gained[1.0][-1] > 0
    # the heat taken in grows as the conductance, 10 times, while the grains are cold (below
    # 1% of the 100 K step, the same driving difference in both runs; from 0.1 K on: f_Temp
    # is written to 1e-3 K)
    early = (gained[1.0] > 0.1) & (gained[100.0] < 0.01 * 100 * 15)
    assert early.sum() >= 5
    np.testing.assert_allclose(gained[100.0][early] / gained[1.0][early], 10.0, rtol=0.05)
    # no conductivity is the first species' 10: the same run as conductivity=10
    np.testing.assert_array_equal(gained[None], gained[10.0])
