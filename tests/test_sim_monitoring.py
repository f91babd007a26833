"""Monitoring and the escape hatch: thermo columns, compute/fix columns in dumps, stage extra
commands (checked), mass-based fractions, random insertion velocity (issue 15, item 6).
Real LIGGGHTS runs."""

from __future__ import annotations

import numpy as np
import pytest

import granxr
from granxr import params
from granxr.errors import DeckValueError, SceneError
from granxr.regions import Box
from granxr.simulation.distributions import Constant
from granxr.simulation.scene import Insertion, Output, Species, Stage, example_scene

REGION = Box((-0.008, -0.008, 0.002), (0.008, 0.008, 0.028))
KE_COMMANDS = (
    "compute ke all ke/atom",
    "compute kesum all reduce sum c_ke",
    "fix avg all ave/time 10 10 100 c_kesum",
    "variable zc atom z*2",
)


def monitored_scene(**changes):
    base = dict(
        thermo_columns=("time", "c_kesum", "f_avg"),
        stages=(
            Stage("insert", 1000, name="fill", extra_commands=KE_COMMANDS,
                  outputs=(Output("particles", 500, extra_columns=("c_ke", "v_zc")),)),
            Stage("run", 1000, name="more", extra_commands=("variable g equal 2*step",),
                  outputs=(Output("particles", 250, extra_columns=("c_ke", "v_zc")),)),
        ),
    )  # fmt: skip
    base.update(changes)
    return example_scene(**base)


def test_monitoring_deck_lines_and_the_minimal_deck_unchanged():
    plain = example_scene().to_deck()
    assert "thermo_style custom step atoms ke c_rke\nthermo 100\nthermo_modify lost" in plain
    assert "extra commands" not in plain and "massbased" not in plain
    deck = monitored_scene().to_deck()
    head, stages = deck.split("# stage fill")
    # the thermo line names the first stage's computes: it follows their commands
    assert "thermo_style" not in head and "thermo 100" in head
    body = stages.splitlines()
    i_cmd = body.index("fix avg all ave/time 10 10 100 c_kesum")
    i_thermo = body.index("thermo_style custom step atoms ke c_rke time c_kesum f_avg")
    assert i_cmd < i_thermo and body[i_thermo + 1] == "thermo_modify lost ignore norm no"
    assert body.index("compute ke all ke/atom") < next(
        k for k, line in enumerate(body) if line.startswith("dump particles_fill")
    )
    assert "radius mass c_ke v_zc\n" in deck
    # the same columns: one dump goes on in the second stage, after its extra command
    more = deck.split("# stage more")[1].splitlines()
    assert more[1:4] == [
        "# extra commands of this stage",
        "variable g equal 2*step",
        "dump_modify particles_fill every 250",
    ]
    # plain keywords only: the thermo line stays in the thermo section
    deck = example_scene(thermo_columns=("press", "time")).to_deck()
    assert "thermo_style custom step atoms ke c_rke press time\nthermo 100" in deck


@pytest.mark.parametrize(
    "command",
    [
        "shell rm -rf /",
        "include other.in",
        "python f source here",
        "fix a all print 10 ${x}",
        "variable x equal $(step)",
        "print $x",
        "run 100",
        "jump SELF loop",
        "log other.log",
        "timestep 1e-6",
        "thermo_style custom step",
        "variable h getenv HOME",
        "variable f file values.txt",
        "compute ke all ke/atom # hidden",
        "fix a all print 1 'quoted'",
        "fix a all nve & run 10",
        "a.b all",
        "fix out all ave/time 10 1 10 c_thermo_temp file /etc/cron.d/x",
        "write_dump all custom ../../elsewhere.dump id",
        "fix p all print 10 hello file ~/x.txt",
    ],
)
def test_extra_commands_refuse_what_could_escape(command):
    with pytest.raises(DeckValueError, match=r"extra_commands\[0\]"):
        Stage("run", 10, extra_commands=(command,))


def test_extra_command_words_inside_names_are_fine():
    st = Stage(
        "run",
        10,
        extra_commands=(
            "compute  seashell_ke all ke/atom",
            "variable include_h equal 2*step",
            "fix out all ave/time 10 1 10 c_rke file post/rke.txt",
        ),
    )
    assert st.extra_commands == (
        "compute seashell_ke all ke/atom",
        "variable include_h equal 2*step",
        "fix out all ave/time 10 1 10 c_rke file post/rke.txt",
    )


def test_columns_must_name_what_the_extra_commands_define():
    with pytest.raises(SceneError, match=r"thermo_columns 'c_nope'.*stage 'fill'"):
        monitored_scene(thermo_columns=("c_nope",))
    with pytest.raises(SceneError, match=r"extra_columns 'f_x'"):
        example_scene(
            stages=(Stage("insert", 10, outputs=(Output("particles", 5, extra_columns=("f_x",)),)),)
        )
    # defined in a later stage than the thermo line needs
    with pytest.raises(SceneError, match="c_late"):
        monitored_scene(
            thermo_columns=("c_late",),
            stages=(Stage("insert", 10), Stage("run", 10, extra_commands=("compute late all ke",))),
        )
    with pytest.raises(DeckValueError, match="must be c_ID"):
        example_scene(thermo_columns=("c_ke[0]",))
    with pytest.raises(SceneError, match="repeats"):
        example_scene(thermo_columns=("ke",))
    with pytest.raises(SceneError, match="need a particles output of format 'text'"):
        Output("particles", 5, format="vtk", extra_columns=("c_ke",))
    with pytest.raises(SceneError, match="fraction_basis"):
        example_scene(fraction_basis="volume")
    with pytest.raises(SceneError, match="velocity_spread must be >= 0"):
        Insertion("pack", region=REGION, count=5, velocity_spread=(0.1, -0.1, 0))


def test_monitored_scene_round_trips_through_toml(tmp_path):
    from granxr.simulation.scene import load_scene

    scene = monitored_scene(
        fraction_basis="mass",
        insertion=Insertion("pack", region=REGION, count=50, velocity_spread=(0.1, 0.1, 0.0)),
    )
    assert load_scene(scene.save(tmp_path / "s.toml")) == scene


@pytest.fixture(scope="module")
def monitored_run(tmp_path_factory):
    from granxr.simulation import run

    result = run(monitored_scene(), tmp_path_factory.mktemp("monitor") / "run", progress=False)
    assert result.status == "ok", result.error
    return result


def test_thermo_columns_are_read_back_by_read_log_and_the_run_tree(monitored_run):
    log = granxr.read_log(monitored_run.workdir / "log.liggghts")
    # LIGGGHTS prints c_kesum / f_avg as kesum / avg
    for name in ("Time", "kesum", "avg", "KinEng"):
        assert name in log, name
    # the reduce compute sums the per-atom energies: the thermo ke
    np.testing.assert_allclose(log.kesum, log.KinEng, rtol=1e-4, atol=1e-12)
    assert float(log.kesum.max()) > 0
    # ave/time over 10 samples every 10 steps lags but is of the same size
    late = log.sel(step=slice(500, None))
    np.testing.assert_allclose(late.avg, late.kesum, rtol=0.5)
    tree = monitored_run.open()
    assert "avg" in tree["log"].ds


def test_compute_and_variable_columns_are_read_from_the_dumps(monitored_run):
    ds = granxr.open_trajectory(monitored_run.outputs["particles"])
    assert ds.timestep.values.tolist() == [0, 500, 1000, 1250, 1500, 1750, 2000]
    ke = 0.5 * ds.mass * (ds.vx**2 + ds.vy**2 + ds.vz**2)
    np.testing.assert_allclose(
        ds.c_ke.isel(frame=slice(1, None)), ke.isel(frame=slice(1, None)), rtol=1e-4, atol=1e-15
    )
    np.testing.assert_allclose(
        ds.v_zc.isel(frame=slice(1, None)), 2 * ds.z.isel(frame=slice(1, None)), rtol=1e-5
    )


def test_mass_fractions_and_random_insertion_velocity_in_liggghts(tmp_path):
    from granxr.simulation import run

    glass = params.glass.replace(youngs_modulus=5e6)
    scene = example_scene(
        species=(Species("big", glass, Constant(0.001), 0.5),
                 Species("small", glass, Constant(0.0005), 0.5)),
        fraction_basis="mass",
        insertion=Insertion("pack", region=REGION, count=180, velocity=(0, 0, -0.2),
                            velocity_spread=(0.1, 0.1, 0.05)),
        stages=(Stage("insert", 20, outputs=(Output("particles", 10),)),),
    )  # fmt: skip
    deck = scene.to_deck()
    assert (
        "particledistribution/discrete/massbased" in deck
        and "vel uniform 0.0 0.0 -0.2 0.1 0.1 0.05" in deck
    )
    result = run(scene, tmp_path / "run", progress=False)
    assert result.status == "ok", result.error
    first = granxr.open_trajectory(result.outputs["particles"]).isel(frame=1)  # step 10
    kinds = first.type.values
    # equal masses of both: (1 mm / 0.5 mm)^3 = 8 small ones per big one
    assert (kinds == 2).sum() == 8 * (kinds == 1).sum() and kinds.size == 180
    mass = first.mass.values
    np.testing.assert_allclose(mass[kinds == 1].sum(), mass[kinds == 2].sum(), rtol=1e-6)
    # uniform in v +- spread (10 steps of gravity later: 1e-3 m/s)
    for comp, centre, spread in (("vx", 0.0, 0.1), ("vy", 0.0, 0.1), ("vz", -0.2, 0.05)):
        v = first[comp].values
        assert np.all(np.abs(v - centre) <= spread + 2e-3), comp
        assert v.std() > 0.4 * spread, comp  # not constant: uniform's std is spread / sqrt(3)


def test_granxr_columns_are_not_extra_columns():
    # one way to ask for each column: the heat columns are granxr's (Output.columns)
    with pytest.raises(SceneError, match="Output.columns"):
        Output("particles", 100, extra_columns=("f_Temp",))
